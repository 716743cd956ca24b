"""Campaigns of trials on a roll rig, the pure part: the plan, its trials, their records, resume, the report figure.

``rollflap campaign`` (:mod:`rollflap_ros.cli_campaign`, the ROS shell) flies what this module describes; nothing
here imports rclpy or talks to a rig, so all of it is testable without DDS.

The plan (YAML, one mapping; every key optional but at least one trial needed):

========================  ==========================================================================================
key                       meaning [unit] (default)
========================  ==========================================================================================
``roll_deg``              roll requests sent to the planner as RollCommands [deg], + is a right bank; each in
                          [-180, 180] (``[]``)
``strokes``               open-loop strokes built by the model and published as DownstrokeProfiles, each a mapping
                          ``{sweep_right_deg, sweep_left_deg, peak_right, peak_left}``: sweeps [deg] in [0, 180],
                          peak-speed times [fraction of the stroke] in [0, 1] (``[]``)
``repeats``               how many times the whole list (every roll, then every stroke) is flown, 1 … 10000 (1)
``stroke_duration``       down-stroke duration t_f of every trial [s], within [0.005, 10] (0.1)
``rest``                  rest before each trial and after the last, in the rig's own time (the stamps of its
                          roll_state: sim time in fast mode) [s], in [0, 3600] (0.5)
``profile``               wing kinematics family of the open-loop strokes, ``triangular`` or ``smooth``
                          (``triangular``; roll trials use the planner's)
``model``                 ``{c_star, i_star, u_star}`` the open-loop strokes' predictions use (C* in [0.001, 100],
                          I* in [0, 10], U in [0, 50] at ``stroke_duration``); default: the running planner's
                          parameters, or C* = 1, I* = 0, U = 0 without a planner
========================  ==========================================================================================

Trials, in order: for each repeat r = 0 … repeats − 1, every ``roll_deg`` entry i (id ``roll{i:02d}.r{r}``), then
every ``strokes`` entry j (id ``stroke{j:02d}.r{r}``). The ids depend on the plan only, so a resumed campaign knows
which trials are done. A plan's *fingerprint* is the SHA-256 of its normalised form (every default filled in):
the same plan written differently (key order, ``10`` or ``10.0``, defaults given or not) has the same fingerprint.

Angles are radians in the code and degrees only in names ending ``_deg``; rates are rad/s; times s.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import re
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from rollflap_ros.files.errors import FileRefused, shown
from rollflap_ros.files.reading import read_text
from rollflap_ros.files.writing import write_figure, write_file
from rollflap_ros.files.yaml_doc import dump_yaml, load_yaml
from rollflap_ros.model.dynamics import final_state
from rollflap_ros.model.plan import RollPlan
from rollflap_ros.model.kinematics import PROFILES
from rollflap_ros.model.params import C_STAR_RANGE, I_STAR_RANGE, U_STAR_RANGE, ModelParams
from rollflap_ros.model.kinematics import MAX_SWEEP, STROKE_DURATION_RANGE

__all__ = [
    "CSV_FIELDS", "DEFAULTS", "FolderState", "MAX_CSV_TEXT", "MAX_PLAN_BYTES", "MAX_PLAN_FILE_BYTES", "MAX_TRIALS",
    "MAX_TRIALS_BYTES", "check_folder", "csv_row", "NOT_PLANNED", "OpenLoopStroke", "PLAN_FILE", "Plan",
    "PlanError", "REPORT_FILE", "STATUSES", "TIMEOUT", "TRIALS_FILE", "Trial", "TrialRecord", "folder_state",
    "load_plan", "open_loop_plan", "parse_plan", "pending_trials", "read_trials_csv", "recording_name",
    "report_figure", "summary_record", "trials_of", "write_plan_file", "write_trials_csv",
]

# What a campaign folder holds.
PLAN_FILE = "plan.yaml"        # the plan as run (normalised), its fingerprint, and per run the nodes' parameters
TRIALS_FILE = "trials.csv"     # a row per trial (TrialRecord)
REPORT_FILE = "report.png"     # report_figure

# Defaults of the optional plan keys.
DEFAULTS: dict[str, Any] = {"roll_deg": [], "strokes": [], "repeats": 1, "stroke_duration": 0.1, "rest": 0.5,
                            "profile": "triangular", "model": None}
STROKE_KEYS = ("sweep_right_deg", "sweep_left_deg", "peak_right", "peak_left")
MODEL_RANGES = {"c_star": C_STAR_RANGE, "i_star": I_STAR_RANGE, "u_star": U_STAR_RANGE}  # the nodes' ranges
MAX_ROLL_DEG = 180.0
MAX_SWEEP_DEG = math.degrees(MAX_SWEEP)
MAX_REPEATS = 10_000
MAX_REST = 3600.0
# Most trials in one plan: a campaign of 100000 strokes is days of rig time; more is a typo (repeats: 1e9).
MAX_TRIALS = 100_000
# The largest files read [bytes]: a plan of MAX_TRIALS rolls takes about 0.7 MiB; a folder's plan.yaml adds every
# node's parameters per run (about 5 KiB a run); a trials.csv row is about 0.4 KiB.
MAX_PLAN_BYTES = 2 << 20
MAX_PLAN_FILE_BYTES = 16 << 20
MAX_TRIALS_BYTES = 128 << 20
# The longest text cell of trials.csv [characters]: ids and statuses are short, a refusal's reason a sentence.
MAX_CSV_TEXT = 4096

# Trial statuses: the rig's (StrokeResult.status) and the campaign's own for trials the rig never answered.
FLOWN, INTERRUPTED, REFUSED, SUPERSEDED = "flown", "interrupted", "refused", "superseded"
TIMEOUT = "timeout"          # no StrokeResult (or no planner answer) within the timeout
NOT_PLANNED = "not_planned"  # the planner's answer carries no stroke (an invalid request): nothing to fly
STATUSES = (FLOWN, INTERRUPTED, REFUSED, SUPERSEDED, TIMEOUT, NOT_PLANNED)


class PlanError(FileRefused):
    """A plan, or a campaign folder, that cannot be flown; the message names the file or the key, what it must be
    and what it got (a short value, or its type and size: never a whole structure from the file)."""


# ------------------------------------------------------------------------------------------------------ the plan

@dataclass(frozen=True)
class OpenLoopStroke:
    """One open-loop stroke of the plan: sweeps [deg] and peak-speed times [fraction of the stroke]."""

    sweep_right_deg: float
    sweep_left_deg: float
    peak_right: float
    peak_left: float


@dataclass(frozen=True)
class Plan:
    """A validated campaign plan (see the module docstring for the keys, units and defaults).

    Attributes
    ----------
    roll_deg : tuple of float
        Roll requests [deg].
    strokes : tuple of OpenLoopStroke
        Open-loop strokes.
    repeats : int
        Passes over both lists.
    stroke_duration : float
        t_f of every trial [s].
    rest : float
        Rest before each trial (and after the last) in rig time [s].
    profile : str
        Kinematics family of the open-loop strokes.
    model : dict or None
        ``{"c_star", "i_star", "u_star"}`` for the open-loop predictions, or None (the planner's).
    """

    roll_deg: tuple[float, ...] = ()
    strokes: tuple[OpenLoopStroke, ...] = ()
    repeats: int = 1
    stroke_duration: float = 0.1
    rest: float = 0.5
    profile: str = "triangular"
    model: Mapping[str, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        """The normalised plan: every key, floats as floats, in the documented order (what ``plan.yaml`` holds)."""
        return {"roll_deg": [float(v) for v in self.roll_deg], "strokes": [asdict(s) for s in self.strokes],
                "repeats": int(self.repeats), "stroke_duration": float(self.stroke_duration),
                "rest": float(self.rest), "profile": self.profile,
                "model": None if self.model is None else {k: float(self.model[k]) for k in MODEL_RANGES}}

    @property
    def fingerprint(self) -> str:
        """SHA-256 (hex) of the normalised plan: equal for plans that fly the same trials with the same settings."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    @property
    def n_trials(self) -> int:
        """Trials in the plan: (rolls + strokes) × repeats."""
        return (len(self.roll_deg) + len(self.strokes)) * self.repeats


def _key(key: Any) -> str:
    """A key of the plan as a message names it: a short name as it is, anything else by :func:`shown`."""
    return key if isinstance(key, str) and len(key) <= 40 and key.isprintable() else shown(key)


def _few(names: Sequence[str], most: int = 5) -> str:
    """At most ``most`` names, and how many more."""
    more = len(names) - most
    return ", ".join(names[:most]) + (f" and {more} more" if more > 0 else "")


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PlanError(f"{where} must be a number, got {shown(value)} ({type(value).__name__})")
    value = float(value)
    if not math.isfinite(value):
        raise PlanError(f"{where} must be a finite number, got {shown(value)}")
    return value


def _in_range(value: Any, where: str, low: float, high: float, unit: str = "") -> float:
    number = _number(value, where)
    if not low <= number <= high:
        raise PlanError(f"{where} must be within [{low:g}, {high:g}]{unit}, got {number:g}")
    return number


def _list(value: Any, where: str, *, most: int) -> list:
    if value is None:
        return []
    if not isinstance(value, list):
        raise PlanError(f"{where} must be a list, got {shown(value)} ({type(value).__name__})")
    if len(value) > most:
        raise PlanError(f"{where} has {len(value)} entries; at most {most}")
    return value


def _stroke(value: Any, where: str) -> OpenLoopStroke:
    if not isinstance(value, dict):
        raise PlanError(f"{where} must be a mapping with keys {', '.join(STROKE_KEYS)}, got {shown(value)}")
    missing = [k for k in STROKE_KEYS if k not in value]
    unknown = sorted(_key(k) for k in value if k not in STROKE_KEYS)
    if unknown:
        raise PlanError(f"{where}: unknown key(s) {_few(unknown)} (a stroke has {', '.join(STROKE_KEYS)})")
    if missing:
        raise PlanError(f"{where}: missing key(s) {', '.join(missing)}")
    return OpenLoopStroke(
        sweep_right_deg=_in_range(value["sweep_right_deg"], f"{where}.sweep_right_deg", 0.0, MAX_SWEEP_DEG, " deg"),
        sweep_left_deg=_in_range(value["sweep_left_deg"], f"{where}.sweep_left_deg", 0.0, MAX_SWEEP_DEG, " deg"),
        peak_right=_in_range(value["peak_right"], f"{where}.peak_right", 0.0, 1.0),
        peak_left=_in_range(value["peak_left"], f"{where}.peak_left", 0.0, 1.0))


def parse_plan(*, data: Any, source: str = "plan") -> Plan:
    """Validate a plan given as parsed YAML (a mapping) and return it with its defaults filled in.

    Parameters
    ----------
    data : Any
        The parsed document (:func:`rollflap_ros.files.yaml_doc.load_yaml` of the plan file).
    source : str
        What to call the plan in error messages (its file name).

    Returns
    -------
    Plan

    Raises
    ------
    PlanError
        The plan is empty, not a mapping, has an unknown key, or a value is of the wrong type, not finite
        (NaN, inf), out of its range or too long; the message names the key (``strokes[2].peak_left``).
    """
    if data is None:
        raise PlanError(f"{source} is empty: give at least roll_deg or strokes")
    if not isinstance(data, dict):
        raise PlanError(f"{source} must be a mapping of plan keys ({', '.join(DEFAULTS)}), got "
                        f"{type(data).__name__}")
    unknown = sorted(_key(k) for k in data if k not in DEFAULTS)
    if unknown:
        raise PlanError(f"{source}: unknown key(s) {_few(unknown)}; the keys are {', '.join(DEFAULTS)}")
    rolls = tuple(_in_range(v, f"roll_deg[{i}]", -MAX_ROLL_DEG, MAX_ROLL_DEG, " deg")
                  for i, v in enumerate(_list(data.get("roll_deg"), "roll_deg", most=MAX_TRIALS)))
    strokes = tuple(_stroke(v, f"strokes[{i}]")
                    for i, v in enumerate(_list(data.get("strokes"), "strokes", most=MAX_TRIALS)))
    repeats = data.get("repeats", DEFAULTS["repeats"])
    if isinstance(repeats, float) and repeats.is_integer() and math.isfinite(repeats):
        repeats = int(repeats)
    if isinstance(repeats, bool) or not isinstance(repeats, int):
        raise PlanError(f"repeats must be a whole number, got {shown(repeats)}")
    if not 1 <= repeats <= MAX_REPEATS:
        raise PlanError(f"repeats must be within [1, {MAX_REPEATS}], got {repeats}")
    shortest, longest = STROKE_DURATION_RANGE
    duration = _in_range(data.get("stroke_duration", DEFAULTS["stroke_duration"]), "stroke_duration", shortest,
                         longest, " s")
    rest = _in_range(data.get("rest", DEFAULTS["rest"]), "rest", 0.0, MAX_REST, " s")
    profile = data.get("profile", DEFAULTS["profile"])
    if profile not in PROFILES:
        raise PlanError(f"profile must be one of {', '.join(PROFILES)}, got {shown(profile)}")
    model = data.get("model")
    if model is not None:
        if not isinstance(model, dict):
            raise PlanError(f"model must be a mapping with c_star, i_star, u_star, got {shown(model)}")
        unknown = sorted(_key(k) for k in model if k not in MODEL_RANGES)
        if unknown:
            raise PlanError(f"model: unknown key(s) {_few(unknown)} (the keys are c_star, i_star, u_star)")
        defaults = {"c_star": 1.0, "i_star": 0.0, "u_star": 0.0}
        model = {k: _in_range(model.get(k, defaults[k]), f"model.{k}", *MODEL_RANGES[k]) for k in MODEL_RANGES}
    if not rolls and not strokes:
        raise PlanError(f"{source} has no trial: give roll_deg or strokes (or both)")
    plan = Plan(roll_deg=rolls, strokes=strokes, repeats=repeats, stroke_duration=duration, rest=rest,
                profile=profile, model=model)
    if plan.n_trials > MAX_TRIALS:
        raise PlanError(f"{source} has {plan.n_trials} trials ((rolls + strokes) x repeats); at most {MAX_TRIALS}")
    return plan


def load_plan(*, path: str | os.PathLike[str]) -> Plan:
    """Read and validate a plan file (YAML).

    The file must be a regular file of at most :data:`MAX_PLAN_BYTES`, and is read by
    :func:`rollflap_ros.files.yaml_doc.load_yaml`: no aliases, no key given twice, at most 32 levels deep.

    Raises
    ------
    PlanError
        The file cannot be read, is not a regular file or too large, is not strict YAML (the message gives the line
        and column), or :func:`parse_plan` refuses it.
    """
    data = _yaml_file(path=path, max_bytes=MAX_PLAN_BYTES, what="the plan")
    try:
        return parse_plan(data=data, source=str(path))
    except PlanError as error:
        if str(error).startswith(str(path)):
            raise
        raise PlanError(f"{path}: {error}") from None


def _yaml_file(*, path: str | os.PathLike[str], max_bytes: int, what: str) -> Any:
    """A YAML file read strictly; every refusal a :class:`PlanError`."""
    try:
        return load_yaml(text=read_text(path=path, max_bytes=max_bytes, what=what), source=str(path))
    except PlanError:
        raise
    except FileRefused as error:
        raise PlanError(str(error)) from None


# ---------------------------------------------------------------------------------------------------- the trials

@dataclass(frozen=True)
class Trial:
    """One stroke of the campaign.

    Attributes
    ----------
    trial_id : str
        ``roll{i:02d}.r{repeat}`` or ``stroke{j:02d}.r{repeat}``: from the plan only.
    index : int
        Position in the campaign (0-based).
    kind : str
        ``roll`` (a RollCommand through the planner) or ``open_loop`` (a DownstrokeProfile built here).
    repeat : int
        Which pass over the lists (0-based).
    entry : int
        Index in ``roll_deg`` or ``strokes``.
    requested_roll : float
        The roll request [rad] (NaN for an open-loop stroke).
    requested_roll_deg : float
        The same as the plan gives it [deg] (NaN for an open-loop stroke).
    stroke : OpenLoopStroke or None
        The open-loop stroke (None for a roll trial).
    stroke_duration : float
        t_f [s].
    """

    trial_id: str
    index: int
    kind: str
    repeat: int
    entry: int
    requested_roll: float
    requested_roll_deg: float
    stroke: OpenLoopStroke | None
    stroke_duration: float


def trials_of(*, plan: Plan) -> list[Trial]:
    """Every trial of ``plan``, in flying order (see the module docstring)."""
    out: list[Trial] = []
    for repeat in range(plan.repeats):
        for i, roll_deg in enumerate(plan.roll_deg):
            out.append(Trial(trial_id=f"roll{i:02d}.r{repeat}", index=len(out), kind="roll", repeat=repeat,
                             entry=i, requested_roll=math.radians(roll_deg), requested_roll_deg=roll_deg, stroke=None,
                             stroke_duration=plan.stroke_duration))
        for j, stroke in enumerate(plan.strokes):
            out.append(Trial(trial_id=f"stroke{j:02d}.r{repeat}", index=len(out), kind="open_loop", repeat=repeat,
                             entry=j, requested_roll=math.nan, requested_roll_deg=math.nan, stroke=stroke, stroke_duration=plan.stroke_duration))
    return out


def pending_trials(*, plan: Plan, done_ids: Iterable[str]) -> list[Trial]:
    """The trials of ``plan`` not in ``done_ids``, in order: what ``--resume`` still flies.

    Raises
    ------
    PlanError
        ``done_ids`` names a trial the plan does not have (the folder belongs to another plan).
    """
    done = set(done_ids)
    trials = trials_of(plan=plan)
    unknown = done - {t.trial_id for t in trials}
    if unknown:
        raise PlanError(f"the folder's trials.csv has trials this plan does not have: {', '.join(sorted(unknown))}")
    return [t for t in trials if t.trial_id not in done]


def open_loop_plan(*, trial: Trial, params: ModelParams, profile: str, reference_duration: float) -> RollPlan:
    """The model's plan for an open-loop trial: its stroke and the roll and rate the model predicts for it.

    Parameters
    ----------
    trial : Trial
        An ``open_loop`` trial.
    params : ModelParams
        C*, I*, U of the prediction, U given at ``reference_duration``.
    profile : str
        Kinematics family.
    reference_duration : float
        Stroke duration [s] at which ``params.u_star`` holds (U scales with t_f).

    Returns
    -------
    RollPlan
        Feasible, no reason, ``requested_roll`` NaN (nothing was requested), ``predicted_roll`` [rad] and
        ``predicted_roll_rate`` [rad/s] from :func:`rollflap_ros.model.dynamics.final_state`; ready for
        :func:`rollflap_ros.messages.profile_msg`.
    """
    if trial.stroke is None:
        raise ValueError(f"trial {trial.trial_id} is not an open-loop stroke")
    duration = trial.stroke_duration
    model = params.with_stroke_duration(duration=duration, reference_duration=reference_duration)
    s = trial.stroke
    sweep_r, sweep_l = math.radians(s.sweep_right_deg), math.radians(s.sweep_left_deg)
    roll, rate = final_state(params=model, profile=profile, sweep_right=sweep_r, sweep_left=sweep_l,
                             peak_right=s.peak_right, peak_left=s.peak_left)
    return RollPlan(feasible=True, reason="", profile=profile, params=model, stroke_duration=duration,
                    sweep_right=sweep_r, sweep_left=sweep_l, peak_right=s.peak_right, peak_left=s.peak_left,
                    requested_roll=math.nan, predicted_roll=float(roll), predicted_roll_rate=float(rate) / duration)


# ---------------------------------------------------------------------------------------------------- the records

@dataclass
class TrialRecord:
    """What became of one trial: a row of ``trials.csv`` and a record of ``--json``'s ``trials``.

    Angles [deg] in the ``_deg`` fields, ``final_roll_rate`` and ``predicted_roll_rate`` [rad/s]; NaN (null in JSON,
    empty in CSV) where there is no value (``requested_roll_deg`` of an open-loop stroke, the roll of a stroke that
    was not flown). ``timing_ok`` and ``max_setpoint_gap`` [s] are the StrokeResult's (was the stroke played on time;
    None and NaN when no result came).
    """

    trial_id: str
    index: int
    kind: str
    repeat: int
    command_id: int
    status: str
    reason: str = ""
    requested_roll_deg: float = math.nan
    predicted_roll_deg: float = math.nan
    flown_roll_deg: float = math.nan
    roll_error_deg: float = math.nan
    final_roll_rate: float = math.nan
    predicted_roll_rate: float = math.nan
    feasible: bool | None = None
    sweep_right_deg: float = math.nan
    sweep_left_deg: float = math.nan
    peak_right: float = math.nan
    peak_left: float = math.nan
    stroke_duration: float = math.nan
    setpoints_rejected: int = 0
    setpoints_clamped: int = 0
    setpoints_rate_limited: int = 0
    max_wing_tracking_error_deg: float = math.nan
    servo_model: str = ""
    timing_ok: bool | None = None
    max_setpoint_gap: float = math.nan
    run: int = 1
    recording: str = ""

    @property
    def flown(self) -> bool:
        """Whether the rig flew the stroke to its end."""
        return self.status == FLOWN

    def to_json(self) -> dict[str, Any]:
        """The record with NaN as None (JSON has no NaN)."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}


CSV_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(TrialRecord))
# The columns of a trials.csv written before the StrokeResult told its timing: read back with timing_ok None and
# max_setpoint_gap NaN (unknown), so that such a campaign can be resumed; it is rewritten with CSV_FIELDS.
_CSV_FIELDS_BEFORE_TIMING: tuple[str, ...] = tuple(f for f in CSV_FIELDS if f not in ("timing_ok", "max_setpoint_gap"))
_INT_FIELDS = {"index", "repeat", "command_id", "setpoints_rejected", "setpoints_clamped", "setpoints_rate_limited",
               "run"}
_STR_FIELDS = {"trial_id", "kind", "status", "reason", "servo_model", "recording"}
_BOOL_FIELDS = {"feasible", "timing_ok"}


def _csv_text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def write_trials_csv(*, path: str | os.PathLike[str], records: Sequence[TrialRecord]) -> None:
    """Write ``records`` (in campaign order) to ``path`` atomically: a crash leaves the old file or the new one.

    Floats are written in full (``repr``), missing values as empty cells, booleans ``true``/``false``. The file is
    the campaign's own and is replaced; a symbolic link in its place is refused
    (:func:`rollflap_ros.files.writing.write_file`).
    """
    stream = io.StringIO(newline="")
    writer = csv.writer(stream)
    writer.writerow(CSV_FIELDS)
    for record in sorted(records, key=lambda r: r.index):
        writer.writerow(csv_row(record))
    _write_own(path=path, data=stream.getvalue())


def csv_row(record: TrialRecord) -> list[str]:
    """The cells of ``record``'s row in ``trials.csv``, in :data:`CSV_FIELDS` order, as :func:`read_trials_csv` reads
    them back: floats in full (``repr``), NaN and None as empty cells, booleans ``true``/``false``."""
    return [_csv_text(getattr(record, name)) for name in CSV_FIELDS]


def _write_own(*, path: str | os.PathLike[str], data: str | bytes) -> None:
    """Replace one of the campaign folder's own files; every refusal a :class:`PlanError`."""
    try:
        write_file(path=path, data=data, overwrite=True, what="the campaign's file")
    except PlanError:
        raise
    except FileRefused as error:
        raise PlanError(str(error)) from None


def _cell(text: str, name: str, where: str) -> Any:
    """One cell of trials.csv read back as :func:`_csv_text` wrote it; PlanError naming the column otherwise."""
    if len(text) > MAX_CSV_TEXT:
        raise PlanError(f"{where}: column {name} holds {len(text)} characters; at most {MAX_CSV_TEXT}")
    if name in _STR_FIELDS:
        return text
    if name in _INT_FIELDS:
        if not re.fullmatch(r"-?[0-9]{1,19}", text):
            raise PlanError(f"{where}: column {name} must be a whole number, got {shown(text)}")
        return int(text)
    if name in _BOOL_FIELDS:
        if text not in ("", "true", "false"):
            raise PlanError(f"{where}: column {name} must be true, false or empty, got {shown(text)}")
        return None if text == "" else text == "true"
    if text == "":
        return math.nan
    try:
        value = float(text)
    except ValueError:
        raise PlanError(f"{where}: column {name} must be a number, got {shown(text)}") from None
    if not math.isfinite(value):
        raise PlanError(f"{where}: column {name} must be finite or empty, got {shown(text)}")
    return value


def read_trials_csv(*, path: str | os.PathLike[str]) -> list[TrialRecord]:
    """The records of a ``trials.csv`` written by :func:`write_trials_csv` (empty list if there is no file).

    A regular file of at most :data:`MAX_TRIALS_BYTES`; every row has every column, text cells of at most
    :data:`MAX_CSV_TEXT` characters, statuses among :data:`STATUSES`.

    Raises
    ------
    PlanError
        The file cannot be read, is not a campaign's trials.csv (other columns), a row has more or fewer cells,
        or a cell does not read back (the message names the line and the column).
    """
    path = Path(path)
    if not os.path.lexists(path):
        return []
    try:
        text = read_text(path=path, max_bytes=MAX_TRIALS_BYTES, what="the campaign's trials.csv")
    except FileRefused as error:
        raise PlanError(str(error)) from None
    records = []
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = tuple(next(reader, None) or ())
        if header not in (CSV_FIELDS, _CSV_FIELDS_BEFORE_TIMING):
            missing = [name for name in CSV_FIELDS if name not in header]
            unknown = [name for name in header if name not in CSV_FIELDS]
            detail = "; ".join(part for part in (
                f"missing {', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}" if missing else "",
                f"unknown {', '.join(shown(name) for name in unknown[:5])}{' ...' if len(unknown) > 5 else ''}"
                if unknown else "") if part) or "the columns in another order"
            raise PlanError(f"{path} is not a campaign's trials.csv (its first line is not the {len(CSV_FIELDS)} "
                            f"column names: {detail})")
        for row in reader:
            where = f"{path}, line {reader.line_num}"
            if len(row) != len(header):
                raise PlanError(f"{where}: {len(row)} cells; a row has {len(header)}")
            values = {name: _cell(cell, name, where) for name, cell in zip(header, row)}
            if values["status"] not in STATUSES:
                raise PlanError(f"{where}: status {shown(values['status'])} is not one of {', '.join(STATUSES)}")
            if values["kind"] not in ("roll", "open_loop"):
                raise PlanError(f"{where}: kind {shown(values['kind'])} is not roll or open_loop")
            records.append(TrialRecord(**values))
    except csv.Error as error:  # e.g. a cell longer than csv's field limit, a NUL byte
        raise PlanError(f"{path}, line {reader.line_num}: not CSV ({error})") from None
    return records


def summary_record(*, out: str, plan: Plan, records: Sequence[TrialRecord], **extra: Any) -> dict[str, Any]:
    """The ``--json`` document: ``out``, ``n_trials``, ``n_flown``, counts by status, ``trials`` and ``extra``.

    ``residual_roll_rate_rms`` is the RMS of ``final_roll_rate`` [rad/s] over the flown roll trials (NaN as None
    when there is none): how well the model arrests the body's momentum.
    """
    ordered = sorted(records, key=lambda r: r.index)
    by_status = {status: sum(r.status == status for r in ordered) for status in STATUSES}
    rates = [r.final_roll_rate for r in ordered if r.flown and r.kind == "roll" and math.isfinite(r.final_roll_rate)]
    rms = math.sqrt(sum(v * v for v in rates) / len(rates)) if rates else None
    return {"out": out, "n_trials": plan.n_trials, "n_flown": by_status[FLOWN], "n_done": len(ordered),
            "n_pending": plan.n_trials - len(ordered), "by_status": by_status, "residual_roll_rate_rms": rms,
            "plan_fingerprint": plan.fingerprint, **extra, "trials": [r.to_json() for r in ordered]}


# ---------------------------------------------------------------------------------------------------- the figure

def report_figure(*, records: Sequence[TrialRecord], path: str | os.PathLike[str], title: str = "") -> None:
    """Write the campaign's report (PNG, matplotlib's Agg backend): three panels over the flown trials.

    The file is the campaign's own and is replaced; a symbolic link in its place is refused (``PlanError``).

    1. Flown against predicted roll [deg], with the identity line (a perfect model puts every point on it).
    2. Roll error (flown − predicted) [deg] against the requested roll [deg]; open-loop strokes (no request)
       against their predicted roll, with their own marker.
    3. Final roll rate [rad/s] of each trial in campaign order (zero momentum: about 0).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    flown = [r for r in records if r.flown]
    roll = [r for r in flown if r.kind == "roll"]
    loop = [r for r in flown if r.kind == "open_loop"]
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 4.3))
    ax = axes[0]
    values = [v for r in flown for v in (r.predicted_roll_deg, r.flown_roll_deg) if math.isfinite(v)]
    lim = max([abs(v) for v in values] + [1.0]) * 1.08
    ax.plot([-lim, lim], [-lim, lim], color="0.6", lw=0.9, label="identity (flown = predicted)")
    if roll:
        ax.plot([r.predicted_roll_deg for r in roll], [r.flown_roll_deg for r in roll], "o", ms=4.5,
                label="roll request (planner)")
    if loop:
        ax.plot([r.predicted_roll_deg for r in loop], [r.flown_roll_deg for r in loop], "s", ms=4.5, mfc="none",
                label="open-loop stroke (model)")
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("predicted roll (deg)")
    ax.set_ylabel("flown roll (deg)")
    ax.legend(fontsize=7, loc="upper left")

    ax = axes[1]
    ax.axhline(0.0, color="0.6", lw=0.9)
    if roll:
        ax.plot([r.requested_roll_deg for r in roll], [r.roll_error_deg for r in roll], "o", ms=4.5,
                label="roll request: against the request")
    if loop:
        ax.plot([r.predicted_roll_deg for r in loop], [r.roll_error_deg for r in loop], "s", ms=4.5, mfc="none",
                label="open loop: against the prediction")
    ax.set_xlabel("requested roll (deg)")
    ax.set_ylabel("error, flown − predicted (deg)")
    if flown:
        ax.legend(fontsize=7, loc="best")

    ax = axes[2]
    ax.axhline(0.0, color="0.6", lw=0.9)
    for group, marker, label in ((roll, "o", "roll request"), (loop, "s", "open-loop stroke")):
        if group:
            ax.plot([r.index for r in group], [r.final_roll_rate for r in group], marker, ms=4.5,
                    mfc="none" if marker == "s" else None, label=label)
    ax.set_xlabel("trial (campaign order)")
    ax.set_ylabel("final roll rate (rad/s)")
    if flown:
        ax.legend(fontsize=7, loc="best")
    n_other = len(records) - len(flown)
    fig.suptitle((title + ": " if title else "") + f"{len(flown)} strokes flown"
                 + (f", {n_other} not flown" if n_other else ""), fontsize=10)
    fig.tight_layout()
    try:
        write_figure(figure=fig, path=path, overwrite=True, what="the campaign's report")
    except FileRefused as error:
        raise PlanError(str(error)) from None
    finally:
        plt.close(fig)


# ---------------------------------------------------------------------------------------------------- the folder

def recording_name(*, run: int) -> str:
    """The MCAP file of run ``run`` (1-based) in a campaign folder: ``run-001.mcap``, ``run-002.mcap`` (resumed)."""
    return f"run-{run:03d}.mcap"


@dataclass(frozen=True)
class FolderState:
    """A campaign folder before a run: what was done, by which runs.

    Attributes
    ----------
    records : list of TrialRecord
        The trials done so far (``trials.csv``), each done once.
    runs : list of dict
        The ``runs`` entries of ``plan.yaml`` (empty for a new campaign).
    next_run : int
        The number of the run about to start (1 for a new campaign).
    """

    records: list[TrialRecord]
    runs: list[dict[str, Any]]
    next_run: int


def _differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    return [key for key in DEFAULTS if old.get(key) != new.get(key)]


_RECORDING = re.compile(r"run-([0-9]{3,9})\.mcap")


def check_folder(*, out: str | os.PathLike[str]) -> list[int]:
    """Check the entries of the existing campaign folder ``out``; return the run numbers of its recordings.

    A campaign folder holds no symbolic link (a planted one could redirect a write outside it), and the files a
    campaign writes (``plan.yaml``, ``trials.csv``, ``report.png``, ``run-NNN.mcap``) are regular files.

    Raises
    ------
    PlanError
        ``out`` or an entry of it is a symbolic link, or one of the campaign's names is not a regular file.
    """
    out = Path(out)
    if out.is_symlink():
        raise PlanError(f"--out {out} is a symbolic link; give the folder itself")
    runs = []
    with os.scandir(out) as entries:
        for entry in entries:
            if entry.is_symlink():
                raise PlanError(f"{out} holds a symbolic link, {shown(entry.name)}: a campaign folder holds none "
                                "(remove it)")
            match = _RECORDING.fullmatch(entry.name)
            ours = match is not None or entry.name in (PLAN_FILE, TRIALS_FILE, REPORT_FILE)
            if ours and not entry.is_file(follow_symlinks=False):
                raise PlanError(f"{out / entry.name} is not a regular file")
            if match is not None:
                runs.append(int(match.group(1)))
    return runs


def _plan_file_runs(document: Any, plan_path: Path) -> tuple[Plan, list[dict[str, Any]]]:
    """The plan and the runs a ``plan.yaml`` holds, each checked: a file changed by hand is refused."""
    if not isinstance(document, dict) or not isinstance(document.get("plan"), dict) \
            or not isinstance(document.get("fingerprint"), str):
        raise PlanError(f"{plan_path} is not a campaign's plan file (it needs a fingerprint, the plan as a mapping "
                        "and runs)")
    try:
        stored = parse_plan(data=document["plan"], source=f"{plan_path}: plan")
    except PlanError as error:
        raise PlanError(f"{plan_path} was changed: {error}") from None
    if stored.fingerprint != document["fingerprint"]:
        raise PlanError(f"{plan_path} was changed by hand: its plan does not match its fingerprint")
    runs = document.get("runs")
    runs = [] if runs is None else runs
    if not isinstance(runs, list) or not all(
            isinstance(r, dict) and type(r.get("run")) is int and r["run"] >= 1 for r in runs):
        raise PlanError(f"{plan_path} was changed: runs must be a list of mappings, each with its run number (a "
                        "whole number >= 1)")
    return stored, runs


def folder_state(*, out: str | os.PathLike[str], plan: Plan, resume: bool, overwrite: bool = False) -> FolderState:
    """Check that ``plan`` may run in folder ``out`` and return what is already there.

    A new campaign needs a folder that does not exist yet or is empty (or, with ``overwrite``, one that holds no
    campaign: its campaign-named files are then replaced, others kept); ``resume`` needs a campaign folder started
    with the same plan (same fingerprint). The folder's entries are checked (:func:`check_folder`), and its
    ``plan.yaml`` and ``trials.csv`` are read strictly: a file changed by hand is refused, not trusted.

    Raises
    ------
    PlanError
        ``out`` is a file or a symbolic link, or holds one; holds a campaign and ``resume`` is not set; is not
        empty, holds no campaign, and neither ``overwrite`` nor ``resume`` is set; does not exist, or holds no
        campaign, and ``resume`` is set; its plan file or trials.csv is malformed or was changed; or the plan differs
        from the one the folder was started with (the message names the keys that differ).
    """
    out = Path(out)
    plan_path = out / PLAN_FILE
    if out.is_symlink():
        raise PlanError(f"--out {out} is a symbolic link; give the folder itself")
    if out.exists() and not out.is_dir():
        raise PlanError(f"--out {out} is a file; give a folder")
    recorded_runs = check_folder(out=out) if out.is_dir() else []
    if not os.path.lexists(plan_path):
        if resume:
            raise PlanError(f"nothing to resume: {out} holds no campaign ({PLAN_FILE} missing)")
        if out.exists() and any(out.iterdir()) and not overwrite:
            raise PlanError(f"--out {out} exists and is not empty; give a new folder (or --overwrite to start a "
                            "campaign in it, replacing its campaign files)")
        return FolderState(records=[], runs=[], next_run=max(recorded_runs, default=0) + 1)
    if not resume:
        raise PlanError(f"{out} holds a campaign already: give --resume to finish it, or another --out")
    document = _yaml_file(path=plan_path, max_bytes=MAX_PLAN_FILE_BYTES, what="the campaign's plan file")
    stored, runs = _plan_file_runs(document, plan_path)
    if stored.fingerprint != plan.fingerprint:
        changed = _differences(stored.to_dict(), plan.to_dict())
        raise PlanError(f"the plan differs from the one {out} was started with (changed: "
                        f"{', '.join(changed) or 'fingerprint'}); a campaign folder holds one plan: run the changed "
                        f"plan with another --out")
    records = read_trials_csv(path=out / TRIALS_FILE)
    ids = [r.trial_id for r in records]
    if len(ids) != len(set(ids)):
        raise PlanError(f"{out / TRIALS_FILE} lists a trial twice")
    pending_trials(plan=plan, done_ids=ids)  # every recorded trial must be one of the plan's
    trials = {t.trial_id: t for t in trials_of(plan=plan)}
    for r in records:
        t = trials[r.trial_id]
        if (r.index, r.kind, r.repeat) != (t.index, t.kind, t.repeat):
            raise PlanError(f"{out / TRIALS_FILE} was changed: trial {r.trial_id} has index, kind or repeat other "
                            "than the plan's")
    next_run = max([r["run"] for r in runs] + [r.run for r in records] + recorded_runs, default=0) + 1
    return FolderState(records=records, runs=runs, next_run=next_run)


def write_plan_file(*, path: str | os.PathLike[str], plan: Plan, runs: Sequence[Mapping[str, Any]]) -> None:
    """Write ``plan.yaml``: the normalised plan, its fingerprint and ``runs`` (one mapping per run: its recording,
    start and end, how it ended, the model of the open-loop predictions and every rollflap node's parameters);
    atomically (a crash leaves the old file or the new one)."""
    document = {"fingerprint": plan.fingerprint, "n_trials": plan.n_trials, "plan": plan.to_dict(),
                "runs": [dict(r) for r in runs]}
    _write_own(path=path, data="# rollflap campaign: the plan as run (defaults filled in) and, per run, the nodes' "
                               "parameters\n" + dump_yaml(document))
