"""The simulated rig: body roll stepped in seconds (:mod:`.rig`), servo models (:mod:`.servo`) and the flight of
strokes and streamed setpoints through them (:mod:`.flight`), what ``sim_node`` and the rig emulator run.

numpy only; imports :mod:`rollflap_ros.model` and :mod:`rollflap_ros.domain`, never the hardware layer or rclpy.
Import the module you need (e.g. ``rollflap_ros.sim.flight``); this package file imports nothing.
"""
