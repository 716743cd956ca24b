# The rig microcontroller (docs/rig-protocol.md). Device units: micro-radians in the firmware's
# joint frame, which is already the package's joint convention for both wings: each wing angle is
# measured FROM THE STROKE-START POSE, down-stroke positive (docs/model.md; RollState, DownstrokeProfile,
# StrokePlayer, sim). A stroke goes 0 -> sweep, the sweep at most 160 deg = 2.793 rad.
backend: rig
safe_pose:                   # rad: the stroke-start pose (wings up, at rest)
  right_wing_flap: 0.0
  left_wing_flap: 0.0
joints:
  right_wing_flap:
    channel: 0               # slot in the SETPOINT payload (0 = right)
    neutral: 0               # urad at 0 rad = the stroke-start pose
    scale: 1000000.0         # urad per rad
    direction: 1
    limits: [-0.17453292519943295, 2.9]  # rad: the rig's joint range (the URDF's, the sim's wing_min/wing_max):
                             # -10 deg of overshoot room above the start pose .. 166 deg (160 deg sweep + 6)
    max_speed: 60.0          # rad/s: a triangular stroke peaks at 2*sweep/t_f = 2*2.793/0.1 = 55.9 rad/s
  left_wing_flap:
    channel: 1
    neutral: 0
    scale: 1000000.0
    direction: 1
    limits: [-0.17453292519943295, 2.9]
    max_speed: 60.0
