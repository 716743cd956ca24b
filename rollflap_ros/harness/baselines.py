"""Reference implementations the tests and benchmarks measure the package's code against (not used at run time).

:class:`NumpyRigSimulator` is :class:`rollflap_ros.sim.rig.RigSimulator` with the numpy right-hand side it had
before its scalar path (the functions of :mod:`rollflap_ros.model.dynamics`); the RK4 step is the current one, which
calls ``_derivs``. tests/sim/test_rig.py checks the scalar step against it, bench/bench_sim.py times both.
"""
from __future__ import annotations

from rollflap_ros.model.dynamics import momentum_rate, roll_rate_from_momentum
from rollflap_ros.sim.rig import RigSimulator


class NumpyRigSimulator(RigSimulator):
    """The rig stepped with dynamics.py's numpy right-hand side instead of the scalar one."""

    def _derivs(self, momentum: float, rate_r: float, rate_l: float) -> tuple[float, float]:
        roll_rate = float(roll_rate_from_momentum(momentum=momentum, i_star=self._params.i_star,
                                                  wing_rate_right=rate_r, wing_rate_left=rate_l))
        accel = float(momentum_rate(c_star=self._params.c_star, u=self._u, roll_rate=roll_rate,
                                    wing_rate_right=rate_r, wing_rate_left=rate_l))
        return roll_rate, accel
