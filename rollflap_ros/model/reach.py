"""Reach tables of the planner's policy: every stroke the policy can fly, as a few smooth curves, solved at start-up.

Strokes are written in policy coordinates: the mean sweep m = (Δφ_r + Δφ_L)/2, the differential sweep
d = (Δφ_L − Δφ_r)/2 (d > 0 rolls to ψ > 0 in docs/model.md's signs) and the free peak-time parameter x of the rule
(``zero_momentum.peaks_from_rule``; mirror: p_L = x, p_r = 1 − x). Zero momentum at the end of the stroke ties x to (m, d), so for each sign of ψ the
policy's strokes form one path:

1. the *line* at the nominal mean sweep m₀, from d = 0 outwards to the edge of feasibility at m₀;
2. when widening, the *edge* of the feasible set for m from m₀ up to the sweep limit S: at each m the largest |d|
   the limits allow. Along the edge one constraint is active at a time — a peak-time bound (x at x_lo or x_hi,
   d solved) or the sweep cap (|d| = min(m, S − m), x solved) — so the edge is a chain of smooth segments whose
   joints are solved exactly.

Each curve is sampled at Chebyshev–Lobatto nodes (every node solved to machine precision by bracketed root finding
on the fixed-step integrator ``dynamics.final_state``) and interpolated by cubic splines, which is what makes a query
a few spline evaluations. Assumed structure, checked by the tests against the adaptive reference: the zero-momentum
root in x is unique and ψ grows monotonically with d along the line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq, elementwise, minimize_scalar

from .dynamics import final_state
from .params import ModelParams
from .zero_momentum import peaks_from_rule

# RK4 steps for the table solves: the end-of-stroke rate then agrees with the adaptive reference to ~1e-8 at C* <= 5,
# two orders inside the planner's 1e-6 promise (tests/model/test_inverse.py checks the promise itself). A stiffer
# model gets more (:func:`steps_for`), up to MAX_STEPS; beyond that the table is not built (:class:`ReachError`).
N_STEPS = 192
MAX_STEPS = 6 * N_STEPS
# Largest stiffness per step (:func:`stiffness`) the explicit RK4 of the table solves runs at. Measured (triangular,
# mirror, 160 deg sweep cap): solves blew up from 0.44 per step on and held at 0.39 and below, along both the C* axis
# (U = 0, C* 20-100) and the U axis (C* = 1, U 150-300, and C* = 5, U = 50); 0.25 keeps a margin of 1.6 to the
# failures. Every table is still checked for a finite solution.
STIFFNESS_PER_STEP = 0.25
# Nodes per curve: cubic splines on 49 Chebyshev–Lobatto nodes kept the final rate within 6e-8 of zero against the
# adaptive reference (25 nodes: 9e-7), with the error falling as h⁴.
N_NODES = 49
# Samples of the edge over [m₀, S] used only to find which constraint is active where.
N_SCAN = 24
_TOL = {"xatol": 1e-13, "xrtol": 1e-13, "fatol": 1e-12, "frtol": 0.0}


class ReachError(RuntimeError):
    """The policy's paths could not be solved for a model and set of limits (the message says why)."""


def stiffness(*, params: ModelParams, sweep_cap: float) -> float:
    """How stiff the stroke's roll-momentum equation is, per unit τ: C*/(1 + 2I*) · max(0.6 U, S).

    The aerodynamic damping of both wings, |∂Ω'/∂Ω| = C*/(1 + 2I*) · Σ ∂τ*/∂w, is at most C*/(1 + 2I*) · (8U/3 + 4|w|)
    with |w| up to about 2S (the peak joint rate 2Δφ). The linear part (U) damps over the whole stroke, the quadratic
    part (|w|) only near the peak rates; the weights and the max (not the sum) are what matched the measured limits of
    the fixed-step solves (see STIFFNESS_PER_STEP).

    Parameters
    ----------
    params : ModelParams
        C*, I*, U at the stroke duration in question.
    sweep_cap : float
        Largest sweep S of either wing, rad.
    """
    return params.c_star / (1.0 + 2.0 * params.i_star) * float(np.maximum(0.6 * params.u_star, sweep_cap))  # NaN stays


