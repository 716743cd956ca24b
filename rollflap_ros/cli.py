"""The ``rollflap`` command: ``simulate``, ``solve`` and ``map`` on the roll model; JSON for machines, tables for people.

Angles on the command line and in JSON are in degrees where the name ends in ``_deg``; peak times are fractions of
the stroke; rates are per unit τ = t/t_f. Other modules add subcommands: each module named in
:data:`SUBCOMMAND_MODULES` provides ``add_parser(subparsers)`` that registers a parser with ``func=run``,
``run(args) -> int | None``.
"""

from __future__ import annotations

import argparse
import importlib
import io
import json
import math
import sys
import time
from typing import Any, Sequence

import numpy as np

from .base import checks
from .files.writing import check_output, write_figure, write_file
from .model.dynamics import simulate
from .model.kinematics import MAX_SWEEP, PROFILES
from .model.maps import RollMap, feasible_boundary, roll_map
from .model.params import C_STAR_RANGE, I_STAR_RANGE, U_STAR_RANGE, ModelParams
from .model.zero_momentum import RULES, solve_peak_times

SUBCOMMAND_MODULES: tuple[str, ...] = ("rollflap_ros.cli_plan", "rollflap_ros.cli_emulate", "rollflap_ros.cli_command",
                                        "rollflap_ros.cli_record", "rollflap_ros.cli_identify",
                                        "rollflap_ros.cli_campaign", "rollflap_ros.cli_fly")


def ranged(low: float, high: float = math.inf, *, unit: str = "", above: bool = False, below: bool = False,
           zero: bool = False, integer: bool = False) -> type[argparse.Action]:
    """The argparse ``action=`` of every numeric flag: it stores the flag's number if it is finite and in [low, high].

    ``above``/``below`` leave out ``low``/``high``; ``high=math.inf`` sets no upper bound (the number must still be
    finite); ``zero`` accepts 0 as well (a flag whose 0 means "the default"); ``integer`` parses an int. With
    ``nargs`` every value is checked. Anything else (not a number, NaN, ±inf, out of the range) raises ValueError
    "<prog>: <flag> must be <range>, got <text>" (:func:`rollflap_ros.base.checks.fail`) out of ``parse_args``,
    which :func:`main` prints with exit status 2, before the subcommand runs (so before any ROS import).
    """
    def shown(bound: float) -> str:
        return str(bound) if isinstance(bound, int) else f"{bound:g}"

    if high == math.inf:
        interval = f"finite and {'>' if above else '>='} {shown(low)}"
    else:
        interval = f"within {'(' if above else '['}{shown(low)}, {shown(high)}{')' if below else ']'}"
    requirement = ("0 or " if zero else "") + ("an integer " if integer else "") + interval
    requirement += f" {unit}" if unit else ""

    def number(flag: str, text: str) -> float:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            value = math.nan
        inside = ((low < value if above else low <= value) and (value < high if below else value <= high)
                  and (integer or math.isfinite(value)))
        if not (inside or (zero and value == 0)):
            checks.fail(flag, requirement, text)
        return value

    class Ranged(argparse.Action):
        def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                     option_string: str | None = None) -> None:
            flag = f"{parser.prog}: {option_string or self.dest}"
            setattr(namespace, self.dest, [number(flag, v) for v in values] if isinstance(values, list)
                    else number(flag, values))

    return Ranged


def _add_model_arguments(parser: argparse.ArgumentParser, *, several: bool = False) -> None:
    nargs = "+" if several else None
    more = " (several values: one map each, overlaid)" if several else ""
    parser.add_argument("--c-star", action=ranged(*C_STAR_RANGE), nargs=nargs, default=[1.0] if several else 1.0,
                        help=f"aerodynamic parameter C* (default 1){more}")
    parser.add_argument("--i-star", action=ranged(*I_STAR_RANGE), nargs=nargs, default=[0.0] if several else 0.0,
                        help=f"relative wing inertia I* (default 0){more}")
    parser.add_argument("--u", action=ranged(*U_STAR_RANGE), nargs=nargs, default=[0.0] if several else 0.0,
                        help=f"forward-speed parameter U = V_inf t_f / s (default 0){more}")
    parser.add_argument("--profile", choices=PROFILES, default="triangular", help="down-stroke family")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _add_rule_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rule", choices=RULES, default="mirror", help="zero-momentum peak-time rule")
    parser.add_argument("--peak-min", action=ranged(0.0, 0.5, below=True), default=0.0,
                        help="peak times limited to [p, 1 - p] (default 0)")


