"""Stepping simulator of the physical roll rig in seconds: the one source of truth for the sim node and the emulator.

It integrates the same momentum formulation as :mod:`rollflap_ros.model.dynamics` in physical time. By the degree-2
homogeneity of the torque (see :mod:`rollflap_ros.model.aero`), Ω̇ = C* (τ*(ψ̇ + q̇_r, u) + τ*(ψ̇ − q̇_l, u)) holds
with every rate in 1/s and u = V∞/s̄ = U / t_f. Build one per model and stroke duration, then call
:meth:`RigSimulator.step` once per physics tick with the wings' angles and rates
(:class:`rollflap_ros.sim.flight.RigFlight` does so for whole strokes).

Bearing friction (not in the paper's model, zero by default) acts on the body's rate and so on the total momentum:
Ω̇ = C* (τ_r* + τ_l*) − b ψ̇ − c sign(ψ̇), with b = ``bearing_viscous`` [1/s] and c = ``bearing_coulomb`` [rad/s²]
(bearing torques divided by I_b). A body at rest stays at rest while the torque the bearing must hold stays within c:
the aerodynamic torque at ψ̇ = 0 minus the wings' inertial reaction I* (q̈_r − q̈_l) (with I* = 0: while
|C* (τ_r* + τ_l*)| <= c). Coulomb friction is discontinuous at ψ̇ = 0, which RK4 must not step across: each RK4 step
keeps the sign of the friction it starts with; a step in which ψ̇ crosses zero is cut at the crossing (a root of the
step's own RK4 map), and a body at rest moves off only from where the held torque first exceeds c (a root inside the
step; the wing rates inside a step are the quadratic through its start, middle and end rates). So a coasting body
stops in finite time and stays stopped, with no chatter through zero. With b = c = 0 the step is exactly the
frictionless one.
"""

from __future__ import annotations

from dataclasses import dataclass

