# Pololu Maestro, two hobby servos. Device units: quarter-microseconds (qus) of pulse width.
# Joint angles follow the package convention: measured FROM THE STROKE-START POSE, down-stroke
# positive; a stroke goes 0 -> sweep with sweep <= 160 deg = 2.793 rad. Limits: the rig's joint range
# [-10 deg, 2.9 rad] (rollflap_ros.domain.limits.WING_RANGE); YAML has no radians(), so -10 deg is written
# -0.17453292519943295, the full repr of math.radians(-10), which the loader reads back exactly. They
# span 3.074533 rad, and must map inside the Maestro's default channel range 992..2000 us = 3968..8000 qus
# (4032 qus): so scale <= 4032 / 3.074533 = 1311.4 qus/rad.
#   scale: a wide-angle servo that turns 180 deg (pi rad) per 1000 us = 4000 qus -> 4000 / pi = 1273.24 qus/rad
#   right (direction +1): neutral must satisfy neutral - 0.174533 * 1273.24 >= 3968, i.e. neutral >= 4190.22;
#     neutral 4000 qus (1000 us) would leave only 0.025 rad above the start pose, so take 4200 (1050 us):
#     -10 deg -> 4200 - 222.22 = 3977.78, sent as 3978 (the nearest unit, -0.174358 rad: inside the limit);
#     0 -> 4200;  160 deg -> 4200 + 3556 = 7756;  2.9 rad -> 4200 + 3692 = 7892
#   left (mirrored, direction -1): the mirror image in the range, neutral = 3968 + 8000 - 4200 = 7768 (1942 us):
#     -10 deg -> 7768 + 222.22 = 7990.22, sent as 7990 (the nearest unit, -0.174358 rad: inside);  0 -> 7768;
#     160 deg -> 7768 - 3556 = 4212;  2.9 rad -> 7768 - 3692 = 4076
backend: maestro
device_range: [3968, 8000]   # the Maestro's default channel min/max, 992..2000 us
safe_pose:                   # rad: the stroke-start pose (wings up)
  right_wing_flap: 0.0
  left_wing_flap: 0.0
joints:
  right_wing_flap:
    channel: 0
    neutral: 4200            # qus at 0 rad = the stroke-start pose (1050 us)
    scale: 1273.24           # qus per rad (4000 qus per pi rad)
    direction: 1             # pulse lengthens on a right down-stroke
    limits: [-0.17453292519943295, 2.9]  # rad: -10 deg (math.radians(-10)) .. 2.9, WING_RANGE
    max_speed: 8.0           # rad/s (a 0.13 s/60 deg servo manages ~8): slow strokes only
  left_wing_flap:
    channel: 1
    neutral: 7768            # qus at 0 rad (1942 us)
    scale: 1273.24
    direction: -1            # mirrored mounting: pulse shortens on a left down-stroke
    limits: [-0.17453292519943295, 2.9]
    max_speed: 8.0
