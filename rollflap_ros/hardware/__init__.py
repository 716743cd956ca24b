"""Serial hardware layer: protocol codecs, the serial link, calibration and the one limit check, backends, the
stroke player and the setpoint streamer.

Plain Python + pyserial; imports :mod:`rollflap_ros.model` and :mod:`rollflap_ros.domain`, never the simulated rig
(:mod:`rollflap_ros.sim`), rclpy, rosidl or launch. The device emulators are in :mod:`rollflap_ros.emulators`.
Import the module you need (e.g. ``rollflap_ros.hardware.rig_backend``); this package file imports nothing.
"""