def _params(args: argparse.Namespace) -> ModelParams:
    return ModelParams(c_star=args.c_star, i_star=args.i_star, u_star=args.u)


def _model_record(params: ModelParams) -> dict[str, float]:
    return {"c_star": params.c_star, "i_star": params.i_star, "u_star": params.u_star}


def _print(record: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(record, indent=2))
        return
    width = max(map(len, record))
    for key, value in record.items():
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {text}")


def _figure(nrows: int = 1, ncols: int = 1, **kwargs: Any):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, **kwargs)


def _save(fig: Any, path: str, *, overwrite: bool) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    try:
        write_figure(figure=fig, path=path, overwrite=overwrite, dpi=120, what="the plot")
    finally:
        plt.close(fig)


def _plot_trajectory(traj: Any, params: ModelParams, path: str, *, overwrite: bool) -> None:
    """The paper's Fig. 6: roll, roll rate and both wings against t/t_f."""
    fig, axes = _figure(3, 1, figsize=(6.0, 7.0), sharex=True)
    axes[0].plot(traj.tau, np.degrees(traj.roll), "k")
    axes[0].set_ylabel("roll ψ (deg)")
    axes[1].plot(traj.tau, np.degrees(traj.roll_rate), "k")
    axes[1].axhline(0.0, color="0.7", lw=0.8)
    axes[1].set_ylabel("roll rate dψ/dτ (deg per t_f)")
    axes[2].plot(traj.tau, np.degrees(traj.wing_right), label="right wing q_r")
    axes[2].plot(traj.tau, np.degrees(traj.wing_left), "--", label="left wing q_L")
    axes[2].set_ylabel("wing angle, down-stroke + (deg)")
    axes[2].set_xlabel("t / t_f")
    axes[2].legend()
    axes[0].set_title(f"{traj.profile}, C*={params.c_star:g}, I*={params.i_star:g}, U={params.u_star:g}")
    _save(fig, path, overwrite=overwrite)


def cmd_simulate(args: argparse.Namespace) -> int:
    """One down-stroke by the adaptive reference integrator."""
    if args.plot:
        check_output(path=args.plot, overwrite=args.overwrite, what="--plot")
    params = _params(args)
    traj = simulate(params=params, profile=args.profile, sweep_right=math.radians(args.sweep_right_deg),
                    sweep_left=math.radians(args.sweep_left_deg), peak_right=args.peak_right,
                    peak_left=args.peak_left)
    peak = int(np.argmax(np.abs(traj.roll)))
    record = {
        "profile": args.profile, **_model_record(params),
        "sweep_right_deg": args.sweep_right_deg, "sweep_left_deg": args.sweep_left_deg,
        "peak_right": args.peak_right, "peak_left": args.peak_left,
        "roll_final_rad": traj.roll_final, "roll_final_deg": math.degrees(traj.roll_final),
        "roll_rate_final": traj.roll_rate_final,
        "roll_peak_deg": math.degrees(float(traj.roll[peak])), "roll_peak_tau": float(traj.tau[peak]),
    }
    if args.plot:
        _plot_trajectory(traj, params, args.plot, overwrite=args.overwrite)
        record["plot"] = args.plot
    _print(record, args.json)
    return 0


def cmd_solve(args: argparse.Namespace) -> int:
    """Zero-momentum peak times for one sweep pair; exit status 1 when infeasible."""
    params = _params(args)
    sol = solve_peak_times(params=params, profile=args.profile, sweep_right=math.radians(args.sweep_right_deg),
                           sweep_left=math.radians(args.sweep_left_deg), rule=args.rule, peak_min=args.peak_min)
    feasible = bool(sol.feasible)

    def value(x: np.ndarray) -> float | None:
        return float(x) if feasible else None

    record = {
        "profile": args.profile, **_model_record(params), "rule": args.rule, "peak_min": args.peak_min,
        "sweep_right_deg": args.sweep_right_deg, "sweep_left_deg": args.sweep_left_deg,
        "feasible": feasible, "peak_right": value(sol.peak_right), "peak_left": value(sol.peak_left),
        "roll_final_rad": value(sol.roll_final),
        "roll_final_deg": math.degrees(float(sol.roll_final)) if feasible else None,
        "roll_rate_final": value(sol.roll_rate_final),
    }
    _print(record, args.json)
    return 0 if feasible else 1


