"""An independent truth for the flown roll: the paper's equation of motion integrated by solve_ivp.

(1 + 2I*) ψ̈ + I* (φ̈_r + φ̈_l) = C* (τ_r* + τ_l*), with φ̇_r = +q̇_r and φ̇_l = −q̇_l (common-axis signs), the wing
accelerations written out in closed form for the triangular profile (not the package's momentum form, not its RK4),
adaptive DOP853 split at every kink. Used by the return-stroke and closed-loop tests.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from rollflap_ros.model.aero import wing_torque_scalar


def _triangular(sweep: float, peak: float, duration: float, t: float) -> tuple[float, float, float]:
    """Angle [rad], rate [rad/s], acceleration [rad/s²] of one triangular wing stroke of ``duration`` at time t."""
    tau = min(max(t / duration, 0.0), 1.0)
    peak_rate = 2.0 * sweep / duration
    if tau < peak:
        return sweep * tau * tau / peak, peak_rate * tau / peak, peak_rate / (peak * duration)
    if tau >= 1.0:
        return sweep, 0.0, 0.0
    rest = 1.0 - tau
    return sweep - sweep * rest * rest / (1.0 - peak), peak_rate * rest / (1.0 - peak), \
        -peak_rate / ((1.0 - peak) * duration)


def down_motion(*, sweep_right, sweep_left, peak_right, peak_left, duration):
    """Both wings of a triangular down-stroke: (q, q̇, q̈) of each at time t."""
    return lambda t: (_triangular(sweep_right, peak_right, duration, t), _triangular(sweep_left, peak_left, duration, t))


def return_motion(*, sweep_right, sweep_left, duration_right, duration_left):
    """Both wings of a triangular return (peak at half of each wing's own duration), from the sweeps back to 0."""
    def wing(sweep, duration, t):
        q, rate, accel = _triangular(sweep, 0.5, duration, t)
        return sweep - q, -rate, -accel
    return lambda t: (wing(sweep_right, duration_right, t), wing(sweep_left, duration_left, t))


def fly(*, c_star: float, i_star: float, motion, duration: float, kinks, roll: float = 0.0, roll_rate: float = 0.0,
        sample_rate: float | None = None):
    """Fly ``motion`` for ``duration`` s from (roll [rad], roll_rate [rad/s]) at U = 0.

    Returns the end state (roll, roll_rate) and, with ``sample_rate`` [Hz], samples (t, roll, rate, q_r, q_l).
    """
    def rhs(t, y):
        (_, r_r, a_r), (_, r_l, a_l) = motion(t)
        torque = wing_torque_scalar(w=y[1] + r_r, u=0.0) + wing_torque_scalar(w=y[1] - r_l, u=0.0)
        return [y[1], (c_star * torque - i_star * (a_r - a_l)) / (1.0 + 2.0 * i_star)]

    knots = sorted({0.0, duration, *(k for k in kinks if 0.0 < k < duration)})
    y = np.array([roll, roll_rate], dtype=float)
    times = np.arange(0.0, duration + 1e-12, 1.0 / sample_rate) if sample_rate else np.array([])
    rows = []
    for a, b in zip(knots[:-1], knots[1:]):
        sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
        assert sol.success, sol.message
        last = b == knots[-1]
        sel = times[(times >= a) & ((times <= b) if last else (times < b))]
        if sel.size:
            rows.append((sel, sol.sol(sel)))
        y = sol.y[:, -1]
    if not sample_rate:
        return (float(y[0]), float(y[1])), None
    t = np.concatenate([r[0] for r in rows])
    states = np.concatenate([r[1] for r in rows], axis=1)
    wings = np.array([[motion(s)[0][0], motion(s)[1][0]] for s in t])
    return (float(y[0]), float(y[1])), (t, states[0], states[1], wings[:, 0], wings[:, 1])


def kinks_of_down(*, peak_right, peak_left, duration):
    return [p * duration for p in (peak_right, peak_left)]


def kinks_of_return(*, duration_right, duration_left):
    return [0.5 * duration_right, 0.5 * duration_left, min(duration_right, duration_left)]


DEG = math.pi / 180.0


def _scaled(motion, scale: float):
    return lambda t: tuple(tuple(scale * x for x in wing) for wing in motion(t))


def fly_cycle(cycle, *, roll: float, roll_rate: float, c_star: float, i_star: float, down_duration: float,
              sample_rate: float, sweep_scale: float = 1.0):
    """Fly a planned cycle (:func:`rollflap_ros.control.cycle.plan_cycle`: its down-stroke of ``down_duration`` s,
    then its return) from (roll [rad], roll_rate [rad/s]); the end state and the samples a rig would publish (dict of
    t [s], roll [rad], wing_right, wing_left [rad]) with 10 samples of rest before and after.

    ``sweep_scale`` flies every wing angle that many times larger than the samples report (a servo that overshoots
    what its feedback says; 1: as planned)."""
    from rollflap_ros.control.cycle import return_stroke

    down, back = cycle.down, return_stroke(cycle)
    (r1, v1), (t1, q1, _, a1, b1) = fly(
        c_star=c_star, i_star=i_star, duration=down_duration, roll=roll, roll_rate=roll_rate, sample_rate=sample_rate,
        motion=_scaled(down_motion(sweep_right=down.sweep_right, sweep_left=down.sweep_left,
                                   peak_right=down.peak_right, peak_left=down.peak_left, duration=down_duration),
                       sweep_scale),
        kinks=kinks_of_down(peak_right=down.peak_right, peak_left=down.peak_left, duration=down_duration))
    (r2, v2), (t2, q2, _, a2, b2) = fly(
        c_star=c_star, i_star=i_star, duration=back.duration, roll=r1, roll_rate=v1, sample_rate=sample_rate,
        motion=_scaled(return_motion(sweep_right=back.sweep_right, sweep_left=back.sweep_left,
                                     duration_right=back.duration_right, duration_left=back.duration_left),
                       sweep_scale),
        kinks=kinks_of_return(duration_right=back.duration_right, duration_left=back.duration_left))
    rest = np.arange(1, 11) / sample_rate
    before = rest - rest[-1] - 1.0 / sample_rate
    samples = dict(t=np.concatenate([before, t1, down_duration + t2[1:], down_duration + back.duration + rest]),
                   roll=np.concatenate([roll + roll_rate * before, q1, q2[1:], r2 + v2 * rest]),
                   wing_right=np.concatenate([np.zeros(10), a1, a2[1:], np.zeros(10)]) / sweep_scale,
                   wing_left=np.concatenate([np.zeros(10), b1, b2[1:], np.zeros(10)]) / sweep_scale)
    return (r2, v2), samples
