"""The roll model of docs/model.md: parameters, blade-element torque, kinematics, dynamics, zero-momentum solve, maps,
the inverse (planner) and its reach tables, identification of C* and I*, and the argument checks all of the package
uses (:mod:`.checks`).

Pure numpy/scipy; imports nothing of the package outside model/, never rclpy.
"""
