"""Closed-loop roll without ROS: plan a stroke and its return for the remaining error, correct C*, I* from what the rig
did. ``controller_node`` wires it to the FlyRoll action."""
