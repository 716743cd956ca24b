# Parameters of the rollflap_ros nodes (SI units, radians). Used by sim.launch.py, hil.launch.py and
# hardware.launch.py; `ros2 run rollflap_ros <node> --ros-args --params-file <this file>` works too.
#
# Everything sits under /** (every node): the model parameters so that the planner and the rig it plans for always
# agree, and each node's own parameters because a node ignores the ones it does not declare. No entry names a node:
# in ROS 2 an entry for a node's full name beats a /** one wherever it is given, so a node-specific entry here would
# beat a user's `-p name:=value` or launch argument (both are /** overrides), and would not match a node started in
# a namespace (/rig_a/planner). A later /** value wins over an earlier one, so whatever you pass after this file wins.
/**:
  ros__parameters:
    # model (planner and sim)
    c_star: 1.0            # aerodynamic parameter C* [-]
    i_star: 0.0            # relative wing inertia I* [-]
    u_star: 0.0            # forward-speed parameter U = V_inf t_f / s at stroke_duration [-]
    stroke_duration: 0.1   # default down-stroke duration t_f [s]
    profile: triangular    # triangular | smooth

    # planner
    max_sweep: 2.792526803190927     # 160 deg [rad]
    peak_time_min: 0.05              # peak times in [0.05, 0.95] of the stroke [-]
    max_wing_speed: 0.0              # [rad/s], 0 = no limit
    max_wing_accel: 0.0              # [rad/s^2], 0 = no limit
    rule: mirror                     # mirror (p_r = 1 - p_L) | left_fixed | right_fixed (that wing's peak at 0.5)
    nominal_sweep: 1.5707963267948966  # 90 deg mean sweep [rad]
    widen: true                      # raise the mean sweep up to max_sweep when a request needs it
    trajectory_rate: 500.0           # [Hz]

    # sim
    physics_rate: 1000.0     # [Hz]
    publish_rate: 500.0      # [Hz]
    time_mode: realtime      # realtime | fast (publishes /clock)
    servo_model: ideal       # ideal | lag
    servo_time_constant: 0.005   # [s]
    servo_max_speed: 60.0        # [rad/s]
    servo_max_accel: 100000.0    # [rad/s^2]
    servo_dead_time: 0.0         # [s]
    wing_min: -0.17453292519943295   # [rad] -10 deg; wing_min/wing_max: the rig's joint range, as in the URDF and
    wing_max: 2.9                    # [rad] 166 deg;  calibration/rig.yaml (rollflap_ros.domain.limits.WING_RANGE)
    wing_max_speed: 60.0     # [rad/s] the rig's wing speed limit, as the URDF's velocity and calibration/rig.yaml's
                             # max_speed (rollflap_ros.domain.limits.WING_MAX_SPEED); servo_max_speed is it too
    roll_noise_stddev: 0.0   # [rad]
    roll_bias: 0.0           # [rad]
    noise_seed: 0
    max_queued_strokes: 10   # most strokes waiting behind the flying one (start-up only)
    trial_from_rest: false   # continuous, as a real rig; true: every stroke a trial from rest (the paper's
                             # trials; sim.launch.py sets it from its trial_from_rest argument)
    bearing_viscous: 0.0     # viscous bearing friction b [1/s]
    bearing_coulomb: 0.0     # Coulomb bearing friction c [rad/s^2]

    # sim and driver: the way back to the stroke-start pose when no return stroke is planned
    preposition_speed: 1.0   # [rad/s]
    settle_time: 0.2         # rest at the start pose before a stroke [s]
