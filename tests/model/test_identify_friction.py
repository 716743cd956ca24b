"""Identification of the bearing friction (b, c) with C*, I* against independent truths.

Truths: the paper's eq. 6 in its ψ̈ form with the bearing's torques added, (1 + 2I*) ψ̈ = C* (τ_r* + τ_l*) −
I* (φ̈_r + φ̈_l) − b ψ̇ − c sign ψ̇ (the sim's model, per body inertia), integrated by ``solve_ivp`` (DOP853) between
the kinks with an event at ψ̇ = 0: there the body stops, and stays while the torque the bearing must hold,
C* (τ_r* + τ_l*) − I* (φ̈_r + φ̈_l) at ψ̇ = 0, is within c; it moves off where that torque first exceeds c (brentq).
It shares no code with the package (the wing kinematics, the torque and the recording's sensor model are those of
tests/model/test_identify.py). And, second, :class:`rollflap_ros.sim.rig.RigSimulator` itself flying a continuous
rig (down-strokes and returns, the roll carried over), recorded by an encoder alone. The roll is recorded at 500 Hz
with a 4096-counts-per-turn encoder, 0.03° noise and a bias, the wings quantised with 0.05° noise.

The friction shows where the body coasts after a stroke, and the trials here rest 0.35 s after each 0.1 s stroke:
with b = 0.5 1/s and c = 2 rad/s² a body that leaves a stroke at 1-3 rad/s loses most of its rate in the coast
(the roll differs from the frictionless truth's by up to 5°; the noise is 0.03°).
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_identify import (  # noqa: E402
    DEG, TRUE_BIAS, TRUE_C, TRUE_I, Move, _triangular, measured, paper_torque, random_moves,
)

from rollflap_ros.model.identify import identify  # noqa: E402

TRUE_B, TRUE_COULOMB = 0.5, 2.0  # bearing friction: b [1/s], c [rad/s²]
COAST = 0.35  # rest after each stroke [s]


# ------------------------------------------------------------------------------------------- the independent truth

def _pieces(moves: list[Move], *, rest: float, mode: str):
    """The time line as smooth pieces (lo, hi, wings(t) → ((q, q̇, q̈) right, left), re-centre at lo)."""
    pieces, t, base = [], rest, [0.0, 0.0]
    pieces.append((0.0, rest, lambda tt, b=(0.0, 0.0): [(b[0], 0.0, 0.0), (b[1], 0.0, 0.0)], False))
    for mv in moves:
        t0, dur = t, mv.duration
        if mode != "absolute":
            base = [0.0, 0.0]
        sweeps, peaks = (mv.sweep_right, mv.sweep_left), (mv.peak_right, mv.peak_left)
        knots = sorted({t0, t0 + peaks[0] * dur, t0 + peaks[1] * dur, t0 + dur})
        for k, (lo, hi) in enumerate(zip(knots[:-1], knots[1:])):
            rising = tuple(0.5 * (lo + hi) < t0 + p * dur for p in peaks)

            def wings(tt, rising=rising, t0=t0, dur=dur, sweeps=sweeps, peaks=peaks, b=tuple(base)):
                tau = min(max((tt - t0) / dur, 0.0), 1.0)
                out = []
                for b_, s, p, r in zip(b, sweeps, peaks, rising):
                    frac, rt, ac = _triangular(min(tau, p) if r else max(tau, p), p, r)
                    out.append((b_ + s * frac, s * rt / dur, s * ac / dur**2))
                return out

            pieces.append((lo, hi, wings, mode == "recentre" and k == 0))
        base = [b + s for b, s in zip(base, sweeps)]
        t = t0 + dur + rest
        pieces.append((t0 + dur, t, lambda tt, b=tuple(base): [(b[0], 0.0, 0.0), (b[1], 0.0, 0.0)], False))
    return pieces, t


def friction_flight(moves: list[Move], *, c_star: float, i_star: float, viscous: float, coulomb: float,
                    rest: float = COAST, mode: str = "recentre", rate_hz: float = 500.0, phase: float = 0.37,
                    u: float = 0.0) -> dict[str, np.ndarray]:
    """True roll, roll rate and wing angles on a sample clock (as test_identify.paper_flight), with bearing friction.

    ``mode``: "recentre" (each stroke starts with the body at rest at ψ = 0: the sim's trials), "rezero" (ψ carries
    over, the wing angles are re-zeroed at each stroke start) or "absolute" (ψ carries over, absolute wing angles).
    Each stroke is followed by ``rest`` s of coast (the first one starts after ``rest`` s at rest).
    """
    den = 1.0 + 2.0 * i_star
    pieces, t_end = _pieces(moves, rest=rest, mode=mode)
    samples = (np.arange(int(t_end * rate_hz)) + phase) / rate_hz
    out = {k: np.full(samples.size, np.nan) for k in ("roll", "roll_rate", "wing_right", "wing_left")}
    stops = []  # times the body came to rest

    def held(wings, tt: float) -> float:
        """The torque (per body inertia, rad/s²) a bearing must hold to keep the body at rest: ψ̇ = 0 in eq. 6."""
        (_, qd_r, qdd_r), (_, qd_l, qdd_l) = wings(tt)
        # The paper's common-axis angles: φ_r = q_r, φ_l = −q_l.
        return c_star * (paper_torque(qd_r, u) + paper_torque(-qd_l, u)) - i_star * (qdd_r - qdd_l)

    def record(lo: float, hi: float, fn) -> None:
        take = np.flatnonzero((samples >= lo) & (samples < hi))
        for j in take:
            out["roll"][j], out["roll_rate"][j] = fn(samples[j])

    y = np.zeros(2)
    stuck = True  # the first stroke starts from rest
    for lo, hi, wings, recentre in pieces:
        if recentre:
            y, stuck = np.zeros(2), True
        take = np.flatnonzero((samples >= lo) & (samples < hi))
        for j in take:
            (q_r, _, _), (q_l, _, _) = wings(float(samples[j]))
            out["wing_right"][j], out["wing_left"][j] = q_r, q_l
        t = lo
        while t < hi:
            if stuck:
                h0 = held(wings, t)
                if abs(h0) > coulomb:
                    start, direction = t, math.copysign(1.0, h0)
                else:
                    grid = np.linspace(t, hi, 65)
                    over = [abs(held(wings, g)) > coulomb for g in grid]
                    if not any(over):
                        psi = float(y[0])
                        record(t, hi, lambda tt, psi=psi: (psi, 0.0))
                        t = hi
                        continue
                    k = over.index(True)
                    start = brentq(lambda tt: abs(held(wings, tt)) - coulomb, grid[k - 1], grid[k], xtol=1e-14)
                    direction = math.copysign(1.0, held(wings, grid[k]))
                    psi = float(y[0])
                    record(t, start, lambda tt, psi=psi: (psi, 0.0))
                stuck, t = False, start
            else:
                direction = math.copysign(1.0, y[1])

            def rhs(tt, yy, direction=direction):
                (_, qd_r, qdd_r), (_, qd_l, qdd_l) = wings(tt)
                torque = paper_torque(yy[1] + qd_r, u) + paper_torque(yy[1] - qd_l, u)
                return [yy[1], (c_star * torque - i_star * (qdd_r - qdd_l) - viscous * yy[1]
                                - coulomb * direction) / den]

            def halt(tt, yy, direction=direction):
                return yy[1] * direction

            halt.terminal, halt.direction = True, -1.0
            sol = solve_ivp(rhs, (t, hi), y, method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True,
                            events=halt if coulomb > 0.0 else None)
            assert sol.success, sol.message
            t_stop = float(sol.t[-1])
            record(t, t_stop if t_stop < hi else hi, lambda tt, sol=sol: tuple(sol.sol(tt)))
            y = sol.y[:, -1].copy()
            if coulomb > 0.0 and sol.status == 1:  # ψ̇ reached 0: at rest, or reversing at once
                y[1] = 0.0
                stuck = True
                stops.append(t_stop)
            t = t_stop
    assert not np.isnan(out["roll"]).any()
    return {"t": samples, **out, "stops": np.array(stops)}


def rig_flight(moves: list[Move], *, c_star: float, i_star: float, viscous: float, coulomb: float,
               rest: float = COAST, rate_hz: float = 500.0, physics: int = 4) -> dict[str, np.ndarray]:
    """The same time line flown by the sim's :class:`RigSimulator` on a continuous rig (absolute wing angles, the
    roll carried over), ``physics`` steps per sample interval, each split at the kinks, with the wings' exact rates at
    the ends and the middle of every step (the wing motion is the test's own triangular profile)."""
    from rollflap_ros.model.params import ModelParams
    from rollflap_ros.sim.rig import RigSimulator

    pieces, t_end = _pieces(moves, rest=rest, mode="absolute")
    rig = RigSimulator(params=ModelParams(c_star=c_star, i_star=i_star), stroke_duration=0.1,
                       bearing_viscous=viscous, bearing_coulomb=coulomb)
    samples = np.arange(int(t_end * rate_hz)) / rate_hz
    out = {k: np.zeros(samples.size) for k in ("roll", "roll_rate", "wing_right", "wing_left")}
    grid = np.unique(np.concatenate([np.linspace(0.0, samples[-1], (samples.size - 1) * physics + 1),
                                     [p[0] for p in pieces if 0.0 < p[0] < samples[-1]]]))
    lows = np.array([p[0] for p in pieces])
    k = 0
    for a, b in zip(np.concatenate([[0.0], grid[:-1]]), grid):
        if b > a:
            wings = pieces[int(np.searchsorted(lows, 0.5 * (a + b), side="right")) - 1][2]
            (q_r, r_r, _), (q_l, r_l, _) = wings(b)
            (_, m_r, _), (_, m_l, _) = wings(0.5 * (a + b))
            rig.step(dt=b - a, wing_right=q_r, wing_left=q_l, wing_rate_right=r_r, wing_rate_left=r_l,
                     wing_rates_mid=(m_r, m_l))
        while k < samples.size and samples[k] <= b + 1e-12:
            s = rig.state
            out["roll"][k], out["roll_rate"][k], out["wing_right"][k], out["wing_left"][k] = (
                s.roll, s.roll_rate, s.wing_right, s.wing_left)
            k += 1
    return {"t": samples, **out}


# ------------------------------------------------------------------------------------------------ the truths agree

def test_the_two_truths_agree():
    """The paper-form truth (solve_ivp, events) and the sim's RigSimulator fly the same down-stroke, coast, return and
    coast on a continuous rig with friction to within 1e-6 rad (measured 1e-7): the friction, stiction included, is
    one model in both."""
    moves = [Move(50 * DEG, 120 * DEG, 0.7, 0.3), Move(-50 * DEG, -120 * DEG, 0.5, 0.5, 0.12)]
    paper = friction_flight(moves, c_star=TRUE_C, i_star=TRUE_I, viscous=TRUE_B, coulomb=TRUE_COULOMB, rest=0.5,
                            mode="absolute", phase=0.0)
    rig = rig_flight(moves, c_star=TRUE_C, i_star=TRUE_I, viscous=TRUE_B, coulomb=TRUE_COULOMB, rest=0.5)
    n = min(paper["t"].size, rig["t"].size)
    assert np.max(np.abs(paper["roll"][:n] - rig["roll"][:n])) < 1e-6
    # The body stops in the coast after the down-stroke (0.6 s to 1.1 s) and both hold it there until the return:
    # ψ̇ exactly 0 from the stop on.
    stop = float(paper["stops"][0])
    assert 0.6 < stop < 1.1
    held = (paper["t"][:n] > stop + 0.002) & (paper["t"][:n] < 1.1)
    assert held.sum() > 20 and np.all(paper["roll_rate"][:n][held] == 0.0) and np.all(rig["roll_rate"][:n][held] == 0.0)
    # The friction matters: the roll differs from the frictionless truth's by far more than the encoder's noise.
    free = friction_flight(moves, c_star=TRUE_C, i_star=TRUE_I, viscous=0.0, coulomb=0.0, rest=0.5, mode="absolute",
                           phase=0.0)
    assert np.max(np.abs(paper["roll"] - free["roll"])) > 1.0 * DEG


# ------------------------------------------------------------------------------------------------------ the fits

def assert_friction(result, *, c_star: float = TRUE_C, i_star: float = TRUE_I, viscous: float = TRUE_B,
                    coulomb: float = TRUE_COULOMB, tol_b: float = 0.15, tol_c: float = 0.15) -> None:
    """C* within 2 %, I* within 0.01, b and c within ``tol_b`` [1/s] and ``tol_c`` [rad/s²], and the 95 % intervals
    of all four cover the hidden values."""
    assert abs(result.c_star / c_star - 1.0) < 0.02, result.c_star
    assert abs(result.i_star - i_star) < 0.01, result.i_star
    assert abs(result.bearing_viscous - viscous) < tol_b, result.bearing_viscous
    assert abs(result.bearing_coulomb - coulomb) < tol_c, result.bearing_coulomb
    for name, value in (("c_star", c_star), ("i_star", i_star), ("bearing_viscous", viscous),
                        ("bearing_coulomb", coulomb)):
        lo, hi = getattr(result, f"{name}_ci95")
        assert lo <= value <= hi, (name, lo, value, hi)
    assert result.bearing_viscous >= 0.0 and result.bearing_coulomb >= 0.0
    assert result.bearing_viscous_se > 0.0 and result.bearing_coulomb_se > 0.0


@pytest.fixture(scope="module")
def trials():
    """5 re-centred trials (the sim's), each a 0.1 s stroke and 0.35 s of coast, friction hidden; rate measured."""
    truth = friction_flight(random_moves(5, seed=41), c_star=TRUE_C, i_star=TRUE_I, viscous=TRUE_B,
                            coulomb=TRUE_COULOMB)
    rec = measured(truth, seed=42)
    return rec, identify(recordings=[rec], fit_friction=True)


def test_recentred_trials_identify_friction(trials):
    rec, result = trials
    assert_friction(result)
    # Much better than the tolerances (measured: b 0.497 ± 0.108, c 1.997 ± 0.052, C* -0.01 %, I* -0.0002).
    assert abs(result.bearing_viscous - TRUE_B) < 0.05 and abs(result.bearing_coulomb - TRUE_COULOMB) < 0.05
    assert result.fitted == ("c_star", "i_star", "roll_bias", "bearing_viscous", "bearing_coulomb")
    assert result.roll_bias_ci95[0] <= TRUE_BIAS <= result.roll_bias_ci95[1]
    # Every stroke is found and followed by its coast (the rest up to the next re-centre), which starts from its own
    # measured rate; the strokes' windows are the frictionless fit's own.
    strokes = [w for w in result.strokes if not w.coast]
    coasts = [w for w in result.strokes if w.coast]
    assert result.n_strokes == len(strokes) == 5 and len(coasts) >= 4
    assert all(c.rate_source == "measured" and c.motion_start == c.motion_stop == c.start for c in coasts)
    assert all(any(c.start == s.stop for s in strokes) for c in coasts)
    assert sum(c.n_samples for c in coasts) > 4 * 0.25 * 500
    plain = identify(recordings=[rec])
    assert [(w.start, w.stop) for w in plain.strokes] == [(w.start, w.stop) for w in strokes]
    # The fit leaves the encoder's own error over strokes and coasts alike.
    assert result.residual_rms_deg < 0.05
    assert any("coasts after the strokes" in note for note in result.notes)


def test_record_reports_friction(trials):
    rec, result = trials
    record = result.to_record()
    assert record["bearing_viscous"] == result.bearing_viscous
    assert record["bearing_coulomb_ci95"] == list(result.bearing_coulomb_ci95)
    assert record["bearing_viscous_se"] == result.bearing_viscous_se
    assert record["fitted"][-2:] == ["bearing_viscous", "bearing_coulomb"]
    # Not fitted: 0.0 (what the frictionless model assumed, as a given U is reported), no interval, no error; the
    # record's other keys are those it always had.
    plain = identify(recordings=[rec])
    assert (plain.bearing_viscous, plain.bearing_coulomb) == (0.0, 0.0)
    assert plain.bearing_viscous_ci95 is plain.bearing_coulomb_ci95 is plain.bearing_viscous_se is None
    old = plain.to_record()
    friction_keys = {k for k in old if k.startswith("bearing_")}
    assert friction_keys == {"bearing_viscous", "bearing_coulomb", "bearing_viscous_ci95", "bearing_coulomb_ci95",
                             "bearing_viscous_se", "bearing_coulomb_se"}
    assert list(old)[-6:] == sorted(friction_keys, key=list(old).index)
    assert old["bearing_viscous_ci95"] is None and "bearing_viscous" not in old["fitted"]
    assert [k for k in record if not k.startswith("bearing_")] == [k for k in old if not k.startswith("bearing_")]


def test_frictionless_recording_gives_no_friction():
    """A rig without friction, fitted with it: b and c come out near 0 (their intervals reach 0), C* and I* as
    without. An encoder alone (no roll rate): every coast starts from a fitted rate."""
    truth = friction_flight(random_moves(4, seed=41), c_star=TRUE_C, i_star=TRUE_I, viscous=0.0, coulomb=0.0)
    result = identify(recordings=[measured(truth, seed=42, rate=False)], fit_friction=True)
    assert_friction(result, viscous=0.0, coulomb=0.0, tol_b=0.1, tol_c=0.1)
    # Measured: b 0.000 ± 0.037, c 0.000 ± 0.030.
    assert result.bearing_viscous < 0.02 and result.bearing_coulomb < 0.02
    coasts = [w for w in result.strokes if w.coast]
    assert len(coasts) >= 3 and all(w.rate_source == "fitted" for w in coasts)


@pytest.fixture(scope="module")
def continuous():
    """The sim's RigSimulator on a continuous rig, as the roll controller flies it: 3 down-strokes, each followed by a
    return (peak at half of it) 0.05 s later and 0.35 s of coast; the roll carried over, absolute wing angles, the
    roll rate recorded (the sim publishes it)."""
    moves = []
    for mv in random_moves(3, seed=61):
        moves += [mv, Move(-mv.sweep_right, -mv.sweep_left, 0.5, 0.5, 0.12)]
    truth = rig_flight(moves, c_star=TRUE_C, i_star=TRUE_I, viscous=TRUE_B, coulomb=TRUE_COULOMB)
    return measured(truth, seed=62)


def test_sim_rig_identifies_friction(continuous):
    result = identify(recordings=[continuous], fit_friction=True)
    assert_friction(result)  # measured: b 0.461 ± 0.100, c 2.006 ± 0.021, C* +0.04 %, I* -0.003
    assert result.n_strokes == 6 and result.roll_bias is None
    assert sum(w.coast for w in result.strokes) >= 3
    # The frictionless fit of the same recording puts the friction into I*: off by more than 0.015 where the
    # friction fit is within 0.01 (measured: 0.1416 against 0.1171).
    plain = identify(recordings=[continuous])
    assert abs(plain.i_star - TRUE_I) > 0.015


def test_invalid_fit_friction(trials):
    rec, _ = trials
    for bad in ("yes", 1, None):
        with pytest.raises(ValueError, match="fit_friction must be True or False"):
            identify(recordings=[rec], fit_friction=bad)