def _varied(args: argparse.Namespace) -> tuple[str, list[ModelParams]]:
    """The one model flag given several values (or none) and the parameter sets it spans."""
    lists = {"c_star": args.c_star, "i_star": args.i_star, "u_star": args.u}
    several = [name for name, values in lists.items() if len(values) > 1]
    if len(several) > 1:
        raise ValueError(f"give several values for at most one of --c-star, --i-star, --u (got {several})")
    name = several[0] if several else ""
    base = {key: values[0] for key, values in lists.items()}
    values = lists[name] if name else [None]
    return name, [ModelParams(**{**base, **({name: v} if name else {})}) for v in values]


def _plot_map(rmap: RollMap, path: str, *, overwrite: bool) -> None:
    """The paper's Fig. 7: contours of ψ(1), grey where infeasible, the 45° line; Δφ_L across, Δφ_r up."""
    fig, ax = _figure(figsize=(6.0, 5.2))
    deg = np.degrees(rmap.sweeps)
    roll = np.degrees(rmap.roll)
    ax.contourf(deg, deg, (~rmap.feasible).astype(float), levels=[0.5, 1.5], colors=["0.75"])
    lim = np.nanmax(np.abs(roll)) if rmap.feasible.any() else 1.0
    levels = np.arange(-np.ceil(lim / 10) * 10, np.ceil(lim / 10) * 10 + 1, 10.0)
    cs = ax.contour(deg, deg, roll, levels=levels, cmap="coolwarm")
    ax.clabel(cs, fmt="%g°", fontsize=7)
    ax.plot([0, deg[-1]], [0, deg[-1]], "k--", lw=0.8, label="45° line")
    ax.set_xlabel("left sweep Δφ_L (deg)")
    ax.set_ylabel("right sweep Δφ_r (deg)")
    p = rmap.params
    ax.set_title(f"ψ(t_f) (deg): {rmap.profile}, {rmap.rule}, C*={p.c_star:g}, I*={p.i_star:g}, U={p.u_star:g}")
    ax.set_aspect("equal")
    _save(fig, path, overwrite=overwrite)


_LABELS = {"c_star": "C*", "i_star": "I*", "u_star": "U"}


def _plot_boundaries(maps: list[RollMap], name: str, path: str, *, overwrite: bool) -> None:
    """The paper's Figs. 8–10: the feasible-region boundaries of several maps overlaid."""
    fig, ax = _figure(figsize=(6.0, 5.2))
    for rmap in maps:
        edge = feasible_boundary(roll_map=rmap)
        deg = np.degrees(edge.sweeps)
        (line,) = ax.plot(deg, np.degrees(edge.right_min), label=f"{_LABELS[name]} = {getattr(rmap.params, name):g}")
        ax.plot(np.degrees(edge.left_min), deg, color=line.get_color())
    deg = np.degrees(maps[0].sweeps)
    ax.plot([0, deg[-1]], [0, deg[-1]], "k--", lw=0.8, label="45° line")
    ax.set_xlim(0, deg[-1])
    ax.set_ylim(0, deg[-1])
    ax.set_xlabel("left sweep Δφ_L (deg)")
    ax.set_ylabel("right sweep Δφ_r (deg)")
    p = maps[0].params
    fixed = ", ".join(f"{label}={getattr(p, key):g}" for key, label in _LABELS.items() if key != name)
    ax.set_title(f"feasible band (between the lines): {maps[0].profile}, {fixed}")
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    _save(fig, path, overwrite=overwrite)


