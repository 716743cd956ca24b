"""The roll model of docs/model.md: parameters, blade-element torque, kinematics, dynamics, zero-momentum solve, maps,
the inverse (planner) and its reach tables, and identification of C* and I*.

Pure numpy/scipy; imports nothing of the package outside model/ but :mod:`rollflap_ros.base`, never rclpy.
"""