def steps_for(*, params: ModelParams, sweep_cap: float) -> int | None:
    """RK4 steps per stroke for the table solves of a model: N_STEPS, more for a stiff one; None above MAX_STEPS.

    Parameters
    ----------
    params : ModelParams
        C*, I*, U at the stroke duration in question.
    sweep_cap : float
        Largest sweep S of either wing, rad.

    Returns
    -------
    int or None
        Steps that keep :func:`stiffness` per step at or below STIFFNESS_PER_STEP (a multiple of 32, at least
        N_STEPS), or None when that would take more than MAX_STEPS.
    """
    need = stiffness(params=params, sweep_cap=sweep_cap) / STIFFNESS_PER_STEP
    if not need <= MAX_STEPS:  # also catches NaN
        return None
    return max(N_STEPS, 32 * int(np.ceil(need / 32.0)))


@dataclass(frozen=True)
class _Family:
    """Strokes affine in an unknown x: (m, d, x_peak) = base + slope·x, one column per problem."""

    base: np.ndarray  # (3, n)
    slope: np.ndarray  # (3, n)


class _Model:
    """The integrator in policy coordinates."""

    def __init__(self, params: ModelParams, profile: str, rule: str, n_steps: int) -> None:
        self.params, self.profile, self.rule, self.n_steps = params, profile, rule, n_steps

    def evaluate(self, m: np.ndarray, d: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ψ(1), dψ/dτ(1)) of the strokes; the clips only absorb rounding at the bracket ends."""
        p_r, p_l = peaks_from_rule(rule=self.rule, x=x)
        return final_state(
            params=self.params, profile=self.profile, n_steps=self.n_steps,
            sweep_right=np.maximum(m - d, 0.0), sweep_left=np.maximum(m + d, 0.0),
            peak_right=np.clip(p_r, 0.0, 1.0), peak_left=np.clip(p_l, 0.0, 1.0),
        )

    def solve(self, family: _Family, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Roots x of the end-of-stroke rate over brackets [lo, hi]; also whether each bracket held a root."""
        def rate(x: np.ndarray, *cols: np.ndarray) -> np.ndarray:
            b, s = np.array(cols[:3]), np.array(cols[3:])
            return self.evaluate(*(b + s * x))[1]

        if lo.size == 0:
            return lo, lo.astype(bool)
        res = elementwise.find_root(rate, (lo, hi), args=(*family.base, *family.slope), tolerances=_TOL)
        return res.x, res.status == 0


@dataclass(frozen=True)
class Curve:
    """One smooth piece of a policy path, parameter t increasing along the path.

    Splines of the mean sweep m [rad], differential sweep d [rad], rule parameter x, final roll ψ [rad] and
    final rate dψ/dτ over t (t = |d| on the line, t = m on the edge).
    """

    t: np.ndarray
    roll: np.ndarray
    splines: CubicSpline  # columns m, d, x, roll, rate

    def at(self, t: float) -> tuple[float, float, float, float, float]:
        """(m, d, x, ψ, dψ/dτ) at parameter t."""
        return tuple(float(v) for v in self.splines(t))

    def first_crossing(self, roll: float) -> float | None:
        """Smallest t at which the curve reaches ``roll``, or None."""
        diff = self.roll - roll
        # A node within 1e-12 rad counts as reaching it (d = 0 gives ψ = 0 only to rounding).
        hit = np.nonzero(np.abs(diff) <= 1e-12)[0]
        change = np.nonzero(diff[:-1] * diff[1:] < 0.0)[0]
        candidates = [self.t[i] for i in hit[:1]]
        if change.size:
            k = change[0]
            candidates.append(brentq(lambda t: float(self.splines(t)[3]) - roll, self.t[k], self.t[k + 1],
                                     xtol=1e-14, rtol=1e-14))
        return min(candidates) if candidates else None

    def extreme(self, sign: float) -> float:
        """Parameter t of the largest sign·ψ on the curve."""
        k = int(np.argmax(sign * self.roll))
        lo, hi = self.t[max(k - 1, 0)], self.t[min(k + 1, self.t.size - 1)]
        if lo == hi:
            return float(lo)
        res = minimize_scalar(lambda t: -sign * float(self.splines(t)[3]), bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-12})
        return float(res.x) if -res.fun >= sign * self.roll[k] else float(self.t[k])