def cmd_map(args: argparse.Namespace) -> int:
    """Feasibility maps over the sweep square; a plot, an npz file and a summary."""
    for flag, path in (("--out", args.out), ("--npz", args.npz)):
        if path:  # before the maps, which can take minutes
            check_output(path=path, overwrite=args.overwrite, what=flag)
    name, param_sets = _varied(args)
    maps, records = [], []
    for params in param_sets:
        start = time.perf_counter()
        rmap = roll_map(params=params, profile=args.profile, resolution=math.radians(args.resolution_deg),
                        max_sweep=math.radians(args.max_sweep_deg), rule=args.rule, peak_min=args.peak_min,
                        progress=True)
        elapsed = time.perf_counter() - start
        top, at_right, at_left = rmap.max_abs_roll()
        records.append({
            **_model_record(params), "max_abs_roll_deg": math.degrees(top),
            "max_at_sweep_right_deg": math.degrees(at_right), "max_at_sweep_left_deg": math.degrees(at_left),
            "feasible_fraction": float(rmap.feasible.mean()), "elapsed_s": elapsed,
        })
        maps.append(rmap)
    if args.out:
        if name:
            _plot_boundaries(maps, name, args.out, overwrite=args.overwrite)
        else:
            _plot_map(maps[0], args.out, overwrite=args.overwrite)
    if args.npz:
        arrays = io.BytesIO()
        np.savez_compressed(
            arrays, sweeps_rad=maps[0].sweeps, roll_rad=np.stack([m.roll for m in maps]),
            feasible=np.stack([m.feasible for m in maps]), peak_right=np.stack([m.peak_right for m in maps]),
            peak_left=np.stack([m.peak_left for m in maps]),
            **{key: np.array([getattr(m.params, key) for m in maps]) for key in ("c_star", "i_star", "u_star")},
        )
        write_file(path=args.npz, data=arrays.getvalue(), overwrite=args.overwrite, what="--npz")
    summary = {"profile": args.profile, "rule": args.rule, "peak_min": args.peak_min,
               "resolution_deg": args.resolution_deg, "max_sweep_deg": args.max_sweep_deg,
               "varied": name or None, "out": args.out, "npz": args.npz, "maps": records}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        keys = list(records[0])
        print("  ".join(f"{k:>12.12}" for k in keys))
        for rec in records:
            print("  ".join(f"{rec[k]:12.5g}" for k in keys))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``rollflap`` parser: the built-in subcommands and those of :data:`SUBCOMMAND_MODULES`."""
    parser = argparse.ArgumentParser(prog="rollflap", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sweep = ranged(0.0, math.degrees(MAX_SWEEP), unit="deg")

    p = sub.add_parser("simulate", help="one down-stroke (the paper's Fig. 6)", description=cmd_simulate.__doc__)
    _add_model_arguments(p)
    p.add_argument("--sweep-right-deg", action=sweep, required=True, help="right-wing sweep in deg")
    p.add_argument("--sweep-left-deg", action=sweep, required=True, help="left-wing sweep in deg")
    p.add_argument("--peak-right", action=ranged(0.0, 1.0), required=True,
                   help="right peak time, fraction of the stroke")
    p.add_argument("--peak-left", action=ranged(0.0, 1.0), required=True, help="left peak time, fraction of the stroke")
    p.add_argument("--plot", metavar="FILE.png", help="write the Fig. 6 plot")
    p.add_argument("--overwrite", action="store_true", help="replace the --plot file if it exists")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("solve", help="zero-momentum peak times for a sweep pair", description=cmd_solve.__doc__)
    _add_model_arguments(p)
    _add_rule_arguments(p)
    p.add_argument("--sweep-right-deg", action=sweep, required=True, help="right-wing sweep in deg")
    p.add_argument("--sweep-left-deg", action=sweep, required=True, help="left-wing sweep in deg")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("map", help="feasibility map (Figs. 7-10)", description=cmd_map.__doc__)
    _add_model_arguments(p, several=True)
    _add_rule_arguments(p)
    # 0.1 deg is already 1.3 million sweep pairs (minutes); finer is a typo, not a map.
    p.add_argument("--resolution-deg", action=ranged(0.1, math.degrees(MAX_SWEEP), unit="deg"), required=True,
                   help="grid spacing in deg")
    p.add_argument("--max-sweep-deg", action=ranged(0.0, math.degrees(MAX_SWEEP), above=True, unit="deg"),
                   default=160.0, help="largest sweep in deg (default 160)")
    p.add_argument("--out", metavar="FILE.png", help="write the map (or the boundary overlay)")
    p.add_argument("--npz", metavar="FILE.npz", help="write the arrays (rad) to an npz file")
    p.add_argument("--overwrite", action="store_true", help="replace the --out and --npz files if they exist")
    p.set_defaults(func=cmd_map)

    for module in SUBCOMMAND_MODULES:
        importlib.import_module(module).add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``rollflap``; returns the exit status (2 for bad input, with the reason on stderr)."""
    try:
        args = build_parser().parse_args(argv)
    except ValueError as exc:  # a numeric flag out of its range (ranged); usage errors exit in argparse itself
        print(exc, file=sys.stderr)
        return 2
    try:
        status = args.func(args)
    except ValueError as exc:
        print(f"rollflap {args.command}: {exc}", file=sys.stderr)
        return 2
    return 0 if status is None else int(status)
