"""Identification speed: 100 strokes at 500 Hz, ``identify`` against a straightforward per-sample fit, same run.

The data come from the independent truth of tests/model/test_identify.py (the paper's eq. 6 in its ψ̈ form, solve_ivp,
hidden C* = 1.6, I* = 0.12, roll bias 0.7 deg), re-centred trials, with a 4096-counts-per-turn roll encoder, 0.03 deg
roll noise, wing feedback quantised and with 0.05 deg noise. Generating them is not timed.

- ``identify``: the package's fit (stroke finding, smoothing, vectorised RK4 over all strokes, least_squares,
  intervals, the systematic allowance refit); the median of ``--repeats`` runs. Goal <= 2 s (issue 10).
- baseline: the same strokes and smoothed wing rates, but the textbook way: per stroke ``solve_ivp`` (RK45,
  rtol 1e-7) of the same momentum form, the wing rates interpolated per right-hand-side call, all strokes in a Python
  loop, ``least_squares`` with its own finite-difference Jacobian over (C*, I*, bias, the free offsets).

``python bench/bench_identify.py [--strokes 100] [--repeats 3] [--baseline-strokes N]``: the baseline on the first N
strokes (default 10, 0 for all), its time scaled by strokes/N (its cost is linear in the strokes: 15-50 min for 100).
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy import optimize
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "model"))

from rollflap_ros.model import identify as idm  # noqa: E402
from test_identify import TRUE_BIAS, TRUE_C, TRUE_I, measured, paper_flight, random_moves  # noqa: E402

GOAL_S = 2.0


def baseline_fit(rec: idm.RigRecording, windows: tuple[idm.StrokeWindow, ...]) -> tuple[np.ndarray, float, int]:
    """Per-stroke solve_ivp inside least_squares; returns (C*, I*, bias), the wall time and the stroke solves."""
    batch = idm._build_batch([rec], windows)
    k_count = len(windows)
    strokes = []
    for k, w in enumerate(windows):
        n = batch.n_valid[k]
        t = batch.t[k, :n]
        strokes.append((t, batch.roll[k, :n], batch.rate_r.T[k, :n], batch.rate_l.T[k, :n], w.recentred,
                        batch.diff_start[k], batch.rate0[k]))
    free = [k for k in range(k_count) if not windows[k].recentred]
    solves = [0]

    def model(c: float, i: float, stroke: tuple) -> np.ndarray:
        t, _, rr, rl, recentred, diff0, rate0 = stroke
        den = 1.0 + 2.0 * i

        def rhs(tt: float, y: np.ndarray) -> list[float]:
            qr, ql = np.interp(tt, t, rr), np.interp(tt, t, rl)
            v = (y[1] - i * (qr - ql)) / den
            wr, wl = v + qr, v - ql
            return [v, -c * (wr * abs(wr) + wl * abs(wl))]

        rate = 0.0 if recentred or not math.isfinite(rate0) else rate0
        y0 = [-i / den * diff0, 0.0 if recentred else den * rate]
        solves[0] += 1
        return solve_ivp(rhs, (t[0], t[-1]), y0, t_eval=t, method="RK45", rtol=1e-7, atol=1e-9).y[0]

    def residuals(x: np.ndarray) -> np.ndarray:
        c, i, bias = x[:3]
        out = []
        for k, stroke in enumerate(strokes):
            offset = bias if stroke[4] else x[3 + free.index(k)]
            out.append(stroke[1] - offset - model(c, i, stroke))
        return np.concatenate(out)

    start = time.perf_counter()
    x0 = np.concatenate([[1.0, 0.1, 0.0], np.zeros(len(free))])
    # A finite-difference step well above the integrator's tolerance (the default ~1e-8 only sees its noise).
    solution = optimize.least_squares(residuals, x0, method="trf", x_scale="jac", diff_step=1e-4)
    return solution.x[:3], time.perf_counter() - start, solves[0]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--strokes", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--baseline-strokes", type=int, default=10,
                        help="strokes for the baseline, its time scaled to all (default 10; 0: all)")
    args = parser.parse_args()

    print(f"generating {args.strokes} strokes at 500 Hz with the eq.-6 truth (not timed) ...", flush=True)
    truth = paper_flight(random_moves(args.strokes, seed=21), c_star=TRUE_C, i_star=TRUE_I)
    rec = measured(truth, seed=22)

    times, result = [], None
    for _ in range(args.repeats):
        start = time.perf_counter()
        result = idm.identify(recordings=[rec])
        times.append(time.perf_counter() - start)
    fit_s = statistics.median(times)

    n_base = min(args.baseline_strokes or result.n_strokes, result.n_strokes)
    windows = result.strokes[:n_base]
    (c_b, i_b, bias_b), base_s, solves = baseline_fit(rec, windows)
    base_full_s = base_s * result.n_strokes / len(windows)

    def row(name: str, seconds: float, c: float, i: float, bias: float) -> str:
        return (f"{name:<28} {seconds:9.3f} s   C* {c:.5f} ({100 * (c / TRUE_C - 1):+.3f} %)   I* {i:.5f} "
                f"({i - TRUE_I:+.5f})   bias {math.degrees(bias):.4f} deg ({math.degrees(bias - TRUE_BIAS):+.4f})")

    print(f"\n{result.n_strokes} strokes, {result.n_samples} samples at 500 Hz; hidden C* = {TRUE_C}, I* = {TRUE_I}, "
          f"bias = {math.degrees(TRUE_BIAS):.2f} deg")
    print(row(f"identify (median of {args.repeats})", fit_s, result.c_star, result.i_star, result.roll_bias))
    print(f"{'':<28}   runs {', '.join(f'{t:.3f}' for t in times)} s; {result.n_evaluations} model runs; "
          f"C* 95 % CI [{result.c_star_ci95[0]:.4f}, {result.c_star_ci95[1]:.4f}], "
          f"I* [{result.i_star_ci95[0]:.4f}, {result.i_star_ci95[1]:.4f}]; residual {result.residual_rms_deg:.4f} deg")
    label = "baseline per-stroke solve_ivp" + ("" if len(windows) == result.n_strokes else f" ({len(windows)})")
    print(row(label, base_s, c_b, i_b, bias_b))
    if len(windows) != result.n_strokes:
        print(f"{'':<28}   scaled to {result.n_strokes} strokes: {base_full_s:.1f} s")
    print(f"{'':<28}   {solves} stroke integrations")
    print(f"\nratio baseline / identify: {base_full_s / fit_s:.0f}x; goal identify <= {GOAL_S:g} s: "
          f"{'met' if fit_s <= GOAL_S else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