from rollflap_ros.base import checks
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
    bearing_viscous : float
        Viscous bearing friction b in 1/s (>= 0): a torque −b ψ̇ I_b on the body.
    bearing_coulomb : float
        Coulomb (dry) bearing friction c in rad/s² (>= 0): a torque −c sign(ψ̇) I_b while the body turns, and up to
        c I_b holding it while it is at rest (stiction).
    """

    def __init__(self, *, params: ModelParams, stroke_duration: float, bearing_viscous: float = 0.0,
                 bearing_coulomb: float = 0.0) -> None:
        checks.positive("stroke_duration", stroke_duration, unit="s")
        checks.non_negative("bearing_viscous", bearing_viscous, unit="1/s")
        checks.non_negative("bearing_coulomb", bearing_coulomb, unit="rad/s^2")
        self._params = params
        self._u = params.u_star / stroke_duration
        checks.non_negative("u = u_star / stroke_duration", self._u, unit="1/s")
        self._c = float(params.c_star)
        self._i = float(params.i_star)
        self._den = 1.0 + 2.0 * self._i
        self._viscous = float(bearing_viscous)
        self._coulomb = float(bearing_coulomb)
        self._state = RigState()

    @property
    def state(self) -> RigState:
        """The current :class:`RigState`."""
        return self._state

    @property
    def bearing_viscous(self) -> float:
        """Viscous bearing friction b [1/s]."""
        return self._viscous

    @property
    def bearing_coulomb(self) -> float:
        """Coulomb bearing friction c [rad/s²]."""
        return self._coulomb

    def reset(self, *, wing_right: float = 0.0, wing_left: float = 0.0, roll: float = 0.0,
              roll_rate: float = 0.0) -> None:
        """Body at ψ = ``roll`` [rad] turning at ψ̇ = ``roll_rate`` [rad/s] (default: at rest at 0), wings at rest at
        the given joint angles [rad], time 0."""
        for name, value in (("wing_right", wing_right), ("wing_left", wing_left), ("roll", roll),
                            ("roll_rate", roll_rate)):
            checks.finite(name, value)
        # Wings at rest: Ω = (1 + 2I*) ψ̇.
        self._state = RigState(roll=float(roll), roll_rate=float(roll_rate), momentum=self._den * float(roll_rate),
                               wing_right=float(wing_right), wing_left=float(wing_left))

    def _derivs(self, momentum: float, rate_r: float, rate_l: float) -> tuple[float, float]:
        # ψ̇ = (Ω − I*(q̇_r − q̇_l)) / (1 + 2I*) and Ω̇ = C* (τ*(ψ̇ + q̇_r) + τ*(ψ̇ − q̇_l)), as dynamics.py has them.
        roll_rate = (momentum - self._i * (rate_r - rate_l)) / self._den
        u = self._u
        accel = self._c * (wing_torque_scalar(w=roll_rate + rate_r, u=u) + wing_torque_scalar(w=roll_rate - rate_l, u=u))
        return roll_rate, accel

    def step(
        self, *, dt: float, wing_right: float, wing_left: float, wing_rate_right: float, wing_rate_left: float,
        wing_rates_mid: tuple[float, float] | None = None, wing_rates_start: tuple[float, float] | None = None,
    ) -> RigState:
        """Advance by ``dt`` seconds to the given wing joint angles (rad) and rates (rad/s) at the step's end.

        One RK4 step. Its midpoint stages use ``wing_rates_mid`` (right, left) [rad/s], the rates at the middle of
        the step, when the caller knows them (a planned stroke: then the step is fourth-order for any smooth
        motion); otherwise the mean of the step's start rates and the given ones (exact for piecewise-linear
        rates whose kinks fall on step boundaries, second-order for curved ones). The start rates are
        ``wing_rates_start`` (right, left) [rad/s] when given, else the previous step's end rates: a wing that
        moves in straight lines (a servo's playout) passes its mean rate over the step as start, middle and end, so
        that a change of speed is not spread over the step after it.

        Returns
        -------
        RigState
            The new state.
        """
        checks.positive("dt", dt, unit="s")
        s = self._state
        wing_rate_right, wing_rate_left = float(wing_rate_right), float(wing_rate_left)
        derivs = self._derivs
        start_r, start_l = ((s.wing_rate_right, s.wing_rate_left) if wing_rates_start is None
                            else (float(wing_rates_start[0]), float(wing_rates_start[1])))
        if wing_rates_mid is None:
            mid_r, mid_l = 0.5 * (start_r + wing_rate_right), 0.5 * (start_l + wing_rate_left)
        else:
            mid_r, mid_l = float(wing_rates_mid[0]), float(wing_rates_mid[1])
        rates = ((start_r, start_l), (mid_r, mid_l), (wing_rate_right, wing_rate_left))
        if self._viscous == 0.0 and self._coulomb == 0.0:
            roll, momentum = rk4_momentum_step(derivs=lambda mom, stage: derivs(mom, *rates[stage]), roll=s.roll,
                                               momentum=s.momentum, h=dt)
            roll_rate = (momentum - self._i * (wing_rate_right - wing_rate_left)) / self._den
        else:
            roll, momentum, roll_rate = self._friction_step(dt=dt, rates=rates)
        self._state = RigState(
            time=s.time + dt, roll=roll, roll_rate=roll_rate, momentum=momentum,
            wing_right=float(wing_right), wing_left=float(wing_left),
            wing_rate_right=wing_rate_right, wing_rate_left=wing_rate_left,
        )
        return self._state

    # --- bearing friction

    def _rates_at(self, rates: tuple[tuple[float, float], ...], x: float) -> tuple[float, float]:
        """Wing rates (right, left) [rad/s] at fraction ``x`` of the step: the quadratic through the start, middle
        and end rates (exact for the piecewise-linear rates of a triangular stroke split at its kinks)."""
        out = []
        for r0, rm, r1 in zip(*rates):
            out.append(r0 + x * (4.0 * rm - 3.0 * r0 - r1) + x * x * (2.0 * r0 - 4.0 * rm + 2.0 * r1))
        return out[0], out[1]

    def _held_torque(self, rates: tuple[tuple[float, float], ...], x: float, dt: float) -> float:
        """The torque [rad/s²] the bearing must hold at fraction ``x`` of a step of ``dt`` s to keep the body at rest:
        the aerodynamic torque at ψ̇ = 0 minus the wings' inertial reaction I* (q̈_r − q̈_l), the wing accelerations
        those of the same quadratic in time as :meth:`_rates_at`."""
        rate_r, rate_l = self._rates_at(rates, x)
        accel = [(4.0 * rm - 3.0 * r0 - r1 + 2.0 * x * (2.0 * r0 - 4.0 * rm + 2.0 * r1)) / dt
                 for r0, rm, r1 in zip(*rates)]
        aero = self._derivs(self._i * (rate_r - rate_l), rate_r, rate_l)[1]  # Ω of the wings alone: ψ̇ = 0
        return aero - self._i * (accel[0] - accel[1])

    def _rk4_part(self, *, roll: float, momentum: float, rates, x0: float, x1: float, dt: float,
                  direction: float) -> tuple[float, float, float]:
        """One RK4 step over the part [x0, x1] (fractions) of a step of ``dt`` s, with the Coulomb friction's sign
        held at ``direction`` (+1, -1; 0 for none): a smooth right-hand side, so RK4 keeps its order.

        Returns ψ [rad], Ω and ψ̇ [rad/s] at x1."""
        derivs, viscous, coulomb = self._derivs, self._viscous, self._coulomb * direction
        stage_rates = (self._rates_at(rates, x0), self._rates_at(rates, 0.5 * (x0 + x1)), self._rates_at(rates, x1))

        def with_friction(mom: float, stage: int) -> tuple[float, float]:
            roll_rate, accel = derivs(mom, *stage_rates[stage])
            return roll_rate, accel - viscous * roll_rate - coulomb

        roll, momentum = rk4_momentum_step(derivs=with_friction, roll=roll, momentum=momentum, h=(x1 - x0) * dt)
        end_r, end_l = stage_rates[2]
        return roll, momentum, (momentum - self._i * (end_r - end_l)) / self._den

    def _from_rest(self, *, roll: float, rates, x0: float, dt: float) -> tuple[float, float, float]:
        """The body at rest at fraction ``x0`` of the step: held while the torque on it stays within c, moving off
        (in its direction) from where it first exceeds c; ψ, Ω and ψ̇ at the step's end."""
        coulomb = self._coulomb
        start, held = x0, self._held_torque(rates, x0, dt)
        if abs(held) <= coulomb:
            # Where does it first beat c? Probed at the middle of the rest of the step and at its end, then located.
            beyond = next((x for x in (0.5 * (x0 + 1.0), 1.0) if abs(self._held_torque(rates, x, dt)) > coulomb), None)
            if beyond is None:
                end_r, end_l = rates[2]
                return roll, self._i * (end_r - end_l), 0.0  # held by stiction: Ω is the wings' share alone
            from scipy.optimize import brentq  # here: a second of import the sim without friction never needs

            start = brentq(lambda x: abs(self._held_torque(rates, x, dt)) - coulomb, x0, beyond, xtol=1e-13)
            held = self._held_torque(rates, beyond, dt)
        direction = 1.0 if held > 0.0 else -1.0
        start_r, start_l = self._rates_at(rates, start)
        moved = self._rk4_part(roll=roll, momentum=self._i * (start_r - start_l), rates=rates, x0=start, x1=1.0,
                               dt=dt, direction=direction)
        if moved[2] * direction > 0.0:
            return moved
        end_r, end_l = rates[2]  # moved off and stopped again within the step: at rest at its end
        return roll, self._i * (end_r - end_l), 0.0

    def _friction_step(self, *, dt: float, rates) -> tuple[float, float, float]:
        s = self._state
        if self._coulomb == 0.0:  # viscous only: the right-hand side is smooth through ψ̇ = 0
            return self._rk4_part(roll=s.roll, momentum=s.momentum, rates=rates, x0=0.0, x1=1.0, dt=dt,
                                  direction=0.0)
        if s.roll_rate == 0.0:
            return self._from_rest(roll=s.roll, rates=rates, x0=0.0, dt=dt)
        direction = 1.0 if s.roll_rate > 0.0 else -1.0
        end = self._rk4_part(roll=s.roll, momentum=s.momentum, rates=rates, x0=0.0, x1=1.0, dt=dt,
                             direction=direction)
        if end[2] * direction > 0.0:
            return end
        def rate_at(x: float) -> float:
            # ψ̇ reached zero inside the step: cut the step there (the root of the RK4 map's ψ̇ over a part of it).
            return self._rk4_part(roll=s.roll, momentum=s.momentum, rates=rates, x0=0.0, x1=x, dt=dt,
                                  direction=direction)[2]

        from scipy.optimize import brentq  # (see above)

        crossing = 1.0 if end[2] == 0.0 else brentq(rate_at, 0.0, 1.0, xtol=1e-13)
        roll = self._rk4_part(roll=s.roll, momentum=s.momentum, rates=rates, x0=0.0, x1=crossing, dt=dt,
                              direction=direction)[0]
        return self._from_rest(roll=roll, rates=rates, x0=crossing, dt=dt)
