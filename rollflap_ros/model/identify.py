"""Identification of C*, I* (and U, and a roll-encoder bias) from time series of a 1-DOF roll rig.

Pure numpy/scipy; never imports rclpy. The model is the momentum form of docs/model.md §4 in seconds (the torque is
homogeneous of degree 2, so C*·τ*(w, u) with w in rad/s and u = V∞/s̄ = U/t_f,ref in 1/s is ψ̈ in rad/s²):

```text
Ω = (1 + 2I*) ψ̇ + I* (q̇_r − q̇_l)          Ω̇ = C* [τ*(ψ̇ + q̇_r, u) + τ*(ψ̇ − q̇_l, u)]
```

Only wing *rates* enter the right-hand side (no wing accelerations). Method, per call of :func:`identify`:

1. **Strokes** (:func:`find_strokes`). Each recording is cut into continuous pieces at time gaps and NaN samples,
   at steps of the roll (the body re-centred: back at the rig's zero, at rest) and at steps of a wing (its joint angle
   re-zeroed to a new stroke-start pose). Within a piece a stroke is a run of wing motion from rest (or from a
   re-centre or re-zero) to rest (or the piece's end); its window adds rest samples before and after.
2. **Initial state** of each window. Re-centred: ψ = 0 plus the encoder bias, Ω = 0. Otherwise ψ(t0) is a free
   offset (ψ carries over: a bias cannot be told from where the body stood) and ψ̇(t0) the measured roll rate when
   the window starts with the wings at rest, else a free parameter.
3. **Wing rates** by local quadratic regression of the measured angles (Savitzky–Golay on any time grid): centred
   3-point fits for noisy feedback (wider only above 0.15° of noise), 5-point fits that avoid the triangular
   profile's kinks for noise-free angles (:func:`_half_width` has the measured trade-off).
4. **Start values** from the linear regression of the twice-integrated momentum form,
   (1 + 2I*)(ψ − ψ0) + I* Δ(q_r − q_l) − Ω0 (t − t0) = C* ∬(τ_r* + τ_l*) dt², ψ̇ from the smoothed roll.
5. **Output error**: RK4 over every window at once (a step per sample interval, sub-stepped when C* makes it stiff;
   vectorised across strokes and across the parameter sets of a finite-difference Jacobian), ψ compared with the
   measured roll by ``scipy.optimize.least_squares``. The offsets (linear) are projected out exactly (variable
   projection); all free initial rates are perturbed in one run (each moves only its own window).
6. **Uncertainty**: σ² (JᵀJ)⁻¹ at the optimum (σ² the residual variance), widened by (1 + ρ)/(1 − ρ) for a positive
   lag-1 autocorrelation ρ of the residuals, or to the per-stroke cluster-robust covariance where that is larger,
   plus a systematic allowance for the rate estimate (the shift of the estimates when the fits are one sample
   wider);
   95 % intervals with Student's t.

What the data must contain, checked with a specific :class:`IdentificationError`: strokes at all; enough samples;
roll of the body beyond the noise (or a rolling body to start from); for I*, unequal motion of the two wings (with
q_r − q_l constant in every stroke, I* acts only through 1 + 2I* with C*, so only C*/(1 + 2I*) is determined: fix I*
then); and, after the fit, a standard error of C* below 25 % and of I* below 0.25. One stroke shape flown again and
again is *not* such a case: the time course of each stroke separates C* (torque ∝ q̇²) from I* (reaction ∝ q̈); the
result then carries a note.

**Bearing friction** (``fit_friction``, off by default): the sim's model (:class:`rollflap_ros.sim.rig.RigSimulator`),
Ω̇ = C* (τ_r* + τ_l*) − b ψ̇ − c sign ψ̇ with stiction, b [1/s] and c [rad/s²] per body inertia, fitted (>= 0) with the
rest. Friction shows where the body coasts after a stroke, so each stroke's window is followed by a *coast* window
(:func:`_coasts`): the rest up to the next re-centre, re-zero or stroke, from its own start rate and offset (the
modelled end rate of a stroke carries the wing-rate estimate's error, which a long coast would turn into b and c).
Where the wings rest their rates are taken as 0 (noisy estimated rates would drag a slow body). Coulomb friction is
discontinuous at ψ̇ = 0: each RK4 step holds its sign, and a sample interval in which the body stops, or may move off
from rest, is integrated in sub-steps with the stop and the break-away located (:func:`_friction_run`). b and c are
told apart by how the coast decelerates: Coulomb friction at a constant rate, viscous in proportion to ψ̇, the air
(U = 0) in proportion to ψ̇|ψ̇|; at U > 0 the air's damping is itself nearly linear in a slow ψ̇ and b becomes hard to
tell from C*·U.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy import optimize, special

from rollflap_ros.base import checks

from .aero import wing_torque
from .params import (BEARING_COULOMB_RANGE, BEARING_VISCOUS_RANGE, C_STAR_RANGE, I_STAR_RANGE, U_STAR_RANGE,
                     ModelParams)

__all__ = [
    "FRICTION_POST_FRACTION",
    "IdentificationError",
    "IdentificationResult",
    "RigRecording",
    "StrokeDetection",
    "StrokeWindow",
    "find_strokes",
    "identify",
]

_DEG = math.pi / 180.0
# With fit_friction each stroke is followed by its coast, at most this many times the stroke's own samples (a 0.1 s
# stroke: up to 2 s; the stroke's window keeps 0.3 times, StrokeDetection.post_fraction).
FRICTION_POST_FRACTION = 20.0
# RK4 sub-steps of a sample interval in which the friction has an event (a stop, a body at rest that may move off):
# within a stroke the torque on the body can swing through ±c and back within one sample interval.
_EVENT_SUBSTEPS = 4


class IdentificationError(ValueError):
    """The data cannot determine what was asked for.

    Attributes
    ----------
    parameter : str
        What is not determined: "c_star", "i_star", "u_star", "bearing_viscous", "bearing_coulomb", "strokes" or
        "samples".
    """

    def __init__(self, message: str, *, parameter: str) -> None:
        super().__init__(message)
        self.parameter = parameter


@dataclass(frozen=True)
class RigRecording:
    """Time series of a 1-DOF roll rig, one sample per row.

    Attributes
    ----------
    t : numpy.ndarray
        Sample times in s, in recording order (normally increasing; a step back or a long gap splits the series).
    roll : numpy.ndarray
        Measured body roll ψ in rad, REP 103 (+ = right bank, right-handed about +x), bias included.
    roll_rate : numpy.ndarray
        Measured ψ̇ in rad/s, or NaN where the sensor gives none (an encoder: angles only).
    wing_right, wing_left : numpy.ndarray
        Wing joint angles q_r, q_l in rad, down-stroke positive, from the stroke-start pose.
    """

    t: np.ndarray
    roll: np.ndarray
    roll_rate: np.ndarray
    wing_right: np.ndarray
    wing_left: np.ndarray

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("t", "roll", "roll_rate", "wing_right", "wing_left"):
            value = np.array(getattr(self, name), dtype=float).ravel()
            arrays[name] = value
        n = arrays["t"].size
        for name, value in arrays.items():
            if value.size != n:
                raise ValueError(f"{name} has {value.size} samples, t has {n}")
            object.__setattr__(self, name, value)

    @classmethod
    def from_arrays(
        cls, *, t: Sequence[float], roll: Sequence[float], wing_right: Sequence[float], wing_left: Sequence[float],
        roll_rate: Sequence[float] | None = None,
    ) -> RigRecording:
        """A recording from arrays (s, rad, rad/s); ``roll_rate`` None means none measured (all NaN)."""
        n = np.asarray(t).size
        rate = np.full(n, np.nan) if roll_rate is None else roll_rate
        return cls(t=t, roll=roll, roll_rate=rate, wing_right=wing_right, wing_left=wing_left)

    def __len__(self) -> int:
        return int(self.t.size)


@dataclass(frozen=True)
class StrokeDetection:
    """Settings of :func:`find_strokes` (angles in rad).

    Attributes
    ----------
    roll_jump : float
        Smallest roll step between two samples that counts as a re-centre (the floor; 10× the roll noise if larger).
    wing_jump : float
        Smallest wing step between two samples that counts as a re-zeroed wing (floor; 10× the wing noise if larger).
    jump_ratio : float
        A step counts only if it stands out this many times against the neighbouring changes of step (a real motion
        changes its steps gradually).
    gap_factor : float
        A sample interval longer than this many median intervals (or one <= 0) splits the series.
    motion_speed : float
        Floor of the wing-speed threshold, as a change over two sample intervals (8.5× the wing noise if larger).
    min_excursion : float
        A run of motion with a smaller excursion of both wings is noise, not a stroke (floor; 20× the noise if larger).
    merge_gap : int
        Runs of motion separated by at most this many samples are one stroke.
    pre_fraction, post_fraction : float
        Rest kept before and after the motion, as fractions of the motion's sample count (at least ``min_margin``
        samples when available; windows of neighbouring strokes never overlap).
    min_margin : int
        Fewest rest samples kept on either side when available.
    min_samples : int
        Shortest window in samples.
    """

    roll_jump: float = 0.2 * _DEG
    wing_jump: float = 0.3 * _DEG
    jump_ratio: float = 4.0
    gap_factor: float = 5.0
    motion_speed: float = 0.05 * _DEG
    min_excursion: float = 0.5 * _DEG
    merge_gap: int = 3
    pre_fraction: float = 0.1
    post_fraction: float = 0.3
    min_margin: int = 3
    min_samples: int = 8


@dataclass(frozen=True)
class StrokeWindow:
    """One stroke found in a recording: the samples the fit uses and what is known of its initial state.

    Attributes
    ----------
    recording : int
        Index of the recording it comes from.
    start, stop : int
        Sample range [start, stop) of the window (rest before the motion, the motion, rest after).
    motion_start, motion_stop : int
        Sample range [motion_start, motion_stop) where the wings move.
    t_start : float
        Time of the window's first sample, s.
    duration : float
        Duration of the wing motion, s (from the first to the last moving sample, one interval added).
    sweep_right, sweep_left : float
        Net change of each wing's joint angle over the motion, rad (down-stroke positive).
    recentred : bool
        The body was re-centred just before: ψ = 0 (plus the bias) and at rest at the start.
    rate_source : str
        Where ψ̇ at the start comes from: "recentred" (0), "measured" (a window that starts with the wings at
        rest) or "fitted".
    truncated : bool
        The wings were still moving at the end of the piece (an interrupted stroke; kept).
    coast : bool
        Not a stroke but the coast after one (``identify(fit_friction=True)``): the rest after the stroke's window,
        the wings still (``motion_start`` = ``motion_stop`` = ``start``, duration and sweeps 0), from its own
        initial rate.
    """

    recording: int
    start: int
    stop: int
    motion_start: int
    motion_stop: int
    t_start: float
    duration: float
    sweep_right: float
    sweep_left: float
    recentred: bool
    rate_source: str
    truncated: bool = False
    coast: bool = False

    @property
    def n_samples(self) -> int:
        """Samples in the window."""
        return self.stop - self.start


@dataclass(frozen=True)
class IdentificationResult:
    """Estimates and what they rest on. Angles in rad unless the name ends in ``_deg``.

    Attributes
    ----------
    c_star, i_star, u_star : float
        Estimates; ``u_star`` is U = V∞ t_f/s̄ at ``reference_duration`` (given, not fitted, unless ``fitted`` has it).
    reference_duration : float
        t_f in s at which ``u_star`` holds: the one given, else the median motion duration (rounded to 1 ms).
    roll_bias : float or None
        Encoder bias (measured − true roll) in rad; None when no stroke started from a known roll (no re-centre).
    c_star_ci95, i_star_ci95, u_star_ci95, roll_bias_ci95 : tuple of float or None
        95 % confidence intervals [lo, hi] (None for what was not fitted).
    c_star_se, i_star_se, u_star_se, roll_bias_se : float or None
        Standard errors (noise, scatter between strokes and the rate estimate's systematic allowance).
    c_star_se_noise, i_star_se_noise : float or None
        The part from noise and the scatter between strokes alone (no systematic allowance).
    correlation : float
        Correlation of the C* and I* estimates (NaN when I* was fixed).
    residual_rms : float
        RMS of measured − modelled roll over the samples used, rad.
    n_strokes, n_samples : int
        Strokes (coasts not counted) and samples (coasts included) used.
    n_parameters : int
        Parameters estimated, nuisance ones (offsets, initial rates) included.
    fitted : tuple of str
        Names of the global parameters that were fitted ("c_star", "i_star", "u_star", "roll_bias").
    initial : tuple of float
        Start values (C*, I*) of the output-error fit (from the regression unless given).
    strokes : tuple of StrokeWindow
        The windows used (with ``fit_friction``, the coasts after the strokes too: ``coast`` True).
    stroke_rms : tuple of float
        Residual RMS of each window, rad.
    residual_autocorrelation : float
        Lag-1 autocorrelation of the residuals (the intervals are widened for it when positive).
    notes : tuple of str
        What a reader should know (bias not determined, one operating point, strokes dropped ...).
    n_evaluations : int
        Model evaluations of the fit (Jacobians included).
    elapsed : float
        Wall time of :func:`identify`, s.
    bearing_viscous, bearing_coulomb : float
        Bearing friction per body inertia, b in 1/s and c in rad/s² (the sim's ``bearing_viscous``,
        ``bearing_coulomb``): fitted with ``fit_friction``, else 0.0, the frictionless model the fit assumed (like a
        ``u_star`` that was given, not fitted).
    bearing_viscous_ci95, bearing_coulomb_ci95 : tuple of float or None
        95 % confidence intervals (None when not fitted).
    bearing_viscous_se, bearing_coulomb_se : float or None
        Standard errors, as those of C* (None when not fitted).
    """

    c_star: float
    i_star: float
    u_star: float
    reference_duration: float
    roll_bias: float | None
    c_star_ci95: tuple[float, float]
    i_star_ci95: tuple[float, float] | None
    u_star_ci95: tuple[float, float] | None
    roll_bias_ci95: tuple[float, float] | None
    c_star_se: float
    i_star_se: float | None
    u_star_se: float | None
    roll_bias_se: float | None
    c_star_se_noise: float
    i_star_se_noise: float | None
    correlation: float
    residual_rms: float
    n_strokes: int
    n_samples: int
    n_parameters: int
    fitted: tuple[str, ...]
    initial: tuple[float, float]
    strokes: tuple[StrokeWindow, ...]
    stroke_rms: tuple[float, ...]
    residual_autocorrelation: float
    notes: tuple[str, ...] = ()
    n_evaluations: int = 0
    elapsed: float = 0.0
    bearing_viscous: float = 0.0
    bearing_coulomb: float = 0.0
    bearing_viscous_ci95: tuple[float, float] | None = None
    bearing_coulomb_ci95: tuple[float, float] | None = None
    bearing_viscous_se: float | None = None
    bearing_coulomb_se: float | None = None

    @property
    def residual_rms_deg(self) -> float:
        """Residual RMS in degrees."""
        return math.degrees(self.residual_rms)

    def model_params(self) -> ModelParams:
        """The estimates as :class:`ModelParams` (U at ``reference_duration``; I* clipped at 0)."""
        return ModelParams(c_star=self.c_star, i_star=max(self.i_star, 0.0), u_star=max(self.u_star, 0.0))

    def to_record(self) -> dict:
        """JSON-ready summary: the keys of ``rollflap identify --json`` (angles in degrees where named ``_deg``).

        The bearing friction's keys (``bearing_viscous`` [1/s], ``bearing_coulomb`` [rad/s²], their ``_ci95`` and
        ``_se``) come last, always: 0.0 and None when it was not fitted (then ``fitted`` does not name them).
        """

        def pair(value: tuple[float, float] | None, scale: float = 1.0) -> list[float] | None:
            return None if value is None else [float(value[0]) * scale, float(value[1]) * scale]

        deg = 180.0 / math.pi
        return {
            "c_star": self.c_star,
            "i_star": self.i_star,
            "u_star": self.u_star,
            "c_star_ci95": pair(self.c_star_ci95),
            "i_star_ci95": pair(self.i_star_ci95),
            "u_star_ci95": pair(self.u_star_ci95),
            "roll_bias_deg": None if self.roll_bias is None else self.roll_bias * deg,
            "roll_bias_ci95_deg": pair(self.roll_bias_ci95, deg),
            "residual_rms_deg": self.residual_rms_deg,
            "n_strokes": self.n_strokes,
            "n_samples": self.n_samples,
            "stroke_duration": self.reference_duration,
            "c_star_se": self.c_star_se,
            "i_star_se": self.i_star_se,
            "u_star_se": self.u_star_se,
            "c_star_se_noise": self.c_star_se_noise,
            "i_star_se_noise": self.i_star_se_noise,
            "c_i_correlation": None if math.isnan(self.correlation) else self.correlation,
            "fitted": list(self.fitted),
            "n_parameters": self.n_parameters,
            "n_recentred": sum(s.recentred for s in self.strokes),
            "initial_c_star": self.initial[0],
            "initial_i_star": self.initial[1],
            "residual_autocorrelation": self.residual_autocorrelation,
            "notes": list(self.notes),
            "elapsed_s": self.elapsed,
            "bearing_viscous": self.bearing_viscous,
            "bearing_coulomb": self.bearing_coulomb,
            "bearing_viscous_ci95": pair(self.bearing_viscous_ci95),
            "bearing_coulomb_ci95": pair(self.bearing_coulomb_ci95),
            "bearing_viscous_se": self.bearing_viscous_se,
            "bearing_coulomb_se": self.bearing_coulomb_se,
        }


# ------------------------------------------------------------------------------------------------ noise and steps

def _noise_scale(x: np.ndarray) -> float:
    """Robust white-noise standard deviation of ``x`` from its third differences (blind to smooth motion).

    A third difference of white noise has variance 20σ². The RMS over the smallest 90 % ignores steps and kinks
    (a median would read 0 for a quantised encoder whose reading mostly repeats one count).
    """
    if x.size < 8:
        return 0.0
    d3 = np.abs(np.diff(x, 3))
    kept = d3[d3 <= np.quantile(d3, 0.9)]
    # The trimmed RMS of a normal sample is 0.79 of the full one.
    return float(np.sqrt(np.mean(kept**2) / 20.0) / 0.79) if kept.size else 0.0


def _isolated_steps(x: np.ndarray, *, floor: float, ratio: float) -> np.ndarray:
    """Indices j (1 … n−1) where x steps between samples j−1 and j (a re-centre or a re-zeroed joint).

    The step d_j = x_j − x_{j−1} must differ from both neighbouring steps by more than ``floor`` and by ``ratio``
    times the neighbouring changes of step (|d_{j−1} − d_{j−2}|, |d_{j+2} − d_{j+1}|): a motion, however fast,
    changes its steps gradually, and a drifting body does not hide a step back to zero.
    """
    d = np.diff(x)
    if d.size == 0:
        return np.zeros(0, dtype=int)
    pad = np.concatenate(([0.0, 0.0], d, [0.0, 0.0]))  # pad[j + 2] = d_j
    prev2, prev, cur, nxt, nxt2 = (pad[k : k + d.size] for k in range(5))
    jump = np.minimum(np.abs(cur - prev), np.abs(cur - nxt))
    context = np.maximum(np.abs(prev - prev2), np.abs(nxt2 - nxt))
    hit = (jump > floor) & (jump > ratio * context)
    return np.flatnonzero(hit) + 1


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Runs [a, b) of True in a boolean array."""
    if not mask.any():
        return []
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


