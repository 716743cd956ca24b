"""``rollflap identify`` (C*, I*, roll bias [, U] from recorded /roll_state) and ``rollflap params`` (CAD numbers ↔
C*, I*, U).

``identify`` reads MCAP files (a directory: every ``*.mcap`` in it) as ``ros2 bag record -s mcap`` or the package's
recorder writes them, one recording per file, and fits the model by output error
(:func:`rollflap_ros.model.identify.identify`; with ``--fit-friction`` the rig's bearing friction b, c too).
``params`` converts with :class:`rollflap_ros.model.params.PhysicalParams`: C* = ρ C_N0 c̄ s̄⁴ / (8 I_b),
I* = I_w / I_b, U = V∞ t_f / s̄.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from rollflap_ros.base import checks
from rollflap_ros.model.identify import IdentificationResult, RigRecording, identify
from rollflap_ros.model.kinematics import STROKE_DURATION_RANGE
from rollflap_ros.model.params import (BEARING_COULOMB_RANGE, BEARING_VISCOUS_RANGE, C_STAR_RANGE, I_STAR_RANGE,
                                       U_STAR_RANGE, ModelParams, PhysicalParams)
from rollflap_ros.files.mcap_bounds import open_mcap
from rollflap_ros.files.writing import check_output, write_file
from rollflap_ros.files.yaml_doc import dump_yaml
from rollflap_ros.recording import mcap_files, read_messages

__all__ = ["add_parser", "read_recordings", "run_identify", "run_params", "solve_physical", "write_params"]

ROLL_STATE_TYPE = "rollflap_ros/msg/RollState"

# The paper (Roll maneuverability of flapping flight winged systems), results section: "for systems with small C*
# (like flies with about C* < 0.1 [3]) the roll rotation is small and not practical to use this body roll generating
# strategy while for birds' and bats' scale C* > 0.5 [3] and this strategy is useful."
FLY_C_STAR, BIRD_BAT_C_STAR = 0.1, 0.5


def add_parser(subparsers: Any) -> None:
    """Register ``identify`` and ``params`` on an argparse sub-parser collection."""
    from rollflap_ros.cli import ranged

    p = subparsers.add_parser(
        "identify", help="fit C*, I* and the roll bias to recorded /roll_state (MCAP)",
        description="Fit C*, I*, a roll-encoder bias (and U with --fit-u) to recorded /roll_state by output error; "
                    "strokes are found in the data. Exit status 2 when the data cannot determine a parameter.")
    p.add_argument("paths", nargs="+", metavar="DIR_OR_MCAP", help="MCAP files, or directories of *.mcap files")
    p.add_argument("--topic", default="roll_state",
                   help="RollState topic: a full name (/rig_a/roll_state) or a last part (default roll_state)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--write-params", metavar="FILE.yaml",
                   help="write c_star, i_star, u_star, stroke_duration as a ROS 2 parameter file (--params-file); "
                        "an existing file only with --overwrite, a symbolic link never")
    p.add_argument("--overwrite", action="store_true", help="replace the --write-params file if it exists")
    speed = p.add_mutually_exclusive_group()
    speed.add_argument("--u-star", action=ranged(*U_STAR_RANGE), default=0.0,
                       help="forward-speed parameter U at --reference-duration, held fixed (default 0: no free stream)")
    speed.add_argument("--fit-u", action="store_true", help="fit U too (strokes of several wing speeds needed)")
    p.add_argument("--reference-duration", action=ranged(*STROKE_DURATION_RANGE, unit="s"), metavar="S",
                   help="stroke duration t_f [s] at which U is given or reported, and the parameter file's "
                        "stroke_duration (default: the strokes' median duration, to 1 ms)")
    p.add_argument("--i-star", action=ranged(*I_STAR_RANGE),
                   help="fix I* at this value instead of fitting it (symmetric strokes)")
    p.add_argument("--starts-centred", action="store_true",
                   help="each recording begins with the body at rest at the rig's zero (pins the bias on a rig "
                        "that never re-centres)")
    p.add_argument("--ignore-roll-rate", action="store_true",
                   help="do not use the recorded roll_rate (fit each stroke's initial rate)")
    p.add_argument("--fit-friction", action="store_true",
                   help="fit the bearing friction too (viscous b [1/s], Coulomb c [rad/s^2], the sim's "
                        "bearing_viscous/bearing_coulomb) from the body's coast after each stroke; --write-params "
                        "then writes them for the sim (slower: the coasts are fitted as well)")
    p.set_defaults(func=run_identify)

    q = subparsers.add_parser(
        "params", help="convert physical values (CAD) to C*, I*, U and back",
        description="C* = rho C_N0 c s^4 / (8 I_b), I* = I_w / I_b, U = V_inf t_f / s. Give the physical values for "
                    "C*, I*, U, or some of C*, I*, U with enough physical values for the rest. SI units; s is the "
                    "wing length from the roll axis to the tip (half the tip-to-tip span).")
    q.add_argument("--air-density", action=ranged(0.0, above=True, unit="kg/m^3"), metavar="RHO",
                   help="air density rho [kg/m^3]")
    q.add_argument("--mean-chord", action=ranged(0.0, above=True, unit="m"), metavar="C", help="mean wing chord c [m]")
    q.add_argument("--wing-length", action=ranged(0.0, above=True, unit="m"), metavar="S",
                   help="wing length s from the roll axis to the wing tip [m] (half the tip-to-tip span)")
    q.add_argument("--body-inertia", action=ranged(0.0, above=True, unit="kg m^2"), metavar="I_B",
                   help="body roll inertia I_b [kg m^2]")
    q.add_argument("--wing-inertia", action=ranged(0.0, unit="kg m^2"), metavar="I_W",
                   help="roll inertia of ONE wing I_w [kg m^2]")
    q.add_argument("--airspeed", action=ranged(0.0, unit="m/s"), metavar="V",
                   help="forward speed V_inf [m/s] (default 0 if U not given)")
    q.add_argument("--stroke-duration", action=ranged(*STROKE_DURATION_RANGE, unit="s"), metavar="T",
                   help="stroke duration t_f [s] (default 0.1)")
    q.add_argument("--c-n0", action=ranged(0.0, above=True), metavar="C_N0",
                   help="normal-force slope of C_N = C_N0 sin(alpha) (default 2, the paper's)")
    q.add_argument("--c-star", action=ranged(*C_STAR_RANGE), help="aerodynamic parameter C*")
    q.add_argument("--i-star", action=ranged(*I_STAR_RANGE), help="relative wing inertia I* (per wing)")
    q.add_argument("--u", "--u-star", dest="u_star", action=ranged(*U_STAR_RANGE),
                   help="forward-speed parameter U = V_inf t_f / s")
    q.add_argument("--json", action="store_true", help="print JSON instead of a table")
    q.set_defaults(func=run_params)


# ----------------------------------------------------------------------------------------------------- reading

def _mcap_files(paths: Iterable[str]) -> list[Path]:
    """Files as given, directories as their ``*.mcap`` (sorted); ValueError for a missing path."""
    try:
        return mcap_files(list(paths))
    except FileNotFoundError as error:
        raise ValueError(str(error)) from error


def _topics(path: Path) -> dict[str, str] | None:
    """Topic → schema name of the channels in one MCAP file (None: no readable summary, e.g. a cut-off file)."""
    from mcap.reader import make_reader

    with open_mcap(path=path) as stream:
        try:
            summary = make_reader(stream).get_summary()
        except Exception:  # noqa: BLE001 - any unreadable summary: read the file through instead
            return None
        if summary is None:
            return None
        return {c.topic: summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else ""
                for c in summary.channels.values()}


def _read_messages(path: Path, topics: Sequence[str] | None) -> Iterator[Any]:
    """Messages of ``topics`` (all if None) in one file, in log-time order, decoded from the file's own schemas (a file
    whose recorder was killed included). One file at a time: two runs that both start at t = 0 must not interleave."""
    yield from read_messages(path, topics=None if topics is None else list(topics))


def _match_topic(available: dict[str, str], topic: str, path: Path) -> str | None:
    if topic.startswith("/"):
        candidates = [t for t in available if t == topic]
    else:
        candidates = [t for t in available if t == "/" + topic or t.endswith("/" + topic)]
    if len(candidates) > 1:
        raise ValueError(f"{path}: several topics match {topic!r} ({', '.join(sorted(candidates))}); give the full "
                         "name with --topic")
    if not candidates:
        return None
    name = available[candidates[0]]
    if name and name != ROLL_STATE_TYPE:
        raise ValueError(f"{path}: topic {candidates[0]} carries {name}, not {ROLL_STATE_TYPE}")
    return candidates[0]


_SAMPLE_FIELDS = ("roll", "roll_rate", "wing_right", "wing_left")


def _sample_row(rec: Any, path: Path) -> tuple[int, float, float, float, float]:
    """(stamp [ns], roll, roll rate, right wing, left wing) of one RollState as the file's own schema decoded it.

    The header stamp when non-zero (the rig's own clock), else the log time. A schema that lacks a field, or gives
    it a type that is not a number, is refused with the field's name.
    """
    msg = rec.msg
    try:
        stamp = msg.header.stamp
        ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    except (AttributeError, TypeError, ValueError):
        raise ValueError(f"{path}: {rec.topic} messages have no header.stamp of sec and nanosec (the file's "
                         f"{ROLL_STATE_TYPE} schema is not this package's)") from None
    values = []
    for name in _SAMPLE_FIELDS:
        value = getattr(msg, name, None)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{path}: {rec.topic} messages have no number field {name!r} (the file's "
                             f"{ROLL_STATE_TYPE} schema is not this package's)")
        values.append(float(value))
    return (ns if ns != 0 else int(rec.log_time_ns), *values)


def read_recordings(*, paths: Sequence[str], topic: str = "roll_state") -> tuple[list[RigRecording], list[str]]:
    """One :class:`RigRecording` per MCAP file that has the RollState topic.

    Sample time: the message header stamp when non-zero (the rig's own clock, sim time in fast mode), else the log
    time; seconds from the file's first sample. Returns the recordings and the files they came from.
    """
    recordings, used = [], []
    files = _mcap_files(paths)
    for path in files:
        available = _topics(path)
        if available is None:  # no summary: take the topic names from the messages themselves
            messages = list(_read_messages(path, None))
            name = _match_topic({m.topic: getattr(m, "type_name", "") for m in messages}, topic, path)
            messages = [m for m in messages if m.topic == name]
        else:
            name = _match_topic(available, topic, path)
            messages = _read_messages(path, [name]) if name is not None else []
        if name is None:
            continue
        rows = [_sample_row(rec, path) for rec in messages]
        if not rows:
            continue
        t_ns = np.array([r[0] for r in rows], dtype=np.int64)
        values = np.array([r[1:] for r in rows], dtype=float)
        recordings.append(RigRecording(t=(t_ns - t_ns[0]) * 1e-9, roll=values[:, 0], roll_rate=values[:, 1],
                                       wing_right=values[:, 2], wing_left=values[:, 3]))
        used.append(str(path))
    if not recordings:
        raise ValueError(f"no {topic!r} messages ({ROLL_STATE_TYPE}) in {', '.join(map(str, files))}")
    return recordings, used


def stroke_timing(*, paths: Sequence[str], topic: str = "roll_state") -> tuple[int, int]:
    """(strokes recorded, strokes not ``timing_ok``) over the StrokeResults beside the RollState ``topic`` in the MCAP
    files: ``stroke_result`` in its namespace (a full name's sibling; for a last part, any topic ending in
    ``/stroke_result``, if only one does). A result without the field (recorded before it) counts as recorded, not as
    late; (0, 0) where none was recorded."""
    sibling = topic.rsplit("/", 1)[0] + "/stroke_result" if topic.startswith("/") else "/stroke_result"
    results = late = 0
    for path in _mcap_files(paths):
        available = _topics(path)
        if available is None:
            available = {m.topic: getattr(m, "type_name", "") for m in _read_messages(path, None)}
        names = [t for t in available if (t == sibling if topic.startswith("/") else t.endswith(sibling))]
        if len(names) != 1:
            continue
        for rec in _read_messages(path, names):
            results += 1
            late += getattr(rec.msg, "timing_ok", None) is False
    return results, late


# ----------------------------------------------------------------------------------------------------- identify

def _clipped(value: float, bounds: tuple[float, float]) -> float:
    return float(np.clip(value, *bounds))


def write_params(*, path: str, result: IdentificationResult, overwrite: bool = False) -> dict[str, float]:
    """Write a ROS 2 parameter file for every node (``/**``) with the identified model; returns the values.

    Every value is written as a float (rclpy refuses an integer for a double parameter), clipped into the nodes'
    ranges (C* in [0.001, 100], I* and U >= 0, stroke_duration in the package's stroke-duration range). A fitted
    bearing friction (``result.fitted`` names it) is written too, as the sim's ``bearing_viscous`` [1/s] and
    ``bearing_coulomb`` [rad/s²] (clipped into [0, 1000] and [0, 10000]): the file is for every node, and a node
    ignores the parameters it does not declare (launch_scripts/rollflap.yaml's own rule), so the planner, whose
    model has no friction, ignores them while the sim flies with them. Not fitted, they are not written: the fit
    assumed none, which says nothing of the rig, and must not overwrite a sim's own friction.

    The file is written through :func:`rollflap_ros.files.writing.write_file`: an existing file is replaced only
    with ``overwrite``, a symbolic link never (``FileRefused``, a ``ValueError``).
    """
    values = {
        "c_star": _clipped(result.c_star, C_STAR_RANGE),
        "i_star": _clipped(result.i_star, I_STAR_RANGE),
        "u_star": _clipped(result.u_star, U_STAR_RANGE),
        "stroke_duration": _clipped(result.reference_duration, STROKE_DURATION_RANGE),
    }
    ci = result.c_star_ci95
    header = (f"# rollflap identify: {result.n_strokes} strokes, {result.n_samples} samples, residual "
              f"{result.residual_rms_deg:.3f} deg\n# C* 95 % CI [{ci[0]:.4g}, {ci[1]:.4g}]"
              + (f", I* 95 % CI [{result.i_star_ci95[0]:.4g}, {result.i_star_ci95[1]:.4g}]"
                 if result.i_star_ci95 else ", I* fixed") + "\n")
    if "bearing_viscous" in result.fitted:
        values["bearing_viscous"] = _clipped(result.bearing_viscous, BEARING_VISCOUS_RANGE)
        values["bearing_coulomb"] = _clipped(result.bearing_coulomb, BEARING_COULOMB_RANGE)
        b_ci, c_ci = result.bearing_viscous_ci95, result.bearing_coulomb_ci95
        header += (f"# bearing friction (the sim's; the planner ignores it): b 95 % CI [{b_ci[0]:.4g}, "
                   f"{b_ci[1]:.4g}] 1/s, c 95 % CI [{c_ci[0]:.4g}, {c_ci[1]:.4g}] rad/s^2\n")
    write_file(path=path, data=header + dump_yaml({"/**": {"ros__parameters": values}}),
               overwrite=overwrite, what="--write-params")
    return values


def _table(record: dict[str, Any]) -> str:
    def fmt(value: Any) -> str:
        if isinstance(value, float):
            return f"{value:.6g}"
        if isinstance(value, list) and value and all(isinstance(v, float) for v in value):
            return "[" + ", ".join(f"{v:.6g}" for v in value) + "]"
        return "-" if value is None else str(value)

    keys = [k for k in record if k not in ("notes", "files")]
    width = max(map(len, keys))
    lines = [f"{k:<{width}}  {fmt(record[k])}" for k in keys]
    lines += [f"files{'':<{width - 5}}  {f}" for f in record.get("files", [])]
    lines += [f"note: {n}" for n in record.get("notes", [])]
    return "\n".join(lines)


def run_identify(args: argparse.Namespace) -> int:
    """Read, fit, print (and write the parameter file); exit status 0, or 2 on bad input or undetermined data."""
    if args.u_star and args.reference_duration is None:
        raise ValueError("--u-star needs --reference-duration (the stroke duration U is given at)")
    if args.write_params:  # before the fit: a refused output costs nothing
        check_output(path=args.write_params, overwrite=args.overwrite, what="--write-params")
    recordings, files = read_recordings(paths=args.paths, topic=args.topic)
    result = identify(recordings=recordings, u_star=args.u_star, reference_duration=args.reference_duration,
                      fit_u=args.fit_u, i_star=args.i_star, use_measured_rate=not args.ignore_roll_rate,
                      starts_centred=args.starts_centred, fit_friction=args.fit_friction)
    record = result.to_record()
    record["files"] = files
    record["topic"] = args.topic
    record["strokes_recorded"], record["strokes_not_timing_ok"] = stroke_timing(paths=args.paths, topic=args.topic)
    if record["strokes_not_timing_ok"]:
        record["notes"].append(
            f"{record['strokes_not_timing_ok']} of {record['strokes_recorded']} recorded strokes were not timing_ok "
            "(their setpoints went out late: the wings did not fly the planned stroke); they stay in the fit, which "
            "is made from the measured wings and roll, not from the plan")
    if args.reference_duration is None:
        record["notes"].append(f"stroke_duration {result.reference_duration:g} s is the strokes' median duration "
                               "(give --reference-duration to set it)")
    if args.write_params:
        record["params_file"] = args.write_params
        record["params"] = write_params(path=args.write_params, result=result, overwrite=args.overwrite)
    print(json.dumps(record, indent=2) if args.json else _table(record))
    return 0


# ----------------------------------------------------------------------------------------------------- params

_PHYSICAL = ("air_density", "mean_chord", "wing_length", "body_inertia", "wing_inertia", "airspeed",
             "stroke_duration", "c_n0")
_DIMENSIONLESS = ("c_star", "i_star", "u_star")


def _relations(v: dict[str, float | None]) -> list[tuple[tuple[str, ...], Any]]:
    """Each relation's variables and a solver: name of the one unknown → its value from the others."""

    def aero(name: str) -> float:  # 8 C* I_b = ρ C_N0 c̄ s̄⁴
        rho, cn, c, s, ib, cs = (v[k] for k in ("air_density", "c_n0", "mean_chord", "wing_length", "body_inertia",
                                                 "c_star"))
        return {"c_star": lambda: rho * cn * c * s**4 / (8.0 * ib),
                "body_inertia": lambda: rho * cn * c * s**4 / (8.0 * cs),
                "wing_length": lambda: (8.0 * cs * ib / (rho * cn * c)) ** 0.25,
                "mean_chord": lambda: 8.0 * cs * ib / (rho * cn * s**4),
                "air_density": lambda: 8.0 * cs * ib / (cn * c * s**4),
                "c_n0": lambda: 8.0 * cs * ib / (rho * c * s**4)}[name]()

    def inertia(name: str) -> float:  # I* I_b = I_w
        return {"i_star": lambda: v["wing_inertia"] / v["body_inertia"],
                "wing_inertia": lambda: v["i_star"] * v["body_inertia"],
                "body_inertia": lambda: v["wing_inertia"] / v["i_star"]}[name]()

    def speed(name: str) -> float:  # U s̄ = V∞ t_f
        return {"u_star": lambda: v["airspeed"] * v["stroke_duration"] / v["wing_length"],
                "airspeed": lambda: v["u_star"] * v["wing_length"] / v["stroke_duration"],
                "stroke_duration": lambda: v["u_star"] * v["wing_length"] / v["airspeed"],
                "wing_length": lambda: v["airspeed"] * v["stroke_duration"] / v["u_star"]}[name]()

    return [(("c_star", "body_inertia", "wing_length", "mean_chord", "air_density", "c_n0"), aero),
            (("i_star", "wing_inertia", "body_inertia"), inertia),
            (("u_star", "airspeed", "stroke_duration", "wing_length"), speed)]


def _propagate(values: dict[str, float | None]) -> dict[str, float | None]:
    v = dict(values)
    progress = True
    while progress:
        progress = False
        for names, solve in _relations(v):
            unknown = [n for n in names if v[n] is None]
            if len(unknown) == 1:
                try:
                    v[unknown[0]] = float(solve(unknown[0]))
                except ZeroDivisionError:
                    continue  # e.g. V∞ = 0 leaves t_f free in U s̄ = V∞ t_f
                progress = True
    return v


def solve_physical(*, given: dict[str, float | None]) -> tuple[PhysicalParams, ModelParams, list[str]]:
    """Complete the physical and dimensionless values from those given (SI units, see ``rollflap params -h``).

    Each of C* = ρ C_N0 c̄ s̄⁴/(8 I_b), I* = I_w/I_b, U = V∞ t_f/s̄ fixes one missing value. C_N0 is 2 (the paper's)
    unless given; defaults fill in what nothing else fixes: V∞ = 0 (no free stream) when U is not given, t_f =
    0.1 s (the nodes' default). The result is checked by :meth:`PhysicalParams.to_model` against every given
    dimensionless value.

    Returns
    -------
    physical, model, assumed
        The complete sets and the names of the defaults used.

    Raises
    ------
    ValueError
        A value is missing that nothing determines, a value is out of range, or the given values contradict each
        other.
    """
    values = {k: given.get(k) for k in _PHYSICAL + _DIMENSIONLESS}
    for name, value in values.items():
        if value is not None and not (math.isfinite(value) and value >= 0.0):
            checks.fail(name, "a finite number >= 0", value)
    assumed: list[str] = []
    if values["c_n0"] is None:  # a model constant, never solved for
        values["c_n0"] = 2.0
        assumed.append("c_n0")
    v = _propagate(values)
    for name, default in (("airspeed", 0.0 if values["u_star"] is None else None), ("stroke_duration", 0.1)):
        if v[name] is None and default is not None:
            v[name] = default
            assumed.append(name)
            v = _propagate(v)
    missing = [k for k in _PHYSICAL + _DIMENSIONLESS if v[k] is None]
    if missing:
        raise ValueError(f"cannot determine {', '.join(missing)} from the values given: give more of "
                         "--air-density, --mean-chord, --wing-length, --body-inertia, --wing-inertia, --airspeed, "
                         "--stroke-duration (or C*, I*, U)")
    physical = PhysicalParams(**{k: v[k] for k in _PHYSICAL})
    model = physical.to_model()
    for name in _DIMENSIONLESS:
        wanted, got = given.get(name), getattr(model, name)
        if wanted is not None and not math.isclose(wanted, got, rel_tol=1e-9, abs_tol=1e-12):
            raise ValueError(f"the values given contradict each other: they make {name} = {got:.6g}, not {wanted:g}")
    return physical, model, assumed


def _paper_regime(c_star: float) -> str:
    if c_star < FLY_C_STAR:
        return f"fly scale (the paper: C* < {FLY_C_STAR:g}; roll small, the strategy not practical)"
    if c_star > BIRD_BAT_C_STAR:
        return f"bird/bat scale (the paper: C* > {BIRD_BAT_C_STAR:g}; the strategy useful)"
    return f"between the paper's fly (C* < {FLY_C_STAR:g}) and bird/bat (C* > {BIRD_BAT_C_STAR:g}) scales"


def run_params(args: argparse.Namespace) -> int:
    """Print the complete physical and dimensionless sets; exit status 2 on missing or contradicting values, or on
    values whose C*, I*, U or t_f leave the model's ranges (C_STAR_RANGE, I_STAR_RANGE, U_STAR_RANGE,
    STROKE_DURATION_RANGE; the flags themselves are checked as they are parsed)."""
    ranges = (f"C* within [{C_STAR_RANGE[0]:g}, {C_STAR_RANGE[1]:g}], I* within [{I_STAR_RANGE[0]:g}, "
              f"{I_STAR_RANGE[1]:g}], U within [{U_STAR_RANGE[0]:g}, {U_STAR_RANGE[1]:g}] and t_f within "
              f"[{STROKE_DURATION_RANGE[0]:g}, {STROKE_DURATION_RANGE[1]:g}] s")
    given = {k: getattr(args, k) for k in _PHYSICAL + _DIMENSIONLESS}
    try:
        physical, model, assumed = solve_physical(given=given)
    except OverflowError:  # s**4 of a huge wing length, given or derived
        raise ValueError(f"the values given overflow a float; they must make {ranges}") from None
    except ValueError as error:
        if " must be " not in str(error):  # a value missing, or values contradicting each other
            raise
        # The flags are checked, so a value refused on the way is a derived one that overflowed to inf (or NaN) or
        # underflowed to 0 (checks' "<name> must be ..., got ...").
        raise ValueError(f"the values given make a value out of range ({error}); they must make {ranges}") from None
    checks.within("c_star (C* = rho C_N0 c s^4 / (8 I_b))", model.c_star, *C_STAR_RANGE)
    checks.within("i_star (I* = I_w / I_b)", model.i_star, *I_STAR_RANGE)
    checks.within("u_star (U = V_inf t_f / s)", model.u_star, *U_STAR_RANGE)
    checks.within("stroke_duration", physical.stroke_duration, *STROKE_DURATION_RANGE, unit="s")
    record = {**{k: getattr(physical, k) for k in _PHYSICAL}, "kappa": physical.kappa,
              "c_star": model.c_star, "i_star": model.i_star, "u_star": model.u_star,
              "assumed": assumed, "paper_scale": _paper_regime(model.c_star)}
    if args.json:
        print(json.dumps(record, indent=2))
    else:
        units = {"air_density": "kg/m^3", "mean_chord": "m", "wing_length": "m", "body_inertia": "kg m^2",
                 "wing_inertia": "kg m^2", "airspeed": "m/s", "stroke_duration": "s", "kappa": "kg m^2"}
        for key, value in record.items():
            text = f"{value:.6g} {units.get(key, '')}".rstrip() if isinstance(value, float) else (
                ", ".join(value) or "-" if isinstance(value, list) else str(value))
            print(f"{key:<16} {text}{'  (default)' if key in assumed else ''}")
    return 0
