# Two Dynamixel X-series servos (e.g. XL430-W250), Protocol 2.0, position-control mode.
# Device units: 4096 per turn, 0..4095. Joint angles follow the package convention: measured FROM
# THE STROKE-START POSE, down-stroke positive, a stroke 0 -> sweep with sweep <= 160 deg (2.793 rad).
# Limits: the rig's joint range [-10 deg, 2.9 rad] (rollflap_ros.domain.limits.WING_RANGE); YAML has no
# radians(), so -10 deg is written -0.17453292519943295, the full repr of math.radians(-10).
#   scale = 4096 / (2 pi) = 651.8986 units/rad
#   right (direction +1): neutral 1000 -> -10 deg: 1000 - 113.78 = 886.22; the nearest unit, 886, is -0.174874 rad,
#     past the limit, so it is sent as 887 (rounded inwards, -0.173340 rad);  2.9 rad: 1000 + 1890.51 = 2890.51;
#     2891 is 2.900758 rad, past the limit, so 2890 (inwards, 2.899224 rad); both inside 0..4095
#   left (mirrored, direction -1): neutral 3095 -> -10 deg: 3095 + 113.78 = 3208.78, sent as 3208 (inwards: 3209
#     is past the limit);  2.9 rad: 3095 - 1890.51 = 1204.49, sent as 1205 (inwards: 1204 is past it)
#   (each neutral = the horn position at the stroke-start pose, wings up; set it when mounting the horns).
backend: dynamixel
device_range: [0, 4095]      # position-control mode range
safe_pose:                   # rad: the stroke-start pose
  right_wing_flap: 0.0
  left_wing_flap: 0.0
joints:
  right_wing_flap:
    channel: 1               # Dynamixel ID
    neutral: 1000            # units at 0 rad = the stroke-start pose
    scale: 651.8986          # 4096 / (2 pi) units per rad
    direction: 1
    limits: [-0.17453292519943295, 2.9]  # rad: 10 deg above the start pose .. 166 deg (160 deg sweep + 6)
    max_speed: 5.0           # rad/s (XL430 no-load ~6 rad/s at 12 V): slow strokes only
  left_wing_flap:
    channel: 2
    neutral: 3095
    scale: 651.8986
    direction: -1            # mirrored mounting
    limits: [-0.17453292519943295, 2.9]
    max_speed: 5.0
