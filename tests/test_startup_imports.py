"""What a node loads when it starts: the sim, the driver and the emulated rig never load scipy.

Importing scipy's solvers costs a process about a second of CPU on a 2-core machine (scipy.optimize 0.9 s,
scipy.integrate 1 s, scipy.interpolate 0.8 s, scipy.stats 0.7 s, measured with ``python -X importtime``), and the
sim, the driver and the emulated rig need none of them to fly a stroke (the sim's Coulomb-friction root finder
imports scipy.optimize when friction first needs it). The controller fits with scipy.optimize but never loads
scipy.stats, scipy.integrate or scipy.interpolate. Each module is imported in a fresh interpreter.
"""
from __future__ import annotations

import subprocess
import sys

import pytest

PROBE = ("import sys, importlib; importlib.import_module(sys.argv[1]); "
         "print(' '.join(sorted(m for m in sys.modules if m == 'scipy' or m.startswith('scipy.'))))")


def _scipy_modules(module: str) -> set[str]:
    done = subprocess.run([sys.executable, "-c", PROBE, module], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return set(done.stdout.split())


@pytest.mark.parametrize("module", ["rollflap_ros.sim_node", "rollflap_ros.driver_node", "rollflap_ros.emulators.rig"])
def test_the_rig_nodes_start_without_scipy(module):
    assert _scipy_modules(module) == set()


def test_the_controller_loads_no_scipy_it_does_not_use():
    loaded = _scipy_modules("rollflap_ros.controller_node")
    assert "scipy.optimize" in loaded  # the fit and the cycle's root finder: the probe sees what is loaded
    assert not loaded & {"scipy.stats", "scipy.integrate", "scipy.interpolate"}, loaded