# ------------------------------------------------------------------------------------------------ stroke finding

def _pieces(rec: RigRecording, det: StrokeDetection, sigma_roll: float, sigma_wing: float
            ) -> list[tuple[int, int, str]]:
    """Continuous pieces [a, b) of a recording and how each begins: "recentre" (a roll step: the body put back at
    the rig's zero, at rest), "rezero" (a wing step only: the joint angles re-zeroed, the body untouched), or
    "unknown" (the recording's start, a gap, a NaN sample)."""
    n = len(rec)
    finite = np.isfinite(rec.t) & np.isfinite(rec.roll) & np.isfinite(rec.wing_right) & np.isfinite(rec.wing_left)
    cut = np.zeros(n + 1, dtype=bool)  # cut[j]: a piece starts at j
    cut[0] = True
    kind = np.full(n + 1, "unknown", dtype=object)
    if n >= 2:
        dt = np.diff(rec.t)
        positive = dt[np.isfinite(dt) & (dt > 0)]
        typical = float(np.median(positive)) if positive.size else 0.0
        bad = ~np.isfinite(dt) | (dt <= 0) | (dt > det.gap_factor * typical)
        bad |= ~finite[1:] | ~finite[:-1]
        roll_floor = max(det.roll_jump, 10.0 * sigma_roll)
        wing_floor = max(det.wing_jump, 10.0 * sigma_wing)
        wing_steps = np.zeros(n + 1, dtype=bool)
        for x in (rec.wing_right, rec.wing_left):
            wing_steps[_isolated_steps(np.where(np.isfinite(x), x, 0.0), floor=wing_floor, ratio=det.jump_ratio)] = True
        cut |= wing_steps
        kind[wing_steps] = "rezero"
        roll = np.where(np.isfinite(rec.roll), rec.roll, 0.0)
        recentres = np.zeros(n + 1, dtype=bool)
        recentres[_isolated_steps(roll, floor=roll_floor, ratio=det.jump_ratio)] = True
        # A re-centre moves wings and body at once: where a wing steps, a smaller roll step (5σ, ratio 3) counts.
        weak = _isolated_steps(roll, floor=max(0.5 * det.roll_jump, 5.0 * sigma_roll), ratio=3.0)
        recentres[weak[wing_steps[weak]]] = True
        cut |= recentres
        kind[recentres] = "recentre"  # a roll step wins over a wing step at the same sample
        cut[1:n][bad] = True
        kind[1:n][bad] = "unknown"
    starts = np.flatnonzero(cut[:n])
    ends = np.concatenate((starts[1:], [n]))
    pieces = []
    for a, b in zip(starts.tolist(), ends.tolist()):
        # NaN samples end a piece; the next finite sample starts one of unknown history.
        keep = np.flatnonzero(finite[a:b])
        if keep.size:
            first = a + int(keep[0])
            pieces.append((first, a + int(keep[-1]) + 1, str(kind[a]) if first == a else "unknown"))
    return pieces


def _motion_duration(t: np.ndarray, wings: tuple[np.ndarray, np.ndarray], ra: int, rb: int,
                     rest: tuple[float, float], final: tuple[float, float]) -> float:
    """Duration [s] of a run of motion [ra, rb), extrapolated past the detector's threshold at both ends.

    A wing that starts from rest with constant acceleration (the triangular profile) has t − t_s = 2 (q − q_rest)/q̇;
    the same at the end. The wing that moves more sets each end; without a usable rate, one interval is added.
    """
    n = t.size
    step = float(np.median(np.diff(t))) if n > 1 else 0.0

    def rate(q: np.ndarray, j: int) -> float:
        lo, hi = max(j - 1, 0), min(j + 1, n - 1)
        return float((q[hi] - q[lo]) / (t[hi] - t[lo])) if hi > lo else 0.0

    k = int(np.argmax([abs(f - r) for f, r in zip(final, rest)]))
    q = wings[k]
    j0, j1 = ra, min(rb - 1, n - 1)
    v0, v1 = rate(q, j0), rate(q, j1)
    back = 2.0 * (q[j0] - rest[k]) / v0 if v0 * (q[j0] - rest[k]) > 0 else step
    ahead = 2.0 * (final[k] - q[j1]) / v1 if v1 * (final[k] - q[j1]) > 0 else step
    # Never more than a few intervals: the extrapolation only bridges the threshold.
    back, ahead = (min(max(v, 0.0), 4.0 * step) for v in (back, ahead))
    return float(t[j1] - t[j0] + back + ahead)


