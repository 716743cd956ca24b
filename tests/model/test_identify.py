"""Identification of C*, I* and the roll bias against an independent truth: the paper's eq. 6 in its ψ̈ form.

The truth here shares no code with the package: its own triangular wing kinematics, the paper's common-axis angles
(φ_r = q_r, φ_l = −q_l), (1 + 2I*) ψ̈ = C* (τ_r* + τ_l*) − I* (φ̈_r + φ̈_l) with τ_i* = −w_i|w_i| (eq. 5, U = 0) or
eq. 7 by Gauss–Legendre quadrature (U > 0), w_i = ψ̇ + φ̇_i, integrated by ``solve_ivp`` (DOP853) between the
kinks. The recordings it makes carry a 4096-counts-per-turn roll encoder with 0.03° noise, a roll bias, and
quantised, noisy wing feedback, sampled on a 500 Hz clock that does not line up with the strokes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rollflap_ros.model.identify import (
    IdentificationError, RigRecording, find_strokes, identify,
)

DEG = math.pi / 180.0
COUNT = 2.0 * math.pi / 4096.0  # one encoder count [rad]
TRUE_C, TRUE_I, TRUE_BIAS = 1.6, 0.12, 0.7 * DEG
RATE_HZ = 500.0

# ------------------------------------------------------------------------------------------- the independent truth


@dataclass(frozen=True)
class Move:
    """One wing motion from rest to rest: signed sweeps [rad], peak times (fractions), duration [s]."""

    sweep_right: float
    sweep_left: float
    peak_right: float
    peak_left: float
    duration: float = 0.1


def _triangular(tau: float, peak: float, rising: bool) -> tuple[float, float, float]:
    """Swept fraction, rate [per τ] and acceleration [per τ²] of a unit triangular-speed stroke (peak speed 2 at
    τ = peak), on the given branch (so that a piece's end point gets that piece's one-sided values)."""
    if rising:
        x = tau / peak
        return peak * x * x, 2.0 * x, 2.0 / peak
    x = (tau - peak) / (1.0 - peak)
    return peak + (1.0 - peak) * (1.0 - (1.0 - x) ** 2), 2.0 * (1.0 - x), -2.0 / (1.0 - peak)


_XI, _XW = np.polynomial.legendre.leggauss(24)  # within 1e-12 of the closed form: the integrand is smooth
_XI, _XW = 0.5 * (_XI + 1.0), 0.5 * _XW


def paper_torque(w: float, u: float) -> float:
    """Eq. 7 with the damping sign: −sign(w) ∫₀¹ 4 sin α_e (ξ u² + ξ³ w²) dξ; eq. 5 (−w|w|) at u = 0."""
    if u == 0.0:
        return -w * abs(w)
    a = abs(w)
    sin_alpha = _XI * a / np.sqrt(u * u + (_XI * a) ** 2)
    return -math.copysign(1.0, w) * float(np.sum(_XW * 4.0 * sin_alpha * (_XI * u * u + _XI**3 * a * a)))


def paper_flight(
    moves: list[Move], *, c_star: float, i_star: float, u: float = 0.0, rest: float = 0.12, mode: str = "recentre",
    initial_rate: float = 0.0, rate_hz: float = RATE_HZ, phase: float = 0.37,
) -> dict[str, np.ndarray]:
    """True roll, roll rate and wing joint angles on a sample clock, from the paper's eq. 6 (ψ̈ form).

    ``mode``: "recentre" (each stroke starts with the body at rest at ψ = 0 and the wings at 0: the sim's trials),
    "rezero" (ψ carries over; the wing joint angles are re-zeroed at each stroke start, the body is not touched) or
    "absolute" (ψ carries over, the wings' angles are absolute: ``moves`` should include the return strokes).
    The first stroke starts after ``rest`` with the body at ψ = 0 turning at ``initial_rate`` [rad/s]; samples at
    (k + phase)/rate_hz [s]. Rates are in rad/s, u = V∞/s̄ in 1/s.
    """
    den = 1.0 + 2.0 * i_star
    starts, t = [], rest
    for mv in moves:
        starts.append(t)
        t += mv.duration + rest
    t_end = t
    samples = (np.arange(int(t_end * rate_hz)) + phase) / rate_hz
    out = {name: np.zeros(samples.size) for name in ("roll", "roll_rate", "wing_right", "wing_left",
                                                     "wing_rate_right", "wing_rate_left")}
    state = np.array([0.0, initial_rate])
    ends = []  # (ψ, ψ̇) at each stroke's end
    base = [0.0, 0.0]  # wing angles at the current stroke's start
    # Before the first stroke the body coasts with the wings at rest: (1 + 2I*) ψ̈ = 2 C* τ*(ψ̇).
    sol = solve_ivp(lambda tt, y: [y[1], 2.0 * c_star * paper_torque(y[1], u) / den], (0.0, rest), state,
                    method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True)
    take = samples < rest
    out["roll"][take], out["roll_rate"][take] = sol.sol(samples[take])
    state = sol.y[:, -1]
    for k, (mv, t0) in enumerate(zip(moves, starts)):
        if mode == "recentre":
            state = np.zeros(2)
        if mode != "absolute":
            base = [0.0, 0.0]
        sweeps, peaks, dur = (mv.sweep_right, mv.sweep_left), (mv.peak_right, mv.peak_left), mv.duration
        t_next = starts[k + 1] if k + 1 < len(moves) else t_end
        knots = sorted({t0, t0 + peaks[0] * dur, t0 + peaks[1] * dur, t0 + dur})
        pieces = [(lo, hi, tuple(0.5 * (lo + hi) < t0 + p * dur for p in peaks))
                  for lo, hi in zip(knots[:-1], knots[1:]) if hi > lo] + [(t0 + dur, t_next, None)]

        def wings(tt: float, rising: tuple[bool, bool] | None) -> list[tuple[float, float, float]]:
            """(q, q̇, q̈) of each wing; on a stroke piece, on that piece's branch (its one-sided values at kinks)."""
            if rising is None:
                return [(b + s, 0.0, 0.0) for b, s in zip(base, sweeps)]
            tau = min(max((tt - t0) / dur, 0.0), 1.0)
            result = []
            for b, s, p, r in zip(base, sweeps, peaks, rising):
                frac, rt, ac = _triangular(min(tau, p) if r else max(tau, p), p, r)
                result.append((b + s * frac, s * rt / dur, s * ac / dur**2))
            return result

        for lo, hi, rising in pieces:
            if hi <= lo:
                continue

            def rhs(tt: float, y: np.ndarray, rising: tuple[bool, bool] | None = rising) -> list[float]:
                (_, qd_r, qdd_r), (_, qd_l, qdd_l) = wings(tt, rising)
                # The paper's common-axis flapping angles: φ_r = q_r, φ_l = −q_l (both about +x).
                phi_d, phi_dd = (qd_r, -qd_l), (qdd_r, -qdd_l)
                torque = paper_torque(y[1] + phi_d[0], u) + paper_torque(y[1] + phi_d[1], u)
                return [y[1], (c_star * torque - i_star * (phi_dd[0] + phi_dd[1])) / den]

            sol = solve_ivp(rhs, (lo, hi), state, method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True)
            assert sol.success, sol.message
            take = np.flatnonzero((samples >= lo) & (samples < hi))
            if take.size:
                out["roll"][take], out["roll_rate"][take] = sol.sol(samples[take])
                for j in take:
                    (q_r, qd_r, _), (q_l, qd_l, _) = wings(float(samples[j]), rising)
                    out["wing_right"][j], out["wing_left"][j] = q_r, q_l
                    out["wing_rate_right"][j], out["wing_rate_left"][j] = qd_r, qd_l
            state = sol.y[:, -1]
            if rising is not None and hi == t0 + dur:
                ends.append(state.copy())
        base = [b + s for b, s in zip(base, sweeps)]
    return {"t": samples, **out, "stroke_end": np.array(ends)}


def measured(truth: dict[str, np.ndarray], *, seed: int, bias: float = TRUE_BIAS, roll_noise: float = 0.03 * DEG,
             wing_noise: float = 0.05 * DEG, rate: bool = True) -> RigRecording:
    """What the rig reports: quantised noisy roll with a bias, quantised noisy wings, roll rate or NaN."""
    rng = np.random.default_rng(seed)
    n = truth["t"].size
    roll = np.round((truth["roll"] + bias + rng.normal(0.0, roll_noise, n)) / COUNT) * COUNT
    wings = [np.round(truth[k] / COUNT) * COUNT + rng.normal(0.0, wing_noise, n) for k in ("wing_right", "wing_left")]
    return RigRecording.from_arrays(t=truth["t"], roll=roll, wing_right=wings[0], wing_left=wings[1],
                                    roll_rate=truth["roll_rate"] if rate else None)


def random_moves(n: int, *, seed: int, mean=(40.0, 130.0), diff=35.0, peaks=(0.2, 0.8),
                 durations=(0.1, 0.1)) -> list[Move]:
    """Strokes of several amplitudes and asymmetric peak times (angles drawn in degrees)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        m, d = rng.uniform(*mean), rng.uniform(-diff, diff)
        out.append(Move((m - d) * DEG, (m + d) * DEG, rng.uniform(*peaks), rng.uniform(*peaks),
                        float(rng.uniform(*durations))))
    return out


def assert_truth(result, *, c_star: float = TRUE_C, i_star: float = TRUE_I, bias: float | None = TRUE_BIAS) -> None:
    """The issue's tolerances (3 % on C*, ±0.02 on I*) and 95 % intervals that cover the hidden values."""
    assert abs(result.c_star / c_star - 1.0) < 0.03, result
    assert result.c_star_ci95[0] <= c_star <= result.c_star_ci95[1], (result.c_star, result.c_star_ci95)
    if result.i_star_ci95 is not None:
        assert abs(result.i_star - i_star) < 0.02, result
        assert result.i_star_ci95[0] <= i_star <= result.i_star_ci95[1], (result.i_star, result.i_star_ci95)
    if bias is None:
        assert result.roll_bias is None and result.roll_bias_ci95 is None
        assert any("bias not determined" in note for note in result.notes)
    else:
        assert result.roll_bias_ci95[0] <= bias <= result.roll_bias_ci95[1], (result.roll_bias, result.roll_bias_ci95)


# ------------------------------------------------------------------------------------------------------ data sets

@pytest.fixture(scope="module")
def campaign():
    """16 strokes of several amplitudes and asymmetric peak times, re-centred before each (the sim's trials)."""
    moves = random_moves(16, seed=1)
    return moves, paper_flight(moves, c_star=TRUE_C, i_star=TRUE_I)


@pytest.fixture(scope="module")
def identified(campaign):
    return identify(recordings=[measured(campaign[1], seed=2)])


@pytest.fixture(scope="module")
def continuous():
    """The same kind of strokes on a rig that never re-centres the body: ψ (and its rate) carry over, the wing
    joint angles are re-zeroed at each stroke start."""
    moves = random_moves(10, seed=3)
    return moves, paper_flight(moves, c_star=TRUE_C, i_star=TRUE_I, mode="rezero", rest=0.15)


# ------------------------------------------------------------------------------------------------------ (a) … (c)

def test_recentred_trials_identify_c_i_and_bias(campaign, identified):
    moves, truth = campaign
    result = identified
    assert_truth(result)
    # Every stroke found; all but the first start from a visible re-centre (the first starts from rest at 0 too,
    # but nothing shows it).
    assert result.n_strokes == len(moves) == 16
    assert sum(s.recentred for s in result.strokes) == 15
    assert result.n_samples == sum(s.n_samples for s in result.strokes) > 16 * 50
    # The fit leaves about the encoder's own error (0.03 deg noise, 0.025 deg quantisation) plus what the wing
    # feedback noise does to the modelled roll.
    assert result.residual_rms_deg < 0.08
    # Much better than the tolerances: what the method actually does with these data.
    assert abs(result.c_star / TRUE_C - 1.0) < 0.01 and abs(result.i_star - TRUE_I) < 0.005
    assert abs(math.degrees(result.roll_bias - TRUE_BIAS)) < 0.01
    record = result.to_record()
    assert record["roll_bias_deg"] == pytest.approx(math.degrees(result.roll_bias))
    assert record["c_star_ci95"] == list(result.c_star_ci95)


def test_encoder_without_roll_rate(campaign):
    result = identify(recordings=[measured(campaign[1], seed=4, rate=False)])
    assert_truth(result)
    assert result.n_strokes == 16
    # The first stroke starts without a visible re-centre and without a measured rate: its rate is fitted.
    assert [s.rate_source for s in result.strokes].count("fitted") == 1


@pytest.fixture(scope="module")
def continuous_identified(continuous):
    return {rate: identify(recordings=[measured(continuous[1], seed=5, rate=rate)]) for rate in (True, False)}


@pytest.mark.parametrize("rate", [True, False], ids=["rate measured", "angles only"])
def test_continuous_rig_carries_roll_over(continuous, continuous_identified, rate):
    moves, truth = continuous
    # The body really carries momentum from stroke to stroke here.
    assert np.max(np.abs(truth["stroke_end"][:, 1])) > 0.5
    result = continuous_identified[rate]
    assert_truth(result, bias=None)
    assert result.n_strokes == len(moves) and not any(s.recentred for s in result.strokes)
    # The wing angles are re-zeroed as each stroke starts, already moving: the momentum then needs the wing rates
    # too, so those initial rates are fitted; the first stroke starts from rest, where a measured rate is used.
    sources = [s.rate_source for s in result.strokes]
    assert sources[0] == ("measured" if rate else "fitted") and set(sources[1:]) == {"fitted"}


def test_continuous_rig_with_return_strokes():
    """The wings fly back up (a slower, symmetric-in-time return) and their angles are absolute: every motion from
    rest to rest is a stroke for the fit, the returns included."""
    down = random_moves(5, seed=6)
    moves = []
    for mv in down:
        moves += [mv, Move(-mv.sweep_right, -mv.sweep_left, 0.5, 0.5, 0.12)]
    truth = paper_flight(moves, c_star=TRUE_C, i_star=TRUE_I, mode="absolute", rest=0.1)
    result = identify(recordings=[measured(truth, seed=7, rate=False)])
    assert_truth(result, bias=None)
    assert result.n_strokes == 10
    assert sum(s.sweep_right < 0 for s in result.strokes) == 5


def test_recentred_and_continuous_agree(identified, continuous_identified):
    other = continuous_identified[True]
    assert other.c_star == pytest.approx(identified.c_star, rel=0.02)
    assert other.i_star == pytest.approx(identified.i_star, abs=0.01)


def test_recordings_stay_separate(campaign):
    """Two files that both start at t = 0 (two sim runs) are two recordings: never interleaved."""
    truth = campaign[1]
    half = truth["t"].size // 2
    parts = []
    for k, sl in enumerate((slice(0, half), slice(half, None))):
        part = {key: value[sl] for key, value in truth.items() if key != "stroke_end"}
        part["t"] = part["t"] - part["t"][0]
        parts.append(measured(part, seed=10 + k))
    result = identify(recordings=parts)
    assert_truth(result)
    assert {s.recording for s in result.strokes} == {0, 1}
    assert result.n_strokes >= 15  # a stroke cut in two by the split is lost


def test_gaps_and_nan_samples_split_the_series(campaign):
    truth = dict(campaign[1])
    rec = measured(truth, seed=12)
    roll = rec.roll.copy()
    roll[300:303] = np.nan  # a dropped reading in the middle of a stroke
    keep = np.ones(rec.t.size, dtype=bool)
    keep[800:820] = False  # 40 ms missing: a gap
    cut = RigRecording(t=rec.t[keep], roll=roll[keep], roll_rate=rec.roll_rate[keep], wing_right=rec.wing_right[keep],
                       wing_left=rec.wing_left[keep])
    windows = find_strokes(recording=cut)
    assert all(not (w.start <= 300 < w.stop) or w.stop <= 300 for w in windows)
    result = identify(recordings=[cut])
    assert_truth(result)
    assert 13 <= result.n_strokes <= 16


def test_forward_speed_given_and_fitted():
    """U > 0 (a wind tunnel): eq. 7 by quadrature in the truth; strokes of several durations share V∞/s̄ = U/t_ref."""
    u_star, t_ref = 1.5, 0.1
    moves = random_moves(8, seed=13, durations=(0.07, 0.15))
    truth = paper_flight(moves, c_star=TRUE_C, i_star=TRUE_I, u=u_star / t_ref)
    rec = measured(truth, seed=14)
    given = identify(recordings=[rec], u_star=u_star, reference_duration=t_ref)
    assert_truth(given)
    assert given.u_star == pytest.approx(u_star) and given.u_star_ci95 is None
    fitted = identify(recordings=[rec], fit_u=True, reference_duration=t_ref)
    assert_truth(fitted)
    assert fitted.u_star_ci95[0] <= u_star <= fitted.u_star_ci95[1]
    assert abs(fitted.u_star - u_star) < 0.3
    # Ignoring the free stream biases C* (the air's damping is then put on C*).
    still = identify(recordings=[rec], reference_duration=t_ref)
    assert still.c_star > given.c_star


# ------------------------------------------------------------------------------------------------------ (d) errors

def test_symmetric_strokes_do_not_determine_i_star():
    """Both wings alike in every stroke: I* enters only through 1 + 2I* with C*. A body already turning gives the
    data something to fit (C*/(1 + 2I*)); with I* fixed, C* follows."""
    rng = np.random.default_rng(15)
    moves = [Move(s, s, p, p) for s, p in zip(rng.uniform(40, 140, 6) * DEG, rng.uniform(0.2, 0.8, 6))]
    truth = paper_flight(moves, c_star=TRUE_C, i_star=TRUE_I, mode="rezero", initial_rate=6.0, rest=0.05)
    rec = measured(truth, seed=16)
    with pytest.raises(IdentificationError, match=r"I\* is not determined.*C\*/\(1 \+ 2I\*\)") as error:
        identify(recordings=[rec])
    assert error.value.parameter == "i_star"
    fixed = identify(recordings=[rec], i_star=TRUE_I)
    assert fixed.i_star == TRUE_I and fixed.i_star_ci95 is None and fixed.fitted == ("c_star",)
    assert_truth(fixed, bias=None)


def test_still_body_does_not_determine_c_star():
    """Symmetric strokes from rest, re-centred: the body never rolls, whatever C* and I* are."""
    moves = [Move(s * DEG, s * DEG, 0.4, 0.4) for s in (50, 90, 130, 70)]
    truth = paper_flight(moves, c_star=TRUE_C, i_star=TRUE_I)
    with pytest.raises(IdentificationError, match="C\\* is not determined: the body did not roll") as error:
        identify(recordings=[measured(truth, seed=17)])
    assert error.value.parameter == "c_star"


def test_too_few_samples():
    truth = paper_flight([Move(60 * DEG, 120 * DEG, 0.7, 0.3)], c_star=TRUE_C, i_star=TRUE_I, rate_hz=150.0,
                         rest=0.03)
    with pytest.raises(IdentificationError, match="too few samples") as error:
        identify(recordings=[measured(truth, seed=18)])
    assert error.value.parameter == "samples"


def test_no_strokes():
    t = np.arange(500) / 500.0
    rec = RigRecording.from_arrays(t=t, roll=np.full(500, 0.01), wing_right=np.zeros(500), wing_left=np.zeros(500))
    with pytest.raises(IdentificationError, match="no strokes found") as error:
        identify(recordings=[rec])
    assert error.value.parameter == "strokes"


def test_one_amplitude_still_determines_c_and_i():
    """One stroke shape flown again and again: output error with the measured wing motion still separates C* (the
    torque, ∝ q̇²) from I* (the reaction, ∝ q̈) over the time course of each stroke. Not an error; noted."""
    moves = [Move(60 * DEG, 120 * DEG, 0.72, 0.28)] * 8
    truth = paper_flight(moves, c_star=TRUE_C, i_star=TRUE_I)
    result = identify(recordings=[measured(truth, seed=19)])
    assert_truth(result)
    assert any("one operating point" in note for note in result.notes)


def test_invalid_arguments():
    rec = RigRecording.from_arrays(t=[0.0, 1.0], roll=[0.0, 0.0], wing_right=[0.0, 0.0], wing_left=[0.0, 0.0])
    with pytest.raises(ValueError, match="reference_duration"):
        identify(recordings=[rec], u_star=1.0)
    with pytest.raises(ValueError, match="at least one recording"):
        identify(recordings=[])
    with pytest.raises(ValueError, match="samples, t has"):
        RigRecording(t=[0.0, 1.0], roll=[0.0], roll_rate=[0.0], wing_right=[0.0], wing_left=[0.0])


# ------------------------------------------------------------------------------------------------------ (g) use

def test_identified_planner_leaves_5x_less_residual_rate(identified):
    """Plan a 30 deg stroke with the wrong model (C* = 1, I* = 0) and with the identified one; fly both on the truth
    at the hidden values: the identified plan leaves at least 5x less roll rate at the stroke's end."""
    from rollflap_ros.model.inverse import PlannerPolicy, RollPlanner
    from rollflap_ros.model.params import ModelParams

    rates = {}
    for name, params in (("wrong", ModelParams(c_star=1.0, i_star=0.0)), ("identified", identified.model_params())):
        # 30 deg is on the planner's line at the nominal mean sweep: no widening needed (a smaller table to build).
        planner = RollPlanner(params=params, reference_duration=0.1, policy=PlannerPolicy(widen=False))
        plan = planner.plan(roll=math.radians(30.0), stroke_duration=0.1)
        assert plan.feasible, plan.reason
        flown = paper_flight([Move(plan.sweep_right, plan.sweep_left, plan.peak_right, plan.peak_left, 0.1)],
                             c_star=TRUE_C, i_star=TRUE_I, rest=0.01)
        roll, rate = flown["stroke_end"][0]
        rates[name] = rate
        if name == "identified":
            assert math.degrees(roll) == pytest.approx(30.0, abs=0.3)
    assert abs(rates["identified"]) * 5.0 <= abs(rates["wrong"]), rates
