# The planner's answer to one RollCommand: an asymmetric down-stroke of both wings.
# Every RollCommand gets exactly one DownstrokeProfile, feasible or not.

std_msgs/Header header

# The id of the RollCommand this answers.
uint32 command_id

# true if the profile reaches requested_roll with the body's roll rate arrested at the end of the stroke.
bool feasible
# Why the request is not feasible (empty when feasible), e.g. "out of reach: requested 80.0 deg, reachable
# [-63.8, 63.8] deg ...", "requested roll must be finite and within [-180, 180] deg, got nan rad".
string reason

# Wing kinematics family: "triangular" (piecewise-constant acceleration) or "smooth" (continuous acceleration).
string profile

# Dimensionless model the profile was planned with (see README "The model"):
# aerodynamic parameter C* [-], relative wing inertia I* [-], forward-speed parameter U = V_inf t_f / s [-].
float64 c_star
float64 i_star
float64 u_star

# Down-stroke duration t_f [s].
float64 stroke_duration

# Sweep of each wing over the down-stroke [rad], magnitudes >= 0 (down-stroke positive).
float64 sweep_right
float64 sweep_left

# Time of each wing's peak flapping speed, as a fraction of the stroke [-], in [0, 1].
float64 peak_time_right
float64 peak_time_left

# The requested roll [rad] (copied from the command; NaN if the command carried NaN).
float64 requested_roll
# Roll at the end of the stroke that this profile gives [rad]; when not feasible, the nearest reachable roll
# (and the sweeps and peak times above are the profile that reaches it), or NaN if there is none.
float64 predicted_roll
# Body roll rate at the end of the stroke [rad/s] (about zero when feasible: momentum arrested).
float64 predicted_roll_rate

# The return stroke that brings both wings back to the stroke-start pose after the down-stroke, so that the next
# stroke starts where this one started. Each wing moves back over its own duration [s], with the profile's shape
# and its peak speed at half that duration; the two durations are chosen so that the return leaves the body at rest
# (zero momentum, in the planning model). Both 0: no return is planned, and a continuous rig (the driver, the sim
# unless trial_from_rest) brings the wings back at its preposition_speed, which rolls the body by an amount nobody
# predicted. The planner's answers to /roll_command plan none; roll_controller plans one for every stroke it flies.
float64 return_duration_right
float64 return_duration_left
# Roll the return stroke adds [rad] and the roll rate it leaves [rad/s], predicted by the same model (NaN when none
# is planned). A return undoes much of the down-stroke's roll: the stroke and its return together roll the body by
# predicted_roll + predicted_return_roll.
float64 predicted_return_roll
float64 predicted_return_roll_rate

# Both wings' joint angles over the stroke, joints "right_wing_flap" and "left_wing_flap" [rad], down-stroke
# positive, measured from the start of the stroke; time_from_start [s] from the stroke start. Velocities [rad/s]
# and accelerations [rad/s^2] are filled too. Sampled at the planner's trajectory_rate, both ends included, with at
# most 1001 points: a stroke longer than 1000 / trajectory_rate is sampled at 1000 / stroke_duration Hz instead, so an
# answer stays under about 90 kB. Empty when there is no profile to fly.
# The stroke fields above (profile, sweeps, peak times, stroke_duration) are what the sim and the driver fly; this
# trajectory is the same kinematics sampled, for other consumers (a joint_trajectory_controller, a plot), and the
# two agree to 1e-12 rad at every point.
trajectory_msgs/JointTrajectory trajectory