def _lobatto(a: float, b: float, n: int) -> np.ndarray:
    return a + (b - a) * 0.5 * (1.0 - np.cos(np.pi * np.arange(n) / (n - 1)))


@dataclass(frozen=True)
class ReachTable:
    """The policy's paths for both signs of roll, for one model and one set of limits.

    Attributes
    ----------
    paths : dict
        ``{+1: [Curve, ...], -1: [...]}``, curves in policy order (line first, then edge segments by mean sweep).
        A side's list is empty when the limits leave no differential sweep on it (the sweep cap at the nominal mean
        sweep): its only stroke is the symmetric one, ψ = 0.
    rule : str
        Peak-time rule of the strokes.
    mean_sweep : float
        Nominal mean sweep m₀ of the line, rad (the symmetric stroke is Δφ_r = Δφ_L = m₀).
    n_steps : int
        RK4 steps per stroke the table was solved with.
    """

    paths: dict[int, list[Curve]]
    rule: str
    mean_sweep: float = float("nan")
    n_steps: int = N_STEPS

    def is_empty(self, sign: int) -> bool:
        """Whether the path of ``sign`` holds no stroke but the symmetric one (ψ = 0)."""
        return not self.paths[sign]

    def symmetric_stroke(self) -> tuple[float, float, float, float, float, float]:
        """(Δφ_r, Δφ_L, p_r, p_L, ψ, dψ/dτ) of the symmetric stroke at m₀: both wings alike, so ψ = 0 throughout."""
        p_r, p_l = peaks_from_rule(rule=self.rule, x=0.5)
        return self.mean_sweep, self.mean_sweep, float(p_r), float(p_l), 0.0, 0.0

    def stroke(self, sign: int, curve: int, t: float) -> tuple[float, float, float, float, float, float]:
        """(Δφ_r, Δφ_L, p_r, p_L, ψ, dψ/dτ) of the stroke at parameter t of a curve on the path of ``sign``."""
        m, d, x, roll, rate = self.paths[sign][curve].at(t)
        p_r, p_l = peaks_from_rule(rule=self.rule, x=x)
        return m - d, m + d, float(p_r), float(p_l), roll, rate

    def find(self, roll: float) -> tuple[int, int, float] | None:
        """(sign, curve, t) of the first stroke along the policy path that reaches ``roll``, or None.

        None also when the path is empty (even for ψ = 0: the caller flies the symmetric stroke then).
        """
        sign = 1 if roll >= 0.0 else -1
        for i, curve in enumerate(self.paths[sign]):
            t = curve.first_crossing(roll)
            if t is not None:
                return sign, i, t
        return None

    def extreme(self, sign: int) -> tuple[int, int, float] | None:
        """(sign, curve, t) of the stroke with the largest sign·ψ the policy reaches; None when the path is empty."""
        if self.is_empty(sign):
            return None
        best = max(range(len(self.paths[sign])), key=lambda i: float(np.max(sign * self.paths[sign][i].roll)))
        return sign, best, self.paths[sign][best].extreme(sign)


