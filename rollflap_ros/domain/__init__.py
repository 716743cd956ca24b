"""Domain types that the simulated rig (:mod:`rollflap_ros.sim`) and the hardware layer (:mod:`rollflap_ros.hardware`)
share: the stroke to fly, its ticket, its outcome, and the tick-period statistics both report.

Plain Python and numpy; imports nothing of the package but :mod:`rollflap_ros.model`, never rclpy. Import the
module you need (e.g. ``rollflap_ros.domain.stroke``); this package file imports nothing.
"""