def find_strokes(
    *, recording: RigRecording, detection: StrokeDetection = StrokeDetection(), starts_centred: bool = False,
    use_measured_rate: bool = True, index: int = 0,
) -> tuple[StrokeWindow, ...]:
    """Find the strokes in one recording (see the module docstring, step 1).

    Parameters
    ----------
    recording : RigRecording
        The time series.
    detection : StrokeDetection
        Thresholds and margins.
    starts_centred : bool
        The recording begins with the body at rest at the rig's zero (treat its first piece as re-centred).
    use_measured_rate : bool
        Take ψ̇ at a window's start from ``roll_rate`` when it is finite there (else it is fitted).
    index : int
        Recording index stored in the windows.

    Returns
    -------
    tuple of StrokeWindow
        In time order. Strokes that start in motion without a re-centre (the initial state is unknown) are left out.
    """
    det = detection
    rec = recording
    sigma_roll = _noise_scale(rec.roll[np.isfinite(rec.roll)])
    sigma_wing = max(_noise_scale(rec.wing_right[np.isfinite(rec.wing_right)]),
                     _noise_scale(rec.wing_left[np.isfinite(rec.wing_left)]))
    speed_thr = max(det.motion_speed, 8.5 * sigma_wing)
    excursion_thr = max(det.min_excursion, 20.0 * sigma_wing)
    windows: list[StrokeWindow] = []
    for piece_no, (a, b, begins) in enumerate(_pieces(rec, det, sigma_roll, sigma_wing)):
        recentred_piece = begins == "recentre" or (piece_no == 0 and starts_centred and a == 0)
        n = b - a
        if n < det.min_samples:
            continue
        qr, ql = rec.wing_right[a:b], rec.wing_left[a:b]
        # Change over two intervals, one-sided at the ends of the piece.
        moving = np.zeros(n, dtype=bool)
        for q in (qr, ql):
            change = np.empty(n)
            change[1:-1] = np.abs(q[2:] - q[:-2])
            change[0] = 2.0 * abs(q[1] - q[0])
            change[-1] = 2.0 * abs(q[-1] - q[-2])
            moving |= change > speed_thr
        runs = _runs(moving)
        merged: list[list[int]] = []
        for ra, rb in runs:
            if merged and ra - merged[-1][1] <= det.merge_gap:
                merged[-1][1] = rb
            else:
                merged.append([ra, rb])
        runs = [(ra, rb) for ra, rb in merged
                if max(np.ptp(qr[ra:rb]), np.ptp(ql[ra:rb])) > excursion_thr]
        # Rest kept around each run; neighbours share the rest between them, the earlier one's post margin first.
        want_pre = [max(det.min_margin, int(round(det.pre_fraction * (rb - ra)))) for ra, rb in runs]
        want_post = [max(det.min_margin, int(round(det.post_fraction * (rb - ra)))) for ra, rb in runs]
        post = [min(want_post[k], (runs[k + 1][0] - runs[k][1]) // 2) if k + 1 < len(runs)
                else min(want_post[k], n - runs[k][1]) for k in range(len(runs))]
        pre = [min(want_pre[k], runs[k][0] - (runs[k - 1][1] + post[k - 1] if k else 0)) for k in range(len(runs))]
        for k, (ra, rb) in enumerate(runs):
            first = k == 0
            if ra == 0 and begins == "unknown" and not recentred_piece:
                continue  # in motion at the start of a piece of unknown history: a partial stroke
            # A re-centred stroke starts at the re-centre: its known initial state (at rest at 0) is there, and the
            # wings may already move below the detector's threshold before the first "moving" sample.
            lo = 0 if (recentred_piece and first) else ra - pre[k]
            hi = rb + post[k]
            if hi - lo < det.min_samples:
                continue
            recentred = bool(recentred_piece and first)
            start, stop = a + lo, a + hi
            if recentred:
                source = "recentred"
            elif (use_measured_rate and np.isfinite(rec.roll_rate[start]) and lo <= ra - 2
                  and not (begins == "rezero" and lo == 0)):
                # The momentum Ω = (1 + 2I*) ψ̇ + I* (q̇_r − q̇_l) needs the wing rates too: only with the wings at
                # rest (two samples before the motion; a re-zero marks a stroke's start) does a measured ψ̇ fix it.
                # A window that starts in motion fits it.
                source = "measured"
            else:
                source = "fitted"
            tp = rec.t[a:b]
            rest_r = qr[ra - 1] if ra > 0 else 0.0  # after a re-centre or re-zero: the zero pose
            rest_l = ql[ra - 1] if ra > 0 else 0.0
            end = min(rb, n - 1)
            duration = _motion_duration(tp, (qr, ql), ra, rb, (rest_r, rest_l), (qr[end], ql[end]))
            windows.append(StrokeWindow(
                recording=index, start=start, stop=stop, motion_start=a + ra, motion_stop=a + rb,
                t_start=float(rec.t[start]), duration=duration,
                sweep_right=float(qr[end] - rest_r), sweep_left=float(ql[end] - rest_l),
                recentred=recentred, rate_source=source, truncated=rb >= n,
            ))
    return tuple(windows)


def _coasts(*, recordings: Sequence[RigRecording], strokes: tuple[StrokeWindow, ...], detection: StrokeDetection,
            starts_centred: bool, use_measured_rate: bool) -> tuple[list[StrokeWindow], int]:
    """The coast after each stroke for the friction fit, and how many were left out because the body stood still.

    A coast is the rest from the end of the stroke's window to the end of its window with ``post_fraction`` raised to
    :data:`FRICTION_POST_FRACTION` (the next re-centre or re-zero, half the way to the next stroke of the same piece).
    It starts from its own rate, measured (``use_measured_rate``, the wings at rest: Ω/(1 + 2I*) = ψ̇) or fitted,
    with its own offset: the modelled end rate of a stroke carries the wing-rate estimate's error, which over a long
    coast would grow into the roll and into b and c. It ends where its roll has settled (within 4σ + 0.01° of its
    last value from there on), a tenth of its length (at least ``min_samples``) later: a body held by the bearing shows
    nothing more, and costs a step per sample. A coast in which the roll stays within its noise shows nothing of the
    friction (a fitted start rate would not be determined) and is left out.
    """
    long_detection = dataclasses.replace(detection,
                                         post_fraction=max(detection.post_fraction, FRICTION_POST_FRACTION))
    coasts: list[StrokeWindow] = []
    n_still = 0
    for index, rec in enumerate(recordings):
        mine = [w for w in strokes if w.recording == index]
        if not mine:
            continue
        longer = {w.motion_start: w for w in find_strokes(recording=rec, detection=long_detection,
                                                          starts_centred=starts_centred,
                                                          use_measured_rate=use_measured_rate, index=index)}
        sigma_roll = _noise_scale(rec.roll[np.isfinite(rec.roll)])
        for w in mine:
            other = longer.get(w.motion_start)
            if other is None or other.stop - w.stop < detection.min_samples:
                continue
            a, b = w.stop, other.stop
            roll = rec.roll[a:b]
            if float(np.std(roll)) <= 3.0 * sigma_roll + 0.01 * _DEG:
                n_still += 1
                continue
            moved = np.flatnonzero(np.abs(roll - roll[-1]) > 4.0 * sigma_roll + 0.01 * _DEG)
            settled = int(moved[-1]) + 1 if moved.size else 0
            b = min(b, a + settled + max(detection.min_samples, (b - a) // 10))
            measured = use_measured_rate and bool(np.isfinite(rec.roll_rate[a]))
            coasts.append(StrokeWindow(
                recording=index, start=a, stop=b, motion_start=a, motion_stop=a, t_start=float(rec.t[a]),
                duration=0.0, sweep_right=0.0, sweep_left=0.0, recentred=False,
                rate_source="measured" if measured else "fitted", coast=True))
    return coasts, n_still


# ------------------------------------------------------------------------------------------------ smoothing

def _local_quadratic(t: np.ndarray, x: np.ndarray, n_valid: np.ndarray, m: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local quadratic regression on 2m+1 neighbouring samples (Savitzky–Golay for any time grid).

    ``t``, ``x`` are (K, N) padded windows with ``n_valid`` samples each (>= 2m + 1). Returns the smoothed value and
    rate at each sample (K, N) and the rate at each interval's midpoint (K, N − 1), the mean of the two neighbouring
    fits there. Windows are shifted inward at the ends (no samples from outside a window).
    """
    k_count, n = t.shape
    width = 2 * m + 1
    j = np.arange(n)[None, :]
    lo = np.clip(j - m, 0, np.maximum(n_valid - width, 0)[:, None])
    idx = lo[:, :, None] + np.arange(width)[None, None, :]
    idx = np.minimum(idx, n - 1)
    rows = np.arange(k_count)[:, None, None]
    tt = t[rows, idx] - t[:, :, None]
    xx = x[rows, idx]
    scale = np.max(np.abs(tt), axis=-1)
    scale = np.where(scale > 0, scale, 1.0)
    s = tt / scale[:, :, None]
    # Normal equations of [1, s, s²]: sums of powers, solved in closed form by numpy's batched solve.
    p = [np.ones_like(s), s, s * s, s**3, s**4]
    sums = [np.sum(v, axis=-1) for v in p]
    a = np.stack([np.stack([sums[r + c] for c in range(3)], axis=-1) for r in range(3)], axis=-2)
    rhs = np.stack([np.sum(xx * p[r], axis=-1) for r in range(3)], axis=-1)
    valid = j < n_valid[:, None]
    a[~valid] = np.eye(3)
    rhs[~valid] = 0.0
    coef = np.linalg.solve(a, rhs[..., None])[..., 0]
    value = coef[..., 0]
    rate = coef[..., 1] / scale
    second = 2.0 * coef[..., 2] / scale**2
    h = np.diff(t, axis=1)
    mid = 0.5 * ((rate[:, :-1] + second[:, :-1] * 0.5 * h) + (rate[:, 1:] - second[:, 1:] * 0.5 * h))
    return value, rate, mid


def _wing_rates(t: np.ndarray, x: np.ndarray, n_valid: np.ndarray, m: int, sigma: float, *, exact: bool
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wing angle and rate by local quadratic fits on 2m+1 samples that avoid kinks (an ENO-style Savitzky–Golay).

    The triangular profile's rate has kinks (at the start, the peak time and the end): a centred fit across one
    rounds the rate by ~(h/t_f)/p there (see :func:`_half_width` for what that does to C*). For ``exact`` (noise-free:
    a simulation) angles, of the windows that contain a sample the centred one is used unless a
    shifted one fits far better (residual sum of squares below a quarter of the centred one's, which is above
    round-off): a window that misses the kink fits exactly. Midpoint rates come from the best window containing
    both ends. With noise every window is centred.

    ``t``, ``x`` are (K, N) padded windows with ``n_valid`` samples each (>= 2m + 1). Returns the fitted angle and rate
    at each sample (K, N) and the rate at each interval's midpoint (K, N − 1).
    """
    k_count, n = t.shape
    width = 2 * m + 1
    n_fit = n - width + 1
    lo = np.arange(n_fit)
    idx = lo[:, None] + np.arange(width)[None, :]  # (S, L)
    tt = t[:, idx]
    xx = x[:, idx]
    centre = tt[:, :, m]
    scale = 0.5 * (tt[:, :, -1] - tt[:, :, 0])
    scale = np.where(scale > 0, scale, 1.0)
    s = (tt - centre[:, :, None]) / scale[:, :, None]
    p = [np.ones_like(s), s, s * s, s**3, s**4]
    sums = [np.sum(v, axis=-1) for v in p]
    a = np.stack([np.stack([sums[r + c] for c in range(3)], axis=-1) for r in range(3)], axis=-2)
    rhs = np.stack([np.sum(xx * p[r], axis=-1) for r in range(3)], axis=-1)
    fit_ok = lo[None, :] <= (n_valid - width)[:, None]
    a[~fit_ok] = np.eye(3)
    rhs[~fit_ok] = 0.0
    coef = np.linalg.solve(a, rhs[..., None])[..., 0]  # (K, S, 3)
    sse = np.sum((xx - (coef[..., :1] + coef[..., 1:2] * s + coef[..., 2:3] * s * s)) ** 2, axis=-1)
    sse = np.where(fit_ok, sse, np.inf)
    # Below this a centred window's misfit is noise (or round-off: exact data fit to ~1e-30) and it is kept.
    span = float(np.ptp(x)) if x.size else 0.0
    noise_sse = max(10.0 * (width - 3) * sigma**2, 1e-12 * width * span**2)
    # With measurable noise the kinks drown in it and a shifted window only adds variance (its end-point derivative
    # has ~12x the variance of the centred one): the windows stay centred.
    noisy = not exact
    rows = np.arange(k_count)[:, None, None]

    def choose(first: np.ndarray, count: int, centred: np.ndarray) -> np.ndarray:
        """Window start for each target: the centred one unless a candidate among ``count`` from ``first`` fits far
        better."""
        cand = first[:, :, None] + np.arange(count)[None, None, :]
        valid = (cand >= 0) & (cand < n_fit)
        cand_c = np.clip(cand, 0, n_fit - 1)
        err = np.where(valid, sse[rows, cand_c], np.inf)
        best = np.take_along_axis(cand_c, np.argmin(err, axis=-1)[..., None], axis=-1)[..., 0]
        err_best = np.min(err, axis=-1)
        err_c = sse[rows[..., 0], centred]
        keep = (width <= 3) | noisy | (err_c <= 4.0 * err_best) | (err_c <= noise_sse) | ~np.isfinite(err_best)
        return np.where(keep, centred, best)

    def evaluate(start: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = rows[..., 0]
        c = coef[r, start]
        sc = scale[r, start]
        z = (at - centre[r, start]) / sc
        return c[..., 0] + c[..., 1] * z + c[..., 2] * z * z, (c[..., 1] + 2.0 * c[..., 2] * z) / sc

    j = np.broadcast_to(np.arange(n)[None, :], (k_count, n))
    last = np.maximum(n_valid - width, 0)[:, None]
    node_start = choose(j - width + 1, width, np.clip(j - m, 0, last))
    value, rate = evaluate(node_start, t)
    jm = j[:, :-1]
    mid_start = choose(jm - width + 2, width - 1, np.clip(jm - m, 0, last))
    _, mid = evaluate(mid_start, 0.5 * (t[:, :-1] + t[:, 1:]))
    return value, rate, mid


def _exact(x: np.ndarray) -> bool:
    """Whether angles look noise-free: most third differences vanish (a piecewise-quadratic simulated motion).

    Any noise or quantisation makes them irregular; kinks move only a few. (A smooth simulated profile is not
    detected, and needs no kink-avoiding fits.)
    """
    d3 = np.abs(np.diff(x, 3))
    return bool(d3.size) and float(np.median(d3)) < 1e-12 * max(float(np.ptp(x)), 1e-12)


def _half_width(sigma: float, exact: bool = False) -> int:
    """Half-width (samples) of the wing fits for a wing noise ``sigma`` [rad] (``exact``: noise-free angles).

    Measured on the independent eq.-6 truth (tests/model/test_identify.py), 16 strokes at 500 Hz, bias of C*:
    noise-free wings: 5-point kink-avoiding fits 0.04 % (centred 3-point 0.24 %); a 4096-counts-per-turn encoder
    (0.025 deg RMS) or 0.05 deg noise: centred 3-point fits 0.2 %, 5-point +1.3 %, 7-point +3 % (wider fits round
    the triangular profile's rate peaks, and the kinks are then below the noise); 0.2 deg: 3-point +0.5 % ± 0.9 %,
    5-point +1.1 % ± 0.4 %. The wing noise itself averages out in the integrated roll, so the fits stay narrow.
    """
    if exact:
        return 2
    return int(np.clip(round(sigma / (0.15 * _DEG)), 1, 10))


# ------------------------------------------------------------------------------------------------ the batch

@dataclass
class _Batch:
    """All windows padded to N samples, stroke-major (K, N) for the smoother and time-major (N, K) for RK4."""

    windows: tuple[StrokeWindow, ...]
    n_valid: np.ndarray  # (K,)
    mask: np.ndarray  # (K, N) valid samples
    t: np.ndarray  # (K, N) s from each window's start
    roll: np.ndarray  # (K, N) measured
    step: np.ndarray  # (N-1, K) s, 0 on padding
    rate_r: np.ndarray  # (N, K) node rates
    rate_l: np.ndarray
    mid_r: np.ndarray  # (N-1, K)
    mid_l: np.ndarray
    diff_start: np.ndarray  # (K,) smoothed q_r − q_l at t0 minus its rest reference
    diff: np.ndarray  # (N, K) smoothed q_r − q_l minus its reference (the re-centred pose, else the first sample)
    recentred: np.ndarray  # (K,) bool
    rate0: np.ndarray  # (K,) known initial rate (rad/s), NaN where fitted
    free_rate: np.ndarray  # indices of windows with a fitted initial rate
    groups: list[np.ndarray] = field(default_factory=list)  # flat sample indices of each offset group
    rate_guess: np.ndarray = field(default_factory=lambda: np.zeros(0))
    max_wing_rate: float = 0.0
    sigma_wing: float = 0.0
    half_width: int = 1
    grids: dict = field(default_factory=dict)
    wings_moving: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))  # (N-1, K) intervals


def _build_batch(recordings: Sequence[RigRecording], windows: tuple[StrokeWindow, ...], widen: int = 0,
                 still: bool = False) -> _Batch:
    """The padded windows with smoothed wing rates (fits ``widen`` samples wider each side than the default).

    ``still``: the wing rates are exactly 0 where the wings rest (outside :attr:`_Batch.wings_moving`), for the friction
    fit's long coasts: there the estimated rates are noise, and a body coasting slowly through noisy wing rates would
    feel a drag that is not there (E[−x|x|] ≈ −2σ√(2/π)·ψ̇ for x = ψ̇ + N(0, σ²), |ψ̇| ≪ σ).
    """
    k_count = len(windows)
    n_valid = np.array([w.n_samples for w in windows])
    n = int(n_valid.max())
    t = np.zeros((k_count, n))
    roll = np.zeros((k_count, n))
    qr = np.zeros((k_count, n))
    ql = np.zeros((k_count, n))
    rate_meas = np.full((k_count, n), np.nan)
    for k, w in enumerate(windows):
        rec = recordings[w.recording]
        sl = slice(w.start, w.stop)
        m = w.n_samples
        # Padding repeats the last sample one microsecond apart: a valid grid for the smoother, masked everywhere.
        t[k, :m] = rec.t[sl] - rec.t[w.start]
        t[k, m:] = t[k, m - 1] + 1e-6 * np.arange(1, n - m + 1)
        roll[k, :m], qr[k, :m], ql[k, :m] = rec.roll[sl], rec.wing_right[sl], rec.wing_left[sl]
        roll[k, m:], qr[k, m:], ql[k, m:] = roll[k, m - 1], qr[k, m - 1], ql[k, m - 1]
        rate_meas[k, :m] = rec.roll_rate[sl]
    mask = np.arange(n)[None, :] < n_valid[:, None]
    # Wing noise from the moving samples only: at rest a quantised encoder repeats one count and looks noise-free.
    moving = [slice(w.motion_start - w.start, w.motion_stop - w.start) for w in windows]
    sigma_wing = max(_noise_scale(np.concatenate([qr[k, sl] for k, sl in enumerate(moving)])),
                     _noise_scale(np.concatenate([ql[k, sl] for k, sl in enumerate(moving)])))
    exact = all(_exact(np.concatenate([q[k, sl] for k, sl in enumerate(moving)])) for q in (qr, ql))
    m_half = max(1, min(_half_width(sigma_wing, exact) + widen, (int(n_valid.min()) - 1) // 2))
    q_r_s, rate_r, mid_r = _wing_rates(t, qr, n_valid, m_half, sigma_wing, exact=exact)
    q_l_s, rate_l, mid_l = _wing_rates(t, ql, n_valid, m_half, sigma_wing, exact=exact)
    # Where the wings move: the samples of each motion run and three more each side (the detector's threshold), and
    # every sample interval that touches one of them. Elsewhere the wings rest: with ``still`` their rates are 0
    # there, and the friction fit takes the torque a body at rest must be held against as zero (from estimated rates
    # it would be their noise, differentiated). One mask for both, so that a held body feels every wing motion the
    # model has (a start of motion inside an interval included).
    node_moving = np.zeros((k_count, n), dtype=bool)
    for k, w in enumerate(windows):
        if w.motion_stop > w.motion_start:
            node_moving[k, max(w.motion_start - w.start - 3, 0): w.motion_stop - w.start + 3] = True
    wings_moving = node_moving[:, :-1] | node_moving[:, 1:]
    if still:
        rate_r, rate_l = np.where(node_moving, rate_r, 0.0), np.where(node_moving, rate_l, 0.0)
        mid_r, mid_l = np.where(wings_moving, mid_r, 0.0), np.where(wings_moving, mid_l, 0.0)
    step = np.where(mask[:, 1:], np.diff(t, axis=1), 0.0)
    recentred = np.array([w.recentred for w in windows])
    # A re-centred window starts at the re-centre, where the wings were at rest at their zero pose (q = 0): what
    # q_r − q_l has changed by at the first sample (the sim re-centres and starts the stroke in one tick) moved ψ by
    # −I*/(1 + 2I*) times that. Other windows start from their own first sample.
    diff_start = np.where(recentred, q_r_s[:, 0] - q_l_s[:, 0], 0.0)
    diff = (q_r_s - q_l_s) - np.where(recentred, 0.0, q_r_s[:, 0] - q_l_s[:, 0])[:, None]
    rate0 = np.full(k_count, np.nan)
    rate_guess_all = np.zeros(k_count)
    m_roll = max(1, min(3, (int(n_valid.min()) - 1) // 2))
    _, roll_rate_s, _ = _local_quadratic(t, roll, n_valid, m_roll)
    for k, w in enumerate(windows):
        if w.rate_source == "recentred":
            rate0[k] = 0.0
        elif w.rate_source == "measured":
            pre = max(1, min(w.motion_start - w.start, 5))
            r = rate_meas[k, :pre]
            r = r[np.isfinite(r)]
            rate0[k] = float(r[0]) if r.size == 1 else float(np.polyval(np.polyfit(t[k, :r.size], r, 1), 0.0))
        first_rate = rate_meas[k, 0]
        rate_guess_all[k] = first_rate if np.isfinite(first_rate) else roll_rate_s[k, 0]
    free_rate = np.flatnonzero(np.isnan(rate0))
    flat = np.arange(k_count * n).reshape(k_count, n)
    groups = []
    rec_idx = np.flatnonzero(recentred)
    if rec_idx.size:
        groups.append(np.concatenate([flat[k, :n_valid[k]] for k in rec_idx]))
    for k in np.flatnonzero(~recentred):
        groups.append(flat[k, :n_valid[k]])
    max_wing = float(max(np.max(np.abs(rate_r[mask])), np.max(np.abs(rate_l[mask]))))
    return _Batch(
        windows=windows, n_valid=n_valid, mask=mask, t=t, roll=roll, step=np.ascontiguousarray(step.T),
        rate_r=np.ascontiguousarray(rate_r.T), rate_l=np.ascontiguousarray(rate_l.T),
        mid_r=np.ascontiguousarray(mid_r.T), mid_l=np.ascontiguousarray(mid_l.T),
        diff_start=diff_start, diff=np.ascontiguousarray(diff.T), recentred=recentred, rate0=rate0,
        free_rate=free_rate,
        groups=groups,
        rate_guess=rate_guess_all[free_rate], max_wing_rate=max_wing, sigma_wing=sigma_wing, half_width=m_half,
        wings_moving=np.ascontiguousarray(wings_moving.T),
    )


def _substeps(batch: _Batch, c_star: float, i_star: float, u: float, viscous: float = 0.0) -> int:
    """RK4 sub-steps per sample interval that keep h·λ <= 1 (λ the aerodynamic damping rate, 1/s).

    ∂Ω̇/∂Ω = C*/(1 + 2I*)·(|∂τ*/∂w|(w_r) + |∂τ*/∂w|(w_l)) with |∂τ*/∂w| <= 2|w| + 4u/3 and |w| <= |q̇| + |ψ̇|
    (|ψ̇| taken as at most half the fastest wing): explicit RK4 is unstable beyond h·λ ≈ 2.8 and loses accuracy well
    before (docs/model.md: "n_steps >> 10 C* Δφ"). A viscous bearing friction b [1/s] adds b/(1 + 2I*).
    """
    h = float(batch.step.max()) if batch.step.size else 0.0
    lam = c_star / (1.0 + 2.0 * max(i_star, 0.0)) * 2.0 * (2.0 * 1.5 * batch.max_wing_rate + 4.0 * u / 3.0)
    if viscous > 0.0:
        lam += viscous / (1.0 + 2.0 * max(i_star, 0.0))
    return max(1, int(math.ceil(h * lam / 1.0)))


def _grid(batch: _Batch, n_sub: int) -> tuple[np.ndarray, ...]:
    """Step sizes, node rates and midpoint rates on the sample grid refined ``n_sub`` times (cached per n_sub).

    Within a sample interval the rates follow the quadratic through its start, middle and end values.
    """
    cached = batch.grids.get(n_sub)
    if cached is not None:
        return cached
    if n_sub == 1:
        out = (batch.step, batch.rate_r, batch.rate_l, batch.mid_r, batch.mid_l)
    else:
        s_node = np.arange(n_sub) / n_sub
        s_mid = (np.arange(n_sub) + 0.5) / n_sub

        def refine(node: np.ndarray, mid: np.ndarray, s: np.ndarray) -> np.ndarray:
            a, m, b = node[:-1, None, :], mid[:, None, :], node[1:, None, :]
            s = s[None, :, None]
            return (a + s * (-3.0 * a + 4.0 * m - b) + s * s * (2.0 * a - 4.0 * m + 2.0 * b)).reshape(
                -1, node.shape[1])

        nodes_r = np.concatenate([refine(batch.rate_r, batch.mid_r, s_node), batch.rate_r[-1:]])
        nodes_l = np.concatenate([refine(batch.rate_l, batch.mid_l, s_node), batch.rate_l[-1:]])
        out = (np.repeat(batch.step / n_sub, n_sub, axis=0), nodes_r, nodes_l,
               refine(batch.rate_r, batch.mid_r, s_mid), refine(batch.rate_l, batch.mid_l, s_mid))
    batch.grids[n_sub] = out
    return out


@functools.lru_cache(maxsize=1)
def _torque_table() -> tuple[np.ndarray, np.ndarray]:
    """τ*(x, 1) of :func:`aero.wing_torque`, tabulated for the fits with U > 0.

    By degree-2 homogeneity τ*(w, u) = u² τ*(w/u, 1). The table holds τ*(x, 1)/(x² + 1) on a grid uniform in
    asinh(x) for |x| up to 1e4 (the ratio tends to −sign(x) beyond); linear interpolation is within 2e-7 (relative) of
    the closed form (tests/model/test_identify.py checks it) at a third of its cost, which is the cost of the fit.
    """
    z = np.linspace(-math.asinh(1e4), math.asinh(1e4), 40001)
    x = np.sinh(z)
    return z, wing_torque(w=x, u=1.0) / (x * x + 1.0)


try:  # the C routine behind np.interp, without its Python-level checks (called ~10⁵ times per fit)
    from numpy._core.multiarray import interp as _interp
except ImportError:  # pragma: no cover - other numpy layouts
    _interp = np.interp


def _torque_in_wind(w: np.ndarray, u: np.ndarray | float) -> np.ndarray:
    """τ*(w, u) for u > 0 (same rate unit) from :func:`_torque_table`."""
    z, ratio = _torque_table()
    x = w / u
    return _interp(np.arcsinh(x), z, ratio, 1.0, -1.0) * (x * x + 1.0) * (u * u)


def _accel_function(gain: np.ndarray, u_col: np.ndarray | float, uu: np.ndarray):
    """d(Ω/(1 + 2I*))/dt of the aerodynamics, ``accel(v, w)`` for the body rates v (cols) and the wings' rates w (2,
    cols), with ``gain`` = C*/(1 + 2I*) per column and u per column (``u_col``; ``uu`` all values, for the branch)."""
    if np.all(uu == 0.0):
        neg_gain = -gain

        def accel(v: np.ndarray, w: np.ndarray) -> np.ndarray:
            # U = 0: τ* = −w|w| exactly (docs/model.md §3), written out: this loop is the cost of the whole fit.
            x = v + w
            t = x * np.abs(x)
            return neg_gain * (t[0] + t[1])
    elif float(np.min(uu)) > 1e-9:
        z, ratio = _torque_table()
        inv_u = 1.0 / u_col
        gain_u = gain * u_col * u_col

        def accel(v: np.ndarray, w: np.ndarray) -> np.ndarray:
            x = (v + w) * inv_u
            t = _interp(np.arcsinh(x), z, ratio, 1.0, -1.0) * (x * x + 1.0)
            return gain_u * (t[0] + t[1])
    else:
        def accel(v: np.ndarray, w: np.ndarray) -> np.ndarray:
            t = wing_torque(w=v + w, u=u_col)
            return gain * (t[0] + t[1])
    return accel


def _simulate(batch: _Batch, c_star: np.ndarray, i_star: np.ndarray, u: np.ndarray, free_rates: np.ndarray,
              n_sub: int, friction: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Modelled roll of every window from its initial state, without the fitted offsets, for P parameter sets.

    Fixed-step RK4 of the momentum form, ``n_sub`` steps per sample interval, vectorised across windows and
    parameter sets (the P sets are extra columns: a finite-difference Jacobian costs about one run). The state is
    Ω/(1 + 2I*), so that ψ' = Ω/(1 + 2I*) − I*/(1 + 2I*)·(q̇_r − q̇_l) costs one subtraction per stage.

    Parameters
    ----------
    c_star, i_star, u : numpy.ndarray
        (P,) C*, I*, u = V∞/s̄ [1/s].
    free_rates : numpy.ndarray
        (P, F) initial Ω/(1 + 2I*) [rad/s] of the windows whose initial state is fitted (ψ̇ when the wings rest).
    n_sub : int
        RK4 steps per sample interval.
    friction : (numpy.ndarray, numpy.ndarray) or None
        (P,) bearing friction b [1/s] and c [rad/s²] (:func:`_friction_run`); None: none (the frictionless loop).

    Returns
    -------
    numpy.ndarray
        (P, K, N) roll in rad.
    """
    k_count = batch.recentred.size
    p_count = c_star.size
    steps, rr, rl, mr, ml = _grid(batch, n_sub)
    # Columns are parameter-set-major: column p·K + k.
    col = lambda v: np.repeat(np.asarray(v, dtype=float), k_count)  # noqa: E731
    c, i = col(c_star), col(i_star)
    inv = 1.0 / (1.0 + 2.0 * i)
    tile = lambda a: np.tile(a, (1, p_count)) if p_count > 1 else a  # noqa: E731
    rr, rl, mr, ml, steps = tile(rr), tile(rl), tile(mr), tile(ml), tile(steps)
    # Both wings' flapping rates about +x in one array per stage: w_r = ψ' + q̇_r, w_l = ψ' − q̇_l.
    wings_node = np.stack([rr, -rl], axis=1)
    wings_mid = np.stack([mr, -ml], axis=1)
    shift_node = (i * inv) * (rr - rl)
    shift_mid = (i * inv) * (mr - ml)
    halves, sixths = 0.5 * steps, steps / 6.0
    rate0 = np.tile(batch.rate0, p_count)
    recentred = np.tile(batch.recentred, p_count)
    if batch.free_rate.size:
        rate0[(batch.free_rate[None, :] + k_count * np.arange(p_count)[:, None]).ravel()] = free_rates.ravel()
    # Re-centred: Ω = 0 at the re-centre, at rest (Ω gains only O(C* q̇² dt) before the first sample). A measured
    # start is at rest (wings still: Ω/(1 + 2I*) = ψ̇). A fitted one may start in motion: its parameter is
    # Ω/(1 + 2I*) itself, so that neither I* nor the wings' (edge-estimated) rates enter its initial momentum.
    state = np.where(recentred, 0.0, rate0)
    # ψ = ψ0 + ∫ Ω/(1 + 2I*) dt − I*/(1 + 2I*)·Δ(q_r − q_l): the inertial part from the (smoothed) angles
    # themselves, exact, instead of integrating estimated rates (whose 3-point error on a short smooth lobe reached
    # ψ directly); only the torque needs the rates. Δ from the re-centred pose (0) or the window's first sample.
    inertial = -(i * inv) * tile(batch.diff)
    integral = np.zeros(inertial.shape[1])
    n_steps = steps.shape[0]
    out = np.empty((n_steps // n_sub + 1, inertial.shape[1]))
    out[0] = inertial[0]
    uu = np.asarray(u, dtype=float)
    u_col = float(uu[0]) if np.all(uu == uu[0]) else col(uu)
    gain = c * inv  # d(Ω/(1 + 2I*))/dt = C*/(1 + 2I*) · (τ_r* + τ_l*)
    accel = _accel_function(gain, u_col, uu)
    if friction is not None:
        return _friction_run(
            accel=accel, subset=lambda sel: _accel_function(gain[sel], u_col if np.ndim(u_col) == 0 else u_col[sel],
                                                             uu),
            steps=steps, rates=(rr, rl, mr, ml), moving=tile(np.repeat(batch.wings_moving, n_sub, axis=0)),
            iota=i * inv, viscous=col(friction[0]) * inv, coulomb=col(friction[1]) * inv, state=state,
            inertial=inertial, n_sub=n_sub,
        ).reshape(-1, p_count, k_count).transpose(1, 2, 0)

    for j in range(n_steps):
        half, sixth, mid_shift = halves[j], sixths[j], shift_mid[j]
        a1 = accel(state - shift_node[j], wings_node[j])
        s2 = state + half * a1
        a2 = accel(s2 - mid_shift, wings_mid[j])
        s3 = state + half * a2
        a3 = accel(s3 - mid_shift, wings_mid[j])
        s4 = state + 2.0 * half * a3
        a4 = accel(s4 - shift_node[j + 1], wings_node[j + 1])
        integral = integral + sixth * (state + 2.0 * (s2 + s3) + s4)
        state = state + sixth * (a1 + 2.0 * (a2 + a3) + a4)
        if (j + 1) % n_sub == 0:
            k = (j + 1) // n_sub
            out[k] = integral + inertial[k]
    return out.reshape(out.shape[0], p_count, k_count).transpose(1, 2, 0)


def _friction_run(*, accel, subset, steps: np.ndarray, rates: tuple[np.ndarray, ...], moving: np.ndarray,
                  iota: np.ndarray, viscous: np.ndarray, coulomb: np.ndarray, state: np.ndarray,
                  inertial: np.ndarray, n_sub: int) -> np.ndarray:
    """:func:`_simulate`'s RK4 with bearing friction: the model of :class:`rollflap_ros.sim.rig.RigSimulator`.

    The state s = Ω/(1 + 2I*) of each column gains −β ψ̇ − γ sign ψ̇, β = b/(1 + 2I*) and γ = c/(1 + 2I*) (``viscous``,
    ``coulomb``, per column). Each RK4 step holds the Coulomb sign it starts with (a smooth right-hand side). At rest
    (ψ̇ = 0 exactly: s is the wings' share ι (q̇_r − q̇_l), ι = I*/(1 + 2I*)) a body stays while the torque it must be
    held against, the aerodynamic one at ψ̇ = 0 minus the reaction ι (q̈_r − q̈_l), is at most γ; checked at the
    start, middle and end of every step at once, so that a body held all step costs two ``np.where``. Where the wings
    rest (``moving`` False: outside the motion runs) that torque is zero, not the noise of the estimated wing
    accelerations. A step in which ψ̇ reaches 0, or in which a body at rest may move off, is done again for those
    columns alone: by :meth:`_FrictionStep.stop` where the wings rest (a stop, nothing else can happen), by
    :meth:`_FrictionStep.turn` where the torque beats γ against the motion all step (a reversal, nothing else can
    happen), else by :meth:`_FrictionStep.advance` (sub-steps, the stop and the break-away located). Inside a step
    the wing rates are the quadratic through its start, middle and end rates, as in the sim.

    ``accel(v, w)`` is the aerodynamic ds/dt of every column, ``subset(cols)`` the same function for the columns
    ``cols``; ``rates`` the grid's node and midpoint wing rates (rr, rl, mr, ml), ``moving`` (steps, columns). Returns
    the roll without the offsets, (steps/n_sub + 1, columns), as :func:`_simulate`'s own loop.
    """
    rr, rl, mr, ml = rates
    wings_node = np.stack([rr, -rl], axis=1)
    wings_mid = np.stack([mr, -ml], axis=1)
    shift_node = iota * (rr - rl)
    shift_mid = iota * (mr - ml)
    integral = np.zeros(state.size)
    n_steps = steps.shape[0]
    out = np.empty((n_steps // n_sub + 1, state.size))
    out[0] = inertial[0]
    # The torque a body at rest must be held against at the start, middle and end of every step, all at once (the
    # wings' accelerations are the derivative of each step's quadratic rates); a body at rest where it stays within
    # γ at all three stays at rest for the step without further ado.
    b1r, b2r = 4.0 * mr - 3.0 * rr[:-1] - rr[1:], 2.0 * rr[:-1] - 4.0 * mr + 2.0 * rr[1:]
    b1l, b2l = 4.0 * ml - 3.0 * rl[:-1] - rl[1:], 2.0 * rl[:-1] - 4.0 * ml + 2.0 * rl[1:]
    inv_h = np.where(steps > 0.0, 1.0 / np.where(steps > 0.0, steps, 1.0), 0.0)
    zero = np.zeros(steps.shape)
    within = np.ones(steps.shape, dtype=bool)
    probes = []
    for x, w in ((0.0, wings_node[:-1]), (0.5, wings_mid), (1.0, wings_node[1:])):
        reaction = iota * ((b1r + 2.0 * x * b2r) - (b1l + 2.0 * x * b2l)) * inv_h
        held = np.where(moving, accel(zero, w.transpose(1, 0, 2)) - reaction, 0.0)
        within &= np.abs(held) <= coulomb
        probes.append(held)
    # Where that torque beats γ at all three in one direction, a body whose ψ̇ reaches 0 against it cannot stop
    # there: it reverses at once (the common case within a stroke), with no further event in the step.
    push = np.sign(probes[0])
    strong = ((np.abs(probes[0]) > coulomb) & (np.abs(probes[1]) > coulomb) & (np.abs(probes[2]) > coulomb)
              & (np.sign(probes[1]) == push) & (np.sign(probes[2]) == push))
    simpson = steps / 6.0 * (shift_node[:-1] + 4.0 * shift_mid + shift_node[1:])
    halves, sixths = 0.5 * steps, steps / 6.0

    for j in range(n_steps):
        half, sixth, mid_shift = halves[j], sixths[j], shift_mid[j]
        v0 = state - shift_node[j]
        d = np.sign(v0)
        force = coulomb * d
        a1 = accel(v0, wings_node[j]) - viscous * v0 - force
        s2 = state + half * a1
        v2 = s2 - mid_shift
        a2 = accel(v2, wings_mid[j]) - viscous * v2 - force
        s3 = state + half * a2
        v3 = s3 - mid_shift
        a3 = accel(v3, wings_mid[j]) - viscous * v3 - force
        s4 = state + 2.0 * half * a3
        v4 = s4 - shift_node[j + 1]
        a4 = accel(v4, wings_node[j + 1]) - viscous * v4 - force
        integral_end = integral + sixth * (state + 2.0 * (s2 + s3) + s4)
        state_end = state + sixth * (a1 + 2.0 * (a2 + a3) + a4)
        # At rest (ψ̇ = 0 exactly, d = 0) and held all step: still at rest at its end. At rest and not held, or ψ̇
        # reached 0 within the step (at its end or at a stage: a dip through 0 and back is an event too, or the
        # result would jump where the dip begins): the events. (A padding step, h = 0, is neither: a body at rest
        # there feels no torque, a moving one keeps its rate.) With c = 0 a crossing is an event too; it moves on.
        held = (d == 0.0) & within[j]
        state_end = np.where(held, shift_node[j + 1], state_end)
        integral_end = np.where(held, integral + simpson[j], integral_end)
        v1 = state_end - shift_node[j + 1]
        lowest = np.minimum(np.minimum(v2, v3) * d, np.minimum(v4 * d, v1 * d))
        events = (lowest <= 0.0) & ~held
        if events.any():
            # Where the wings rest the torque on a body at rest is 0 (a body at rest is held all step) and ψ̇ of a
            # coasting one falls monotonically: its event is a stop, located on the step itself. The others (the
            # wings moving) go through the sub-steps.
            quiet = events & ~moving[j]
            stops = np.flatnonzero(quiet & (v1 * d <= 0.0))
            passing = events & strong[j] & (push[j] == -d)
            turns = np.flatnonzero(passing & (v1 * d <= 0.0))
            if turns.size:
                step = _FrictionStep(j=j, cols=turns, accel=subset(turns), steps=steps, rates=rates, moving=moving,
                                     iota=iota, viscous=viscous, coulomb=coulomb)
                state_end[turns], integral_end[turns] = step.turn(s0=state[turns], v0=v0[turns], v1=v1[turns],
                                                                  base=integral[turns])
            if stops.size:
                step = _FrictionStep(j=j, cols=stops, accel=subset(stops), steps=steps, rates=rates, moving=moving,
                                     iota=iota, viscous=viscous, coulomb=coulomb)
                state_end[stops], integral_end[stops] = step.stop(
                    s0=state[stops], v0=v0[stops], v1=v1[stops], base=integral[stops],
                    end_share=shift_node[j + 1, stops])
            cols = np.flatnonzero(events & ~quiet & ~passing)
            if cols.size:
                step = _FrictionStep(j=j, cols=cols, accel=subset(cols), steps=steps, rates=rates, moving=moving,
                                     iota=iota, viscous=viscous, coulomb=coulomb)
                state_end[cols], integral_end[cols] = step.advance(
                    s0=state[cols], v0=v0[cols], base=integral[cols], end_share=shift_node[j + 1, cols])
        state, integral = state_end, integral_end
        if (j + 1) % n_sub == 0:
            k = (j + 1) // n_sub
            out[k] = integral + inertial[k]
    return out


class _FrictionStep:
    """The friction events of one RK4 step j for the columns ``cols`` (see :func:`_friction_run`), all of them at once
    (masks select; the columns are few and numpy's per-call cost is what counts). Fractions x of the step."""

    def __init__(self, *, j: int, cols: np.ndarray, accel, steps: np.ndarray, rates: tuple[np.ndarray, ...],
                 moving: np.ndarray, iota: np.ndarray, viscous: np.ndarray, coulomb: np.ndarray) -> None:
        rr, rl, mr, ml = rates
        self.accel, self.h, self.moving = accel, steps[j, cols], moving[j, cols]
        self.iota, self.viscous, self.coulomb = iota[cols], viscous[cols], coulomb[cols]
        # Each wing's rate as the quadratic r0 + x (b1 + x b2) through its start, middle and end rates (x = 0, ½, 1).
        self.coef = []
        for node, mid in ((rr, mr), (rl, ml)):
            r0, rm, r1 = node[j, cols], mid[j, cols], node[j + 1, cols]
            self.coef.append((r0, 4.0 * rm - 3.0 * r0 - r1, 2.0 * r0 - 4.0 * rm + 2.0 * r1))

    def share(self, x: np.ndarray) -> np.ndarray:
        """The wings' share ι (q̇_r − q̇_l) of s at fractions x: s of a body at rest."""
        (r0, r1, r2), (l0, l1, l2) = self.coef
        return self.iota * ((r0 - l0) + x * ((r1 - l1) + x * (r2 - l2)))

    def wings(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The wings' rates about +x (2, n) and their share of s at fractions x."""
        (r0, r1, r2), (l0, l1, l2) = self.coef
        r, l = r0 + x * (r1 + x * r2), l0 + x * (l1 + x * l2)
        return np.stack([r, -l]), self.iota * (r - l)

    def held(self, x: np.ndarray) -> np.ndarray:
        """The torque (ds/dt) a body at rest must be held against at fractions x: the aerodynamic one at ψ̇ = 0 minus
        the reaction ι (q̈_r − q̈_l); zero where the wings rest."""
        (r0, r1, r2), (l0, l1, l2) = self.coef
        w = np.stack([r0 + x * (r1 + x * r2), -(l0 + x * (l1 + x * l2))])
        reaction = self.iota * ((r1 - l1) + 2.0 * x * (r2 - l2)) / self.h
        return np.where(self.moving, self.accel(np.zeros_like(x), w) - reaction, 0.0)

    def part(self, s0: np.ndarray, xa: np.ndarray, xb: np.ndarray, sign: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """RK4 over the fractions [xa, xb] with the Coulomb sign held: s and ψ̇ at xb, ∫ s dt, and ψ̇ at the middle
        (the stage whose product with ``sign`` is the smaller)."""
        hh = (xb - xa) * self.h
        (wa, sa), (wm, sm), (wb, sb) = self.wings(xa), self.wings(0.5 * (xa + xb)), self.wings(xb)
        force = self.coulomb * sign

        def f(s: np.ndarray, w: np.ndarray, share: np.ndarray) -> np.ndarray:
            v = s - share
            return self.accel(v, w) - self.viscous * v - force

        k1 = f(s0, wa, sa)
        s2 = s0 + 0.5 * hh * k1
        k2 = f(s2, wm, sm)
        s3 = s0 + 0.5 * hh * k2
        k3 = f(s3, wm, sm)
        s4 = s0 + hh * k3
        k4 = f(s4, wb, sb)
        s_end = s0 + (hh / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        v2, v3 = s2 - sm, s3 - sm
        middle = np.where(v2 * sign <= v3 * sign, v2, v3)
        return s_end, s_end - sb, (hh / 6.0) * (s0 + 2.0 * (s2 + s3) + s4), middle

    def resting(self, xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
        """∫ s dt over [xa, xb] at rest: s is the wings' share, a quadratic in x (Simpson is exact)."""
        return (xb - xa) * self.h / 6.0 * (self.share(xa) + 4.0 * self.share(0.5 * (xa + xb)) + self.share(xb))

    def stop(self, *, s0: np.ndarray, v0: np.ndarray, v1: np.ndarray, base: np.ndarray, end_share: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """s and ∫ s dt at the step's end for bodies that coast to a stop in it with the wings at rest: ψ̇ from ``v0``
        at its start to ``v1`` (the other sign) at its end of the sign-held step, stopped where the line between them
        crosses 0 (ψ is stationary there: the stop's time error moves it to second order only), at rest after."""
        sign, zero, one = np.sign(v0), np.zeros(s0.size), np.ones(s0.size)
        x0 = np.clip(v0 / (v0 - v1), 0.0, 1.0)
        return end_share.copy(), base + self.part(s0, zero, x0, sign)[2] + self.resting(x0, one)

    def turn(self, *, s0: np.ndarray, v0: np.ndarray, v1: np.ndarray, base: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """s and ∫ s dt at the step's end for bodies that reverse in it, the torque beating γ against their motion all
        step: the Coulomb sign held up to where ψ̇ reaches 0 (between ``v0`` and ``v1`` of the sign-held step, whose
        line is exact up to there and off by less than 2γ h after), flipped from there on."""
        sign, zero, one = np.sign(v0), np.zeros(s0.size), np.ones(s0.size)
        x0 = np.clip(v0 / (v0 - v1), 0.0, 1.0)
        s_mid, _, area, _ = self.part(s0, zero, x0, sign)
        s_end, _, rest, _ = self.part(s_mid, x0, one, -sign)
        return s_end, base + area + rest

    def advance(self, *, s0: np.ndarray, v0: np.ndarray, base: np.ndarray, end_share: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """s and ∫ s dt at the step's end, from s = ``s0``, ψ̇ = ``v0`` (0: at rest) and ∫ s dt = ``base`` at its
        start, in :data:`_EVENT_SUBSTEPS` sub-steps (the torque on the body may swing through ±c within one sample
        interval of a stroke). In each: a moving body by RK4 with the Coulomb sign held, stopped where ψ̇ reaches 0
        (interpolated linearly: ψ is stationary there, so the stop's time error moves it to second order only); a
        body at rest held while the torque stays within γ at the start, middle and end of what is left of the
        sub-step, else moving off from where it first exceeds γ (regula falsi, Illinois), in its direction, and at
        rest at the sub-step's end if it stopped again. ``end_share``, s at rest at the end, is the loop's own (so
        that the next step sees ψ̇ = 0 exactly)."""
        n = s0.size
        s, area = s0.copy(), base.copy()
        rest = v0 == 0.0
        for k in range(_EVENT_SUBSTEPS):
            xa = np.full(n, k / _EVENT_SUBSTEPS)
            xb = np.full(n, (k + 1) / _EVENT_SUBSTEPS)
            x0 = xa
            if not rest.all():
                va = s - self.share(xa)
                sign = np.where(rest, 0.0, np.sign(va))
                s_m, v_m, a_m, v_mid = self.part(s, xa, xb, sign)
                early = v_mid * sign <= 0.0  # through 0 by the middle (a dip and back included), else by the end
                keep = ~rest & ~early & (v_m * sign > 0.0)
                cross = ~rest & ~keep
                if cross.any():
                    # Linear between the start, the middle and the end: the two pieces meet at ½ when ψ̇ is 0 there,
                    # so the stop moves continuously with the parameters.
                    frac = np.where(early, 0.5 * va / np.where(cross & early, va - v_mid, 1.0),
                                    0.5 + 0.5 * v_mid / np.where(cross & ~early, v_mid - v_m, 1.0))
                    x0 = np.where(cross, xa + np.clip(frac, 0.0, 1.0) * (xb - xa), xa)
                    a_m = np.where(cross, self.part(s, xa, x0, sign)[2], a_m)
                s = np.where(keep, s_m, s)
                area = np.where(rest, area, area + a_m)
                rest = rest | cross
            if rest.any():
                s, area, rest = self._from_rest(s=s, area=area, rest=rest, x0=x0, xb=xb)
        return np.where(rest, end_share, s), area

    def _from_rest(self, *, s: np.ndarray, area: np.ndarray, rest: np.ndarray, x0: np.ndarray, xb: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The columns ``rest``, at rest from fraction x0 with ∫ s dt = ``area`` there, to fraction xb: s, ∫ s dt and
        whether at rest at xb (the other columns pass through)."""
        xm = 0.5 * (x0 + xb)
        probes = [self.held(x) for x in (x0, xm, xb)]
        over = [rest & (np.abs(p) > self.coulomb) for p in probes]
        go = over[0] | over[1] | over[2]
        s_out = np.where(rest, self.share(xb), s)
        area_out = np.where(rest, area + self.resting(x0, xb), area)
        if not go.any():
            return s_out, area_out, rest
        # It moves off from where |held| first reaches γ, between x0 and the first probe beyond, in the direction that
        # torque pushes.
        push = np.select([over[0], over[1]], [probes[0], probes[1]], probes[2])
        late = go & ~over[0]
        a, b = x0, np.where(late, np.where(over[1], xm, xb), x0)
        fa = np.where(late, np.abs(probes[0]) - self.coulomb, -1.0)
        fb = np.where(late, np.abs(push) - self.coulomb, 1.0)
        if late.any():
            side = np.zeros(s.size)
            for _ in range(6):
                x = b - fb * (b - a) / (fb - fa)
                fx = np.where(late, np.abs(self.held(x)) - self.coulomb, 1.0)
                right = fx > 0.0  # the root is left of x: x replaces b
                # Illinois: an end kept twice in a row has its value halved (no one-sided stall).
                fa = np.where(right & (side > 0.0), 0.5 * fa, fa)
                fb = np.where(~right & (side < 0.0), 0.5 * fb, fb)
                a, fa = np.where(right, a, x), np.where(right, fa, fx)
                b, fb = np.where(right, x, b), np.where(right, fx, fb)
                side = np.where(right, 1.0, -1.0)
        start = np.where(late, b - fb * (b - a) / (fb - fa), x0)
        direction = np.where(go, np.sign(push), 0.0)
        s_moved, v_moved, a_moved, _ = self.part(self.share(start), start, xb, direction)
        moved = go & (v_moved * direction > 0.0)  # else it moved off and stopped again: at rest at xb
        s_out = np.where(moved, s_moved, s_out)
        area_out = np.where(moved, area + self.resting(x0, start) + a_moved, area_out)
        return s_out, area_out, rest & ~moved


# ------------------------------------------------------------------------------------------------ the fit

@dataclass
class _Problem:
    batch: _Batch
    names: tuple[str, ...]  # global nonlinear parameters in x; the free initial rates follow
    fixed: dict
    n_sub: int = 1
    evaluations: int = 0

    @property
    def n_global(self) -> int:
        return len(self.names)

    def unpack(self, x: np.ndarray) -> tuple[float, float, float, np.ndarray]:
        values = dict(self.fixed)
        values.update(zip(self.names, x[: self.n_global]))
        return values["c_star"], values["i_star"], values["u"], x[self.n_global:]

    @property
    def fits_friction(self) -> bool:
        return "viscous" in self.names

    def friction(self, x: np.ndarray) -> tuple[float, float]:
        """Bearing friction b [1/s], c [rad/s²] of a parameter vector (0, 0 when not fitted)."""
        values = dict(zip(self.names, x[: self.n_global]))
        return values.get("viscous", 0.0), values.get("coulomb", 0.0)

    def simulate_many(self, xs: np.ndarray) -> np.ndarray:
        """Modelled roll (P, K·N) flattened per parameter vector (rows of ``xs``), without offsets."""
        cs, iis, us = [], [], []
        for x in xs:
            c, i, u, _ = self.unpack(x)
            cs.append(c), iis.append(i), us.append(u)
        self.evaluations += len(xs)
        if not self.fits_friction:
            # Enough RK4 sub-steps for the stiffest set (one count for all: the differences stay consistent).
            self.n_sub = max(_substeps(self.batch, c, i, u) for c, i, u in zip(cs, iis, us))
            sim = _simulate(self.batch, np.array(cs), np.array(iis), np.array(us), xs[:, self.n_global:], self.n_sub)
            return sim.reshape(len(xs), -1)
        bs, cc = (np.array(v) for v in zip(*(self.friction(x) for x in xs)))
        self.n_sub = max(_substeps(self.batch, c, i, u, b) for c, i, u, b in zip(cs, iis, us, bs))
        sim = _simulate(self.batch, np.array(cs), np.array(iis), np.array(us), xs[:, self.n_global:], self.n_sub,
                        friction=(bs, cc))
        return sim.reshape(len(xs), -1)

    def project(self, values: np.ndarray) -> np.ndarray:
        """Subtract each offset group's mean (axis 0: flat samples)."""
        out = values.copy()
        for g in self.batch.groups:
            out[g] -= out[g].mean(axis=0)
        return out

    def residuals(self, x: np.ndarray) -> np.ndarray:
        sim = self.simulate_many(x[None, :])[0]
        out = self.project(self.batch.roll.ravel() - sim)[self.batch.mask.ravel()]
        # A trial step far out (a huge initial rate) may overflow: a large finite residual makes the trust region
        # shrink instead of stopping the fit.
        return np.where(np.isfinite(out), out, 1e3)

    def steps(self, x: np.ndarray) -> np.ndarray:
        """Forward-difference steps: relative for the globals, one common step for the free initial rates."""
        steps = [1e-6 * max(abs(v), 0.1) for v in x[: self.n_global]]
        if x.size > self.n_global:
            steps.append(1e-6 * max(float(np.max(np.abs(x[self.n_global:]))), 1.0))
        return np.array(steps)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """Forward differences of the modelled roll, all in one run: the base, each global parameter, and all free
        initial rates at once (each moves only its own window); projected like the residuals."""
        dx = self.steps(x)
        xs = [x]
        for p in range(self.n_global):
            xp = x.copy()
            xp[p] += dx[p]
            xs.append(xp)
        if x.size > self.n_global:
            xp = x.copy()
            xp[self.n_global:] += dx[-1]
            xs.append(xp)
        sims = self.simulate_many(np.array(xs))
        base = sims[0]
        cols = np.zeros((base.size, x.size))
        for p in range(self.n_global):
            cols[:, p] = -(sims[1 + p] - base) / dx[p]
        if x.size > self.n_global:
            delta = -(sims[-1] - base) / dx[-1]
            n = self.batch.mask.shape[1]
            for j, k in enumerate(self.batch.free_rate):
                rows = slice(k * n, (k + 1) * n)
                cols[rows, self.n_global + j] = delta[rows]
        cols = self.project(cols)[self.batch.mask.ravel()]
        return np.where(np.isfinite(cols), cols, 0.0)

    def group_sensitivity(self, x: np.ndarray, group: np.ndarray) -> np.ndarray:
        """Mean over ``group``'s samples of ∂(modelled roll)/∂x, unprojected (for the bias's variance)."""
        dx = self.steps(x)
        xs = [x]
        for p in range(x.size):
            xp = x.copy()
            xp[p] += dx[p] if p < self.n_global else dx[-1]
            xs.append(xp)
        sims = self.simulate_many(np.array(xs))
        return np.array([np.mean(sims[1 + p][group] - sims[0][group]) / (dx[p] if p < self.n_global else dx[-1])
                         for p in range(x.size)])


def _regression_start(batch: _Batch, u: float, fixed_i: float | None) -> tuple[float, float] | None:
    """C*, I* from the linear regression of the twice-integrated momentum form (module docstring, step 3)."""
    t, roll, mask = batch.t, batch.roll, batch.mask
    m = max(1, min(3, (int(batch.n_valid.min()) - 1) // 2))
    roll_s, roll_rate, _ = _local_quadratic(t, roll, batch.n_valid, m)
    rate = roll_rate
    rate_r, rate_l = batch.rate_r.T, batch.rate_l.T
    torque = wing_torque(w=rate + rate_r, u=u) + wing_torque(w=rate - rate_l, u=u)
    h = np.diff(t, axis=1) * mask[:, 1:]
    first = np.concatenate([np.zeros((t.shape[0], 1)), np.cumsum(0.5 * h * (torque[:, 1:] + torque[:, :-1]), 1)], 1)
    second = np.concatenate([np.zeros((t.shape[0], 1)), np.cumsum(0.5 * h * (first[:, 1:] + first[:, :-1]), 1)], 1)
    # Wing angle difference from the rates (trapezoid), so that the regression sees the same smoothed wings.
    d_rate = rate_r - rate_l
    diff = np.concatenate([np.zeros((t.shape[0], 1)), np.cumsum(0.5 * h * (d_rate[:, 1:] + d_rate[:, :-1]), 1)], 1)
    y = roll_s - roll_s[:, :1]
    # y = C*·second − I*·(2y + diff) + Ω0·t + const, per window const and (unless re-centred) slope.
    reg_c = second
    reg_i = -(2.0 * y + diff)
    rows_y, rows_c, rows_i = [], [], []
    for k in range(t.shape[0]):
        nv = batch.n_valid[k]
        basis = [np.ones(nv)] if batch.recentred[k] else [np.ones(nv), t[k, :nv]]
        q, _ = np.linalg.qr(np.stack(basis, axis=1))

        def proj(v: np.ndarray) -> np.ndarray:
            return v - q @ (q.T @ v)

        rows_y.append(proj(y[k, :nv]))
        rows_c.append(proj(reg_c[k, :nv]))
        rows_i.append(proj(reg_i[k, :nv]))
    yy, cc, ii = (np.concatenate(v) for v in (rows_y, rows_c, rows_i))
    try:
        if fixed_i is None:
            coef, *_ = np.linalg.lstsq(np.stack([cc, ii], axis=1), yy, rcond=None)
            c_star, i_star = float(coef[0]), float(coef[1])
        else:
            # (1 + 2I*) y + I* diff = C*·second  ⇒  y + I*(2y + diff) = C*·second.
            target = yy - fixed_i * ii
            c_star, i_star = float(np.dot(cc, target) / np.dot(cc, cc)), fixed_i
    except np.linalg.LinAlgError:
        return None
    if not (math.isfinite(c_star) and math.isfinite(i_star)) or c_star <= 0.0:
        return None
    return c_star, float(np.clip(i_star, 0.0, 5.0))


def _check_content(batch: _Batch, fit_i: bool, sigma_roll: float) -> None:
    """Raise IdentificationError when the data structurally cannot determine C* or I*."""
    mask = batch.mask
    # How far the body moved beyond the encoder's noise: the largest spread of the roll within a window.
    spread = max(float(np.std(batch.roll[k, : batch.n_valid[k]])) for k in range(mask.shape[0]))
    known_rates = batch.rate0[np.isfinite(batch.rate0)]
    moving_body = known_rates.size and float(np.max(np.abs(known_rates))) > 1e-3
    if spread <= 3.0 * sigma_roll + 0.01 * _DEG and not moving_body:
        raise IdentificationError(
            f"C* is not determined: the body did not roll in any of the {mask.shape[0]} strokes (spread of the roll "
            f"at most {math.degrees(spread):.3f} deg against a noise of {math.degrees(sigma_roll):.3f} deg) and "
            "never started rolling; symmetric strokes from rest leave the body still whatever C* and I* are. Fly "
            "strokes with unequal sweeps or peak times.", parameter="c_star")
    if fit_i:
        rr, rl = batch.rate_r.T, batch.rate_l.T
        h = np.diff(batch.t, axis=1) * mask[:, 1:]
        d_rate = rr - rl
        diff = np.cumsum(0.5 * h * (d_rate[:, 1:] + d_rate[:, :-1]), axis=1)
        excursion = float(np.max(np.ptp(np.concatenate([np.zeros((diff.shape[0], 1)), diff], 1), axis=1)))
        floor = max(0.5 * _DEG, 20.0 * batch.sigma_wing)
        if excursion <= floor:
            raise IdentificationError(
                f"I* is not determined: in every stroke both wings moved alike (q_r - q_l varied by at most "
                f"{math.degrees(excursion):.3f} deg), so the wings' accelerations are symmetric (q''_r - q''_l = 0) "
                "and I* acts only through 1 + 2I* together with C*: only C*/(1 + 2I*) can be determined. Fly strokes "
                "with unequal sweeps or peak times, or fix I* (i_star=..., rollflap identify --i-star).",
                parameter="i_star")


def _describe_amplitudes(windows: tuple[StrokeWindow, ...]) -> str | None:
    """A note when every stroke has the same sweeps (one operating point), else None."""
    right = np.array([abs(w.sweep_right) for w in windows])
    left = np.array([abs(w.sweep_left) for w in windows])
    scale = max(float(np.max(right)), float(np.max(left)), 1e-9)
    if np.ptp(right) < 0.03 * scale and np.ptp(left) < 0.03 * scale:
        return (f"all {len(windows)} strokes have the same sweeps ({math.degrees(np.mean(right)):.1f} deg right, "
                f"{math.degrees(np.mean(left)):.1f} deg left): the estimates rest on one operating point; strokes of "
                "several amplitudes check the model (the torque's w|w| law) as well as its parameters")
    return None


def identify(
    *,
    recordings: Sequence[RigRecording],
    u_star: float = 0.0,
    reference_duration: float | None = None,
    fit_u: bool = False,
    i_star: float | None = None,
    use_measured_rate: bool = True,
    starts_centred: bool = False,
    initial: str | tuple[float, float] = "regression",
    detection: StrokeDetection = StrokeDetection(),
    max_relative_se_c_star: float = 0.25,
    max_se_i_star: float = 0.25,
    fit_friction: bool = False,
) -> IdentificationResult:
    """Fit C*, I*, a roll-encoder bias (and U, and the bearing friction, on request) to rig recordings by output error.

    Parameters
    ----------
    recordings : sequence of RigRecording
        One or more recordings (separate files stay separate: their times are never merged).
    u_star : float
        U = V∞ t_f/s̄ at ``reference_duration`` (>= 0; the start value when ``fit_u``). The model uses
        u = U/t_f,ref in 1/s for every stroke, whatever its duration (same V∞ and s̄).
    reference_duration : float or None
        t_f,ref in s. Required when ``u_star`` > 0; default the median motion duration of the strokes.
    fit_u : bool
        Fit U too.
    i_star : float or None
        Fix I* at this value (>= 0) instead of fitting it (e.g. when the strokes are symmetric).
    use_measured_rate : bool
        Use the measured roll rate at a window's start where finite; else every non-re-centred window's initial
        rate is fitted.
    starts_centred : bool
        Each recording begins with the body at rest at the rig's zero (its first stroke then pins the bias).
    initial : "regression", "default" or (C*, I*)
        Start values: the linear regression of the integrated momentum form (falls back to (1, 0.1) when that
        fails), (1, 0.1), or given.
    detection : StrokeDetection
        Stroke-finding settings.
    max_relative_se_c_star, max_se_i_star : float
        Largest standard error (relative for C*, absolute for I*) accepted as "determined".
    fit_friction : bool
        Fit the bearing friction too, the sim's model: Ω̇ = C* (τ_r* + τ_l*) − b ψ̇ − c sign ψ̇ with stiction
        (b >= 0 in 1/s, c >= 0 in rad/s², per body inertia; see :class:`rollflap_ros.sim.rig.RigSimulator`). Each
        stroke's window is then followed by its coast (the module docstring; ``strokes`` holds them, ``coast``
        True), where friction shows. The default (False) is the frictionless fit, b = c = 0, exactly as before.

    Returns
    -------
    IdentificationResult

    Raises
    ------
    IdentificationError
        No strokes, too few samples, or a parameter the data do not determine (the message says why and what to
        change).
    ValueError
        Invalid arguments.
    """
    started = time.perf_counter()
    if not recordings:
        raise ValueError("give at least one recording")
    checks.non_negative("u_star", u_star)
    if reference_duration is not None:
        checks.positive("reference_duration", reference_duration, unit="s")
    if u_star > 0.0 and reference_duration is None:
        raise ValueError("u_star > 0 needs the reference_duration it is given at")
    if i_star is not None:
        checks.non_negative("i_star", i_star)
    if not isinstance(fit_friction, (bool, np.bool_)):
        checks.fail("fit_friction", "True or False", fit_friction)

    windows: list[StrokeWindow] = []
    for index, rec in enumerate(recordings):
        windows += find_strokes(recording=rec, detection=detection, starts_centred=starts_centred,
                                use_measured_rate=use_measured_rate, index=index)
    n_total = sum(len(r) for r in recordings)
    if not windows:
        raise IdentificationError(
            f"no strokes found in {n_total} samples: the wings never moved from rest by more than "
            f"{math.degrees(detection.min_excursion):.2f} deg (and back to rest)", parameter="strokes")
    coasts: list[StrokeWindow] = []
    n_still = 0
    if fit_friction:
        coasts, n_still = _coasts(recordings=recordings, strokes=tuple(windows), detection=detection,
                                  starts_centred=starts_centred, use_measured_rate=use_measured_rate)
        windows += coasts
    windows_t = tuple(windows)
    batch = _build_batch(recordings, windows_t, still=fit_friction)
    n_samples = int(batch.mask.sum())
    durations = np.array([w.duration for w in windows_t if not w.coast])
    ref = reference_duration if reference_duration is not None else max(round(float(np.median(durations)), 3), 1e-3)
    u0 = u_star / ref

    names = ["c_star"] + ([] if i_star is not None else ["i_star"]) + (["u"] if fit_u else []) + (
        ["viscous", "coulomb"] if fit_friction else [])
    n_linear = len(batch.groups)
    n_params = len(names) + batch.free_rate.size + n_linear
    if n_samples < max(30, 5 * n_params):
        raise IdentificationError(
            f"too few samples: {n_samples} in {len(windows_t)} strokes for {n_params} parameters "
            f"({len(names)} model, {n_linear} offsets, {batch.free_rate.size} initial rates); need at least "
            f"{max(30, 5 * n_params)}", parameter="samples")
    sigma_roll = _noise_scale(batch.roll[batch.mask])
    _check_content(batch, i_star is None, sigma_roll)

    if isinstance(initial, str):
        if initial not in ("regression", "default"):
            checks.fail("initial", "'regression', 'default' or (C*, I*)", initial)
        start = _regression_start(batch, u0, i_star) if initial == "regression" else None
        start = start or (1.0, 0.1 if i_star is None else i_star)
    else:
        start = (float(initial[0]), float(initial[1]))
    if i_star is not None:
        start = (start[0], i_star)

    fixed = {"i_star": i_star, "u": u0}
    problem = _Problem(batch=batch, names=tuple(names), fixed={k: v for k, v in fixed.items() if v is not None})
    x0 = [start[0]] + ([] if i_star is not None else [start[1]]) + ([max(u0, 0.5 / ref)] if fit_u else []) + (
        [0.0, 0.0] if fit_friction else [])
    x0 = np.concatenate([x0, batch.rate_guess])
    # The nodes' parameter ranges (model.params; U at t_f,ref, so u = U / t_f,ref).
    friction_lower, friction_upper = (([BEARING_VISCOUS_RANGE[0], BEARING_COULOMB_RANGE[0]],
                                       [BEARING_VISCOUS_RANGE[1], BEARING_COULOMB_RANGE[1]]) if fit_friction
                                      else ([], []))
    lower = [C_STAR_RANGE[0]] + ([] if i_star is not None else [I_STAR_RANGE[0]]) + (
        [U_STAR_RANGE[0] / ref] if fit_u else []) + friction_lower + ([-np.inf] * batch.free_rate.size)
    upper = [C_STAR_RANGE[1]] + ([] if i_star is not None else [I_STAR_RANGE[1]]) + (
        [U_STAR_RANGE[1] / ref] if fit_u else []) + friction_upper + ([np.inf] * batch.free_rate.size)
    x0 = np.clip(x0, np.array(lower) + 1e-12, np.array(upper) - 1e-12)

    solution = optimize.least_squares(
        problem.residuals, x0, jac=problem.jacobian, bounds=(lower, upper), method="trf", x_scale="jac",
        ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=100,
    )
    x = solution.x
    c_hat, i_hat, u_hat, _ = problem.unpack(x)

    resid = problem.residuals(x)
    jac = problem.jacobian(x)
    dof = n_samples - n_params
    ssr = float(resid @ resid)
    sigma2 = ssr / max(dof, 1)
    # Lag-1 autocorrelation within windows: correlated residuals (model and smoothing errors) carry less
    # information than white ones; widen the intervals by the AR(1) variance factor.
    full = np.zeros(batch.mask.size)
    full[batch.mask.ravel()] = resid
    full = full.reshape(batch.mask.shape)
    pairs = batch.mask[:, 1:] & batch.mask[:, :-1]
    num = float(np.sum((full[:, 1:] * full[:, :-1])[pairs]))
    rho = num / ssr if ssr > 0 else 0.0
    inflation = (1.0 + rho) / (1.0 - rho) if 0.0 < rho < 0.99 else (100.0 if rho >= 0.99 else 1.0)

    scale = np.linalg.norm(jac, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    js = jac / scale
    _, sv, vt = np.linalg.svd(js, full_matrices=False)
    tiny = sv < sv[0] * 1e-10 if sv.size else np.array([], dtype=bool)
    if tiny.any():
        null = np.abs(vt[np.argmax(tiny)])
        worst = int(np.argmax(null[: len(names)]))
        name = names[worst] if null[worst] > 1e-3 else "c_star"
        advice = ("record the body coasting after the strokes, from several rates down to rest" if name in (
            "viscous", "coulomb") else "fly strokes of several amplitudes and unequal peak times")
        raise IdentificationError(
            f"{_label(name)} is not determined: the data leave it free (its effect on the roll equals that of the "
            f"other parameters); {advice}", parameter=_public(name))
    bread = ((vt.T / sv**2) @ vt) / np.outer(scale, scale)  # (JᵀJ)⁻¹
    cov = bread * sigma2 * inflation
    # Per-stroke (cluster-robust) covariance: a model or smoothing error that is systematic within a stroke (the
    # kinks of a triangular stroke, friction, servo lag) but differs between strokes shows in how the strokes'
    # scores scatter. Where it exceeds the AR(1)-widened classical variance, the interval widens to it, with
    # Student's t on K − p degrees of freedom (K strokes, p model parameters).
    n_window = batch.mask.shape[1]
    window_of_row = (np.arange(batch.mask.size) // n_window)[batch.mask.ravel()]
    scores = np.zeros((len(windows_t), x.size))
    np.add.at(scores, window_of_row, jac * resid[:, None])
    k_count = len(windows_t)
    robust = bread @ (scores.T @ scores) @ bread * (k_count / max(k_count - len(names), 1))
    widen = np.sqrt(np.maximum(1.0, np.diag(robust) / np.maximum(np.diag(cov), 1e-300)))
    cov = cov * np.outer(widen, widen)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    robust_used = bool(np.any(widen[: len(names)] > 1.0))
    # The Student t quantile (scipy.stats.t.ppf) from scipy.special: scipy.stats would add a second of import.
    tq = float(special.stdtrit(max(k_count - len(names), 1) if robust_used else max(dof, 1), 0.975))
    # Systematic allowance of the rate estimate: refit with fits one sample wider each side and add the whole shift
    # (in quadrature) to each standard error. The narrow fit's own smoothing bias is a fraction of that shift
    # whenever the bias at least doubles from the narrow to the wider fit, as measured: C* on re-centred strokes
    # +0.24 % → +1.3 % (3- to 5-point fits), I* on a continuous rig −0.003 → −0.007.
    allowance = np.zeros(x.size)
    bias_shift = 0.0
    wide = _build_batch(recordings, windows_t, widen=1, still=fit_friction)
    if wide.half_width > batch.half_width:
        alt = _Problem(batch=wide, names=problem.names, fixed=problem.fixed)
        moved = optimize.least_squares(alt.residuals, x, jac=alt.jacobian, bounds=(lower, upper), method="trf",
                                       x_scale="jac", ftol=1e-8, xtol=1e-8, gtol=1e-8, max_nfev=8)
        problem.evaluations += alt.evaluations
        allowance = np.abs(moved.x - x)
        if batch.recentred.any():
            g = batch.groups[0]
            b_narrow = np.mean(batch.roll.ravel()[g] - problem.simulate_many(x[None, :])[0][g])
            b_wide = np.mean(wide.roll.ravel()[g] - alt.simulate_many(moved.x[None, :])[0][g])
            bias_shift = abs(float(b_wide - b_narrow))
    se_noise = dict(zip(names, se[: len(names)]))
    se = np.sqrt(se**2 + allowance**2)
    cov = cov + np.diag(allowance**2)
    values = dict(zip(names, x[: len(names)]))
    errors = dict(zip(names, se[: len(names)]))

    rel_c = errors["c_star"] / c_hat
    if rel_c > max_relative_se_c_star:
        raise IdentificationError(
            f"C* is not determined well enough: {c_hat:.4g} with a standard error of {100 * rel_c:.0f} % (over "
            f"{100 * max_relative_se_c_star:.0f} %) from {len(windows_t)} strokes; the roll is small against the "
            f"noise (residual {math.degrees(math.sqrt(ssr / n_samples)):.3f} deg). Fly larger, more asymmetric "
            "strokes, or more of them", parameter="c_star")
    if "i_star" in errors and errors["i_star"] > max_se_i_star:
        raise IdentificationError(
            f"I* is not determined well enough: {i_hat:.4g} with a standard error of {errors['i_star']:.3g} (over "
            f"{max_se_i_star:g}); the wings' differential acceleration q''_r - q''_l is too small in these strokes. "
            "Fly strokes with unequal peak times and sweeps, or fix I*", parameter="i_star")
    if "u" in errors and errors["u"] * ref > max(0.25 * u_hat * ref, 0.25):
        raise IdentificationError(
            f"U is not determined well enough: {u_hat * ref:.4g} with a standard error of {errors['u'] * ref:.3g} at "
            f"t_f = {ref:g} s; fly strokes of several durations (wing speeds), or give --u-star", parameter="u_star")

    # The bias: the common offset of the re-centred windows (their true roll starts at 0).
    notes: list[str] = []
    if wide.half_width <= batch.half_width:
        notes.append("no systematic allowance for the wing-rate estimate: the windows are too short for wider fits")
    sim = problem.simulate_many(x[None, :])[0].reshape(batch.mask.shape)
    bias = bias_se = None
    bias_ci = None
    if batch.recentred.any():
        g = batch.groups[0]
        bias = float(np.mean(batch.roll.ravel()[g] - sim.ravel()[g]))
        # Var(b̂) = σ²/n_R + sᵀ Σ s with s the mean sensitivity over the re-centred samples (the projected residuals
        # that fix the other parameters are orthogonal to that mean, so the two parts are uncorrelated).
        sens = problem.group_sensitivity(x, g)
        # The mean's own variance: white, AR(1)-widened, or from the scatter of the windows' mean residuals (per
        # stroke, cluster-robust), whichever is largest.
        own = sigma2 * inflation / g.size
        rec_windows = np.flatnonzero(batch.recentred)
        sums = np.array([np.sum(batch.roll[k, : batch.n_valid[k]] - sim[k, : batch.n_valid[k]] - bias)
                         for k in rec_windows])
        if sums.size > 1:
            own = max(own, float(np.sum(sums**2)) / g.size**2 * sums.size / (sums.size - 1))
        bias_var = own + float(sens @ cov @ sens) + bias_shift**2
        bias_se = math.sqrt(max(bias_var, 0.0))
        bias_ci = (bias - tq * bias_se, bias + tq * bias_se)
    else:
        notes.append("roll bias not determined: no stroke started from a re-centred body (with the roll carried "
                     "over, a bias cannot be told from where the body stood); re-centre between trials or pass "
                     "starts_centred / --starts-centred if the recording begins at the rig's zero")
    amp = _describe_amplitudes(tuple(w for w in windows_t if not w.coast))
    if amp:
        notes.append(amp)
    if fit_friction:
        notes.append(f"bearing friction fitted on {len(coasts)} coasts after the strokes (each from its own rate)"
                     + (f"; {n_still} coasts left out, the body stood still in them" if n_still else "")
                     + ("" if coasts else ": without a coast only the strokes themselves show it"))
    if batch.free_rate.size:
        notes.append(f"{batch.free_rate.size} strokes started from an unmeasured roll rate (fitted)")
    if robust_used:
        notes.append(f"confidence intervals from the scatter between strokes (per-stroke cluster-robust, widened "
                     f"x{float(np.max(widen[: len(names)])) * math.sqrt(inflation):.1f} over the white-noise ones)")
    elif inflation > 1.0:
        notes.append(f"confidence intervals widened x{math.sqrt(inflation):.2f} for correlated residuals "
                     f"(lag-1 autocorrelation {rho:.2f})")

    resid_full = (batch.roll - (sim + 0.0)).ravel()
    offsets = np.zeros(batch.mask.size)
    for grp in batch.groups:
        offsets[grp] = resid_full[grp].mean()
    final = (resid_full - offsets).reshape(batch.mask.shape)
    stroke_rms = tuple(float(np.sqrt(np.mean(final[k, : batch.n_valid[k]] ** 2))) for k in range(len(windows_t)))
    corr = float("nan")
    if "i_star" in names:
        ci_, ii_ = names.index("c_star"), names.index("i_star")
        corr = float(cov[ci_, ii_] / math.sqrt(cov[ci_, ci_] * cov[ii_, ii_]))

    def ci(name: str, factor: float = 1.0) -> tuple[float, float] | None:
        if name not in values:
            return None
        return ((values[name] - tq * errors[name]) * factor, (values[name] + tq * errors[name]) * factor)

    fitted = ["c_star"] + (["i_star"] if i_star is None else []) + (["u_star"] if fit_u else []) + (
        ["roll_bias"] if bias is not None else []) + (["bearing_viscous", "bearing_coulomb"] if fit_friction else [])
    return IdentificationResult(
        c_star=float(c_hat), i_star=float(i_hat), u_star=float(u_hat * ref), reference_duration=float(ref),
        roll_bias=bias, c_star_ci95=ci("c_star"), i_star_ci95=ci("i_star"), u_star_ci95=ci("u", ref),
        roll_bias_ci95=bias_ci, c_star_se=float(errors["c_star"]),
        i_star_se=float(errors["i_star"]) if "i_star" in errors else None,
        u_star_se=float(errors["u"] * ref) if "u" in errors else None, roll_bias_se=bias_se,
        c_star_se_noise=float(se_noise["c_star"]),
        i_star_se_noise=float(se_noise["i_star"]) if "i_star" in se_noise else None, correlation=corr,
        residual_rms=math.sqrt(ssr / n_samples), n_strokes=sum(not w.coast for w in windows_t), n_samples=n_samples,
        n_parameters=n_params, fitted=tuple(fitted), initial=(float(start[0]), float(start[1])), strokes=windows_t,
        stroke_rms=stroke_rms, residual_autocorrelation=float(rho), notes=tuple(notes),
        n_evaluations=problem.evaluations, elapsed=time.perf_counter() - started,
        bearing_viscous=float(values.get("viscous", 0.0)), bearing_coulomb=float(values.get("coulomb", 0.0)),
        bearing_viscous_ci95=ci("viscous"), bearing_coulomb_ci95=ci("coulomb"),
        bearing_viscous_se=float(errors["viscous"]) if "viscous" in errors else None,
        bearing_coulomb_se=float(errors["coulomb"]) if "coulomb" in errors else None,
    )


def _label(name: str) -> str:
    return {"c_star": "C*", "i_star": "I*", "u": "U", "viscous": "the viscous bearing friction b",
            "coulomb": "the Coulomb bearing friction c"}.get(name, name)


def _public(name: str) -> str:
    return {"u": "u_star", "viscous": "bearing_viscous", "coulomb": "bearing_coulomb"}.get(name, name)
