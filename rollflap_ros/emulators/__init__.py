"""Device emulators: programs that play a serial device on a pty, for tests, benchmarks, the demo and HIL runs.

:mod:`.pty_device` is the base (a pty with a udev-like stable link that can be unplugged and replugged);
:mod:`.rig` plays the rig microcontroller (servos, roll encoder, the sim's roll physics), :mod:`.maestro` a Pololu
Maestro, :mod:`.dynamixel` Dynamixel X-series servos. Each runs as ``rollflap emulate --backend NAME`` or
``python -m rollflap_ros.emulators.NAME``. They speak the hardware layer's codecs (:mod:`rollflap_ros.hardware`) and
the rig emulator steps :mod:`rollflap_ros.sim`; nothing of the runtime imports them. Never imports rclpy.
"""
