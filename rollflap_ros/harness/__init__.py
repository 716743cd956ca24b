"""Process and ROS-domain plumbing for the tests, the demo and the benchmarks; no node uses it.

:mod:`.isolation` gives each run a ROS_DOMAIN_ID of its own on loopback; :mod:`.node_process` finds the installed
node executables and runs them as child processes; :mod:`.baselines` holds the reference implementations that tests
and benchmarks compare the package's code against.
"""
