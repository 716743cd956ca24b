"""Stepping simulator of the physical roll rig in seconds: the one source of truth for the sim node and the emulator.

It integrates the same momentum formulation as :mod:`rollflap_ros.model.dynamics` in physical time. By the degree-2
homogeneity of the torque (see :mod:`rollflap_ros.model.aero`), Ω̇ = C* (τ*(ψ̇ + q̇_r, u) + τ*(ψ̇ − q̇_l, u)) holds
with every rate in 1/s and u = V∞/s̄ = U / t_f. Build one per model and stroke duration, then call
:meth:`RigSimulator.step` once per physics tick with the wings' angles and rates
(:class:`rollflap_ros.sim.flight.RigFlight` does so for whole strokes).
"""

from __future__ import annotations

from dataclasses import dataclass

from rollflap_ros.model import checks
from rollflap_ros.model.aero import wing_torque_scalar
from rollflap_ros.model.dynamics import rk4_momentum_step
from rollflap_ros.model.params import ModelParams


@dataclass(frozen=True)
class RigState:
    """State of the rig.

    Attributes
    ----------
    time : float
        Seconds since the last reset.
    roll : float
        ψ in rad (about +x, REP 103).
    roll_rate : float
        ψ̇ in rad/s.
    momentum : float
        Ω = (1 + 2I*) ψ̇ + I* (q̇_r − q̇_l) in rad/s.
    wing_right, wing_left : float
        Joint angles in rad, down-stroke positive.
    wing_rate_right, wing_rate_left : float
        Joint rates in rad/s, down-stroke positive.
    """

    time: float = 0.0
    roll: float = 0.0
    roll_rate: float = 0.0
    momentum: float = 0.0
    wing_right: float = 0.0
    wing_left: float = 0.0
    wing_rate_right: float = 0.0
    wing_rate_left: float = 0.0


class RigSimulator:
    """Single-DOF roll rig driven by the two wing joints, advanced step by step in seconds.

    Parameters
    ----------
    params : ModelParams
        C*, I*, U; U refers to ``stroke_duration``.
    stroke_duration : float
        The stroke duration t_f in s at which ``params.u_star`` holds (> 0); sets u = U / t_f in 1/s.
    """

    def __init__(self, *, params: ModelParams, stroke_duration: float) -> None:
        checks.positive("stroke_duration", stroke_duration, unit="s")
        self._params = params
        self._u = params.u_star / stroke_duration
        checks.non_negative("u = u_star / stroke_duration", self._u, unit="1/s")
        self._c = float(params.c_star)
        self._i = float(params.i_star)
        self._den = 1.0 + 2.0 * self._i
        self._state = RigState()

    @property
    def state(self) -> RigState:
        """The current :class:`RigState`."""
        return self._state

    def reset(self, *, wing_right: float = 0.0, wing_left: float = 0.0) -> None:
        """Body at rest at ψ = 0, wings at rest at the given joint angles (rad), time 0."""
        self._state = RigState(wing_right=float(wing_right), wing_left=float(wing_left))

    def _derivs(self, momentum: float, rate_r: float, rate_l: float) -> tuple[float, float]:
        # ψ̇ = (Ω − I*(q̇_r − q̇_l)) / (1 + 2I*) and Ω̇ = C* (τ*(ψ̇ + q̇_r) + τ*(ψ̇ − q̇_l)), as dynamics.py has them.
        roll_rate = (momentum - self._i * (rate_r - rate_l)) / self._den
        u = self._u
        accel = self._c * (wing_torque_scalar(w=roll_rate + rate_r, u=u) + wing_torque_scalar(w=roll_rate - rate_l, u=u))
        return roll_rate, accel

    def step(
        self, *, dt: float, wing_right: float, wing_left: float, wing_rate_right: float, wing_rate_left: float,
        wing_rates_mid: tuple[float, float] | None = None,
    ) -> RigState:
        """Advance by ``dt`` seconds to the given wing joint angles (rad) and rates (rad/s) at the step's end.

        One RK4 step. Its midpoint stages use ``wing_rates_mid`` (right, left) [rad/s], the rates at the middle of
        the step, when the caller knows them (a planned stroke: then the step is fourth-order for any smooth
        motion); otherwise the mean of the previous step's end rates and the given ones (exact for piecewise-linear
        rates whose kinks fall on step boundaries, second-order for curved ones).

        Returns
        -------
        RigState
            The new state.
        """
        checks.positive("dt", dt, unit="s")
        s = self._state
        wing_rate_right, wing_rate_left = float(wing_rate_right), float(wing_rate_left)
        derivs = self._derivs
        if wing_rates_mid is None:
            mid_r, mid_l = 0.5 * (s.wing_rate_right + wing_rate_right), 0.5 * (s.wing_rate_left + wing_rate_left)
        else:
            mid_r, mid_l = float(wing_rates_mid[0]), float(wing_rates_mid[1])
        rates = ((s.wing_rate_right, s.wing_rate_left), (mid_r, mid_l), (wing_rate_right, wing_rate_left))
        roll, momentum = rk4_momentum_step(derivs=lambda mom, stage: derivs(mom, *rates[stage]), roll=s.roll,
                                           momentum=s.momentum, h=dt)
        roll_rate = (momentum - self._i * (wing_rate_right - wing_rate_left)) / self._den
        self._state = RigState(
            time=s.time + dt, roll=roll, roll_rate=roll_rate, momentum=momentum,
            wing_right=float(wing_right), wing_left=float(wing_left),
            wing_rate_right=wing_rate_right, wing_rate_left=wing_rate_left,
        )
        return self._state
