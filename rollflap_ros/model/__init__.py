"""The roll model of docs/model.md: parameters, blade-element torque, kinematics, dynamics, zero-momentum solve, maps.

Pure numpy/scipy; never imports rclpy.
"""