def build_reach(
    *, params: ModelParams, profile: str, rule: str, mean_sweep: float, sweep_cap: float, peak_lo: float,
    widen: bool, n_steps: int = N_STEPS,
) -> ReachTable | None:
    """Solve the policy's paths (see the module docstring); None when the peak-time bounds leave no stroke at all.

    Parameters
    ----------
    params : ModelParams
        C*, I*, U at the stroke duration in question.
    profile, rule : str
        Kinematic family and peak-time rule.
    mean_sweep : float
        Nominal mean sweep m₀ in rad, 0 < m₀ <= sweep_cap.
    sweep_cap : float
        Largest sweep S of either wing in rad.
    peak_lo : float
        Peak times are kept in [peak_lo, 1 − peak_lo].
    widen : bool
        Whether the path continues along the edge for m in [m₀, S].
    n_steps : int
        RK4 steps per stroke of the solves (:func:`steps_for` gives enough for the model's stiffness).

    Raises
    ------
    ReachError
        The paths could not be solved: a root was not bracketed, or the fixed-step solution is not finite (a model
        too stiff for ``n_steps``).
    """
    model = _Model(params, profile, rule, n_steps)
    # Every rule of zero_momentum keeps its fixed peak at 1/2 and puts x (or 1 − x) on the other wing.
    x_lo, x_hi = peak_lo, 1.0 - peak_lo
    if not x_lo < x_hi:
        return None
    cap = lambda m: np.minimum(m, sweep_cap - m)  # noqa: E731 - the sweep cap on |d| at mean m
    m_top = sweep_cap if widen and mean_sweep < sweep_cap else mean_sweep
    # The edge's sweep cap has a kink at m = S/2; it must be a segment joint, never inside a spline.
    scan = np.unique(np.r_[np.linspace(mean_sweep, m_top, N_SCAN if m_top > mean_sweep else 1),
                           [sweep_cap / 2] if mean_sweep < sweep_cap / 2 < m_top else []])
    sides = (1, -1)
    # Which bound (if any) the zero-momentum root has crossed by the time |d| reaches the cap, at each scanned m:
    # the rate at a bound flips sign from d = 0 to the cap exactly when the root left the range through it.
    ms = np.repeat(scan, 2)
    xs = np.tile([x_lo, x_hi], scan.size)
    at_zero = np.sign(model.evaluate(ms, 0 * ms, xs)[1])
    active: dict[int, np.ndarray] = {}
    for s in sides:
        at_cap = np.sign(model.evaluate(ms, s * cap(ms), xs)[1])
        flipped = (at_cap != at_zero).reshape(-1, 2)
        # 0: sweep cap active (root still inside); 1: x_lo bound; 2: x_hi bound.
        active[s] = np.where(flipped[:, 0], 1, np.where(flipped[:, 1], 2, 0))
    bounds = (None, x_lo, x_hi)

    # Phase 1: exact joints of the edge (where the active constraint changes) and the line's end at m₀.
    joint_fam, joint_lo, joint_hi, joint_meta = [], [], [], []
    for s in sides:
        a = active[s]
        if a[0] != 0:  # the line ends on a peak-time bound: solve d at m₀ with x at that bound
            joint_fam.append(([mean_sweep, 0.0, bounds[a[0]]], [0.0, s, 0.0]))
            joint_lo.append(0.0)
            joint_hi.append(float(cap(mean_sweep)))
            joint_meta.append((s, "line_end", a[0]))
        for k in range(scan.size - 1):
            if a[k] != a[k + 1]:
                b = a[k] or a[k + 1]
                m0, m1 = scan[k], scan[k + 1]
                # On the cap branch between two scan points |d| is affine in m: |d| = m or S − m.
                mid = 0.5 * (m0 + m1)
                slope = 1.0 if mid < sweep_cap / 2 else -1.0
                offset = 0.0 if slope > 0 else sweep_cap
                joint_fam.append(([0.0, s * offset, bounds[b]], [1.0, s * slope, 0.0]))
                joint_lo.append(m0)
                joint_hi.append(m1)
                joint_meta.append((s, "joint", b))
    fam = _Family(np.array([f[0] for f in joint_fam]).reshape(-1, 3).T, np.array([f[1] for f in joint_fam]).reshape(-1, 3).T)
    roots, ok = model.solve(fam, np.array(joint_lo), np.array(joint_hi))
    if not np.all(ok):
        raise ReachError("a constraint joint could not be bracketed (the assumed structure does not hold)")
    joints: dict[int, list[tuple[float, float, float]]] = {s: [] for s in sides}  # exact (m, d, x)
    line_end: dict[int, tuple[float, float, float]] = {}
    for (s, kind, _), (b0, s0), r in zip(joint_meta, joint_fam, roots):
        point = tuple((np.array(b0) + np.array(s0) * r).tolist())
        if kind == "joint":
            joints[s].append(point)
        else:
            line_end[s] = point

    # Phase 2: the nodes of every curve; each node fixes two of (m, d, x) and solves the third.
    nodes = []  # (side, curve index, t, m, known d or x, the unknown)
    curves_meta: dict[int, list[str]] = {s: [] for s in sides}
    for s in sides:
        a = active[s]
        end_d = abs(line_end[s][1]) if s in line_end else float(cap(mean_sweep))
        curves_meta[s].append("line")
        for t in _lobatto(0.0, end_d, N_NODES):
            nodes.append((s, 0, t, mean_sweep, s * t, "x"))
        if m_top > mean_sweep:
            cuts = [mean_sweep, *[j[0] for j in joints[s]], *([sweep_cap / 2] if mean_sweep < sweep_cap / 2 < m_top
                                                             else []), m_top]
            cuts = sorted(set(cuts))
            for m0, m1 in zip(cuts[:-1], cuts[1:]):
                mid = 0.5 * (m0 + m1)
                k = int(np.searchsorted(scan, mid)) - 1
                kind = a[k] if a[k] == a[k + 1] else (a[k] if abs(scan[k] - mid) < abs(scan[k + 1] - mid) else a[k + 1])
                curves_meta[s].append("edge")
                c = len(curves_meta[s]) - 1
                for t in _lobatto(m0, m1, N_NODES):
                    if kind == 0:
                        nodes.append((s, c, t, t, s * float(cap(t)), "x"))
                    else:
                        nodes.append((s, c, t, t, bounds[kind], "d"))
    base, slope, lo, hi = [], [], [], []
    for s, c, t, m, v, unknown in nodes:
        if unknown == "x":
            base.append([m, v, 0.0]); slope.append([0.0, 0.0, 1.0]); lo.append(x_lo); hi.append(x_hi)
        else:
            base.append([m, 0.0, v]); slope.append([0.0, float(s), 0.0]); lo.append(0.0); hi.append(float(cap(m)))
    base_a, slope_a = np.array(base).T, np.array(slope).T
    lo_a, hi_a = np.array(lo), np.array(hi)
    # A node at the very end of a constraint (a joint, or |d| = 0 at m = S) has its root on the bracket's end, where
    # rounding can spoil the sign test; such nodes take the exact value the joint solve gave.
    roots, ok = model.solve(_Family(base_a, slope_a), lo_a, hi_a)
    coords = base_a + slope_a * roots
    for i in np.nonzero(~ok)[0]:
        s, c, t, m, v, unknown = nodes[i]
        known = [j for j in joints[s] + ([line_end[s]] if s in line_end else []) if abs(j[0] - m) < 1e-9
                 and (unknown == "d" or abs(abs(j[1]) - abs(v)) < 1e-9)]
        if known:
            coords[:, i] = known[0]
        elif unknown == "d" and hi_a[i] == 0.0:
            coords[:, i] = (m, 0.0, v)
        else:
            raise ReachError(f"no zero-momentum stroke at mean sweep {m:.6g} rad")
    roll, rate = model.evaluate(*coords)
    if not (np.all(np.isfinite(coords)) and np.all(np.isfinite(roll)) and np.all(np.isfinite(rate))):
        raise ReachError(f"the fixed-step solution is not finite at {n_steps} steps (the model is too stiff)")
    paths: dict[int, list[Curve]] = {s: [] for s in sides}
    owner = np.array([(n[0], n[1]) for n in nodes])
    tt = np.array([n[2] for n in nodes])
    for s in sides:
        for c in range(len(curves_meta[s])):
            sel = (owner[:, 0] == s) & (owner[:, 1] == c)
            t_c, order = np.unique(tt[sel], return_index=True)
            if t_c.size < 2:
                continue
            values = np.vstack([coords[:, sel], roll[sel], rate[sel]])[:, order]
            paths[s].append(Curve(t=t_c, roll=values[3], splines=CubicSpline(t_c, values, axis=1)))
    return ReachTable(paths=paths, rule=rule, mean_sweep=float(mean_sweep), n_steps=int(n_steps))
