"""Plain-Python foundations every room of the package may import: :mod:`.checks`, the argument checks the whole
package shares, and :mod:`.signals`, SIGINT/SIGTERM as a stop request for a process's main loop.

Plain Python and numpy; imports nothing of the package outside base/, never rclpy. Import the module you need (e.g.
``from rollflap_ros.base import checks``); this package file imports nothing.
"""
