"""Inverse solve: a requested body roll → the asymmetric down-stroke that flies it (docs/model.md, "the inverse problem").

Policy (deterministic). Two equations (ψ(t_f) = ψ_des, ψ'(t_f) = 0), four unknowns (Δφ_r, Δφ_L, p_r, p_L):

1. The peak times follow the policy's rule (``zero_momentum.peaks_from_rule``; default mirror, p_r = 1 − p_L), with
   its free peak time in [p_lo, 1 − p_lo].
2. The mean sweep m = (Δφ_r + Δφ_L)/2 is held at the nominal sweep m₀ and the differential sweep
   d = (Δφ_L − Δφ_r)/2 is solved (zero momentum fixes the peak time for each d). Of the solutions, the smallest |d|.
3. If no d reaches ψ_des at m₀ and ``widen`` is set, the mean sweep is raised to the *smallest* m in [m₀, S] at which
   ψ_des is reachable; that stroke sits on the edge of what the limits allow at m (a peak time at its bound or a
   wing at the sweep cap).
4. Otherwise the request is out of reach: the answer is infeasible, with the reason and the stroke of the nearest
   reachable roll (the largest |ψ| of the path on the requested side).

Actuator limits at stroke duration t_f: the sweep cap is S = min(max_sweep, max_wing_speed·t_f/2) (the peak joint
speed of both profiles is 2Δφ/t_f); the acceleration limit becomes a peak-time bound p_lo = max(peak_time_min,
k·S/(max_wing_accel·t_f²)), k = 2 (triangular) or π (smooth), since the peak joint acceleration is k·Δφ/(min(p, 1−p)·t_f²).
That bound is conservative: it holds for the largest allowed sweep, so smaller sweeps are kept to it too.

When the sweep cap leaves the mean sweep no room for a differential sweep (S <= m₀: a speed limit at a short stroke,
or max_sweep = nominal sweep), the only stroke of the policy is the symmetric one (ψ = 0); when the acceleration bound
leaves no peak time (p_lo >= 1/2) there is no stroke at all. Either way every other request is out of reach, and the
reason names the limit and what would leave room.

Answers come from :mod:`.reach` tables, built once per distinct (model at t_f, limits at t_f): at U = 0 without speed or
acceleration limits every stroke duration shares one table. The reference duration's table is built by the constructor
and kept for the planner's life; others sit in a least-recently-used cache of ``cache_size`` tables. With
``background_builds`` a missing table is built by one worker thread, never by the caller of :meth:`RollPlanner.plan`:
the request is answered at once ("being built, retry"), at most ``build_queue_size`` builds wait, and a request that
would need one more is refused ("build queue full"). Without it (the default: scripts, the CLI, tests) plan() builds a
missing table itself. A model too stiff for the table solver (:func:`.reach.steps_for`) is refused, never built.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from rollflap_ros.base import checks

from .kinematics import MAX_SWEEP, STROKE_DURATION_RANGE, validate_profile
from .params import ModelParams
from .plan import RollPlan
from .reach import MAX_STEPS, ReachTable, build_reach, steps_for, stiffness
from .zero_momentum import validate_rule

# Peak |d²φ/dτ²| of a stroke is this times Δφ / min(p, 1 − p) (kinematics._shape).
_PEAK_ACCEL = {"triangular": 2.0, "smooth": math.pi}
# Tables kept besides the reference duration's: each costs 0.3–1 s to build at U = 0 (1–8 s at U > 0, more when stiff)
# and about 50 kB.
DEFAULT_CACHE_SIZE = 32
# Table builds that may wait for the worker (background_builds), the running one included.
DEFAULT_BUILD_QUEUE = 4
# Most samples of a stroke's trajectory, both ends included (:func:`trajectory_rate`): 0.1 s at 10 kHz, 1 s at 1 kHz,
# 10 s at 100 Hz. Bounds an answer's trajectory to about 90 kB whatever the request.
MAX_TRAJECTORY_POINTS = 1001


def trajectory_rate(*, stroke_duration: float, rate_hz: float, max_points: int = MAX_TRAJECTORY_POINTS) -> float:
    """Sample rate [Hz] of a stroke's trajectory: ``rate_hz``, lowered so that at most ``max_points`` samples cover it.

    Parameters
    ----------
    stroke_duration : float
        t_f in s, > 0.
    rate_hz : float
        Requested sample rate in Hz, > 0.
    max_points : int
        Most samples, both ends included, >= 2.

    Returns
    -------
    float
        The rate in Hz that :meth:`RollPlan.sample` is to use: ``rate_hz`` when ``stroke_duration * rate_hz + 1 <=
        max_points``, else (max_points − 1) / stroke_duration (then exactly ``max_points`` samples).
    """
    checks.integer("max_points", max_points, minimum=2)
    checks.positive("stroke_duration", stroke_duration, unit="s")
    checks.positive("rate_hz", rate_hz, unit="Hz")
    # sample() takes ceil(t_f · rate − 1e-9) + 1 points; the factor keeps rounding from adding one.
    return min(float(rate_hz), (max_points - 1) / stroke_duration * (1.0 - 1e-12))


@dataclass(frozen=True)
class PlannerLimits:
    """Actuator limits the planner respects.

    Attributes
    ----------
    max_sweep : float
        Largest sweep Δφ of either wing in rad, in (0, π].
    peak_time_min : float
        Peak times are kept in [peak_time_min, 1 − peak_time_min], as fractions of the stroke; in [0, 0.5).
    max_wing_speed : float or None
        Largest joint speed in rad/s (None: no limit).
    max_wing_accel : float or None
        Largest joint acceleration in rad/s² (None: no limit).
    stroke_duration_range : tuple of float
        Stroke durations t_f in s that a request may ask for, (shortest, longest). A request outside is answered
        infeasible: a 1e9 s stroke would need a trajectory of 5e11 points, a 1e-9 s one wing speeds of 1e9 rad/s.
    """

    max_sweep: float = math.radians(160.0)
    peak_time_min: float = 0.05
    max_wing_speed: float | None = None
    max_wing_accel: float | None = None
    stroke_duration_range: tuple[float, float] = STROKE_DURATION_RANGE

    def __post_init__(self) -> None:
        if not (isinstance(self.max_sweep, (int, float)) and 0.0 < self.max_sweep <= MAX_SWEEP):
            checks.fail("max_sweep", "in (0, pi] rad", self.max_sweep)
        if not (isinstance(self.peak_time_min, (int, float)) and 0.0 <= self.peak_time_min < 0.5):
            checks.fail("peak_time_min", "in [0, 0.5)", self.peak_time_min)
        checks.positive_or_none("max_wing_speed", self.max_wing_speed, unit="rad/s")
        checks.positive_or_none("max_wing_accel", self.max_wing_accel, unit="rad/s^2")
        shortest, longest = self.stroke_duration_range
        if not (math.isfinite(shortest) and math.isfinite(longest) and 0.0 < shortest <= longest):
            checks.fail("stroke_duration_range", "finite with 0 < shortest <= longest s", self.stroke_duration_range)


@dataclass(frozen=True)
class PlannerPolicy:
    """How the planner fixes the two free choices (see the module docstring).

    Attributes
    ----------
    rule : str
        Peak-time rule, one of ``zero_momentum.RULES``.
    nominal_sweep : float
        Mean sweep m₀ = (Δφ_r + Δφ_L)/2 held when possible, rad, > 0 and <= the limits' max_sweep.
    widen : bool
        Raise the mean sweep (up to the sweep cap) when m₀ cannot reach a request.
    """

    rule: str = "mirror"
    nominal_sweep: float = math.radians(90.0)
    widen: bool = True

    def __post_init__(self) -> None:
        validate_rule(self.rule)
        if not (isinstance(self.nominal_sweep, (int, float)) and 0.0 < self.nominal_sweep <= MAX_SWEEP):
            checks.fail("nominal_sweep", "in (0, pi] rad", self.nominal_sweep)
        checks.boolean("widen", self.widen)


@dataclass(frozen=True)
class _Setting:
    """Everything a table depends on at one stroke duration."""

    params: ModelParams
    mean_sweep: float
    sweep_cap: float
    peak_lo: float


@dataclass(frozen=True)
class _Entry:
    """A solved setting: its table (None: the peak-time bound leaves no stroke), or why it has none."""

    table: ReachTable | None
    problem: str = ""


@dataclass(frozen=True)
class PlannerCounters:
    """What the planner's table cache and builder have done (for diagnostics).

    Attributes
    ----------
    tables_built : int
        Tables solved since construction, the reference duration's included.
    builds_failed : int
        Settings whose table could not be solved, or that were refused as too stiff without a build.
    builds_queued : int
        Builds handed to the worker (background_builds).
    builds_waiting : int
        Builds waiting for the worker now, the running one included.
    builds_refused : int
        Requests refused because ``build_queue_size`` builds were already waiting.
    tables_cached : int
        Settings in the LRU cache (the pinned reference table not counted).
    internal_errors : int
        Requests answered "internal error" (a defect: plan() caught an exception it did not expect).
    """

    tables_built: int
    builds_failed: int
    builds_queued: int
    builds_waiting: int
    builds_refused: int
    tables_cached: int
    internal_errors: int


class RollPlanner:
    """Requested roll → down-stroke, for one model, profile family, set of limits and policy.

    Parameters
    ----------
    params : ModelParams
        C*, I*, and U at ``reference_duration``.
    profile : str
        Kinematic family, one of ``kinematics.PROFILES``.
    limits : PlannerLimits
        Actuator limits.
    policy : PlannerPolicy
        Rule, nominal mean sweep, widening.
    reference_duration : float
        Stroke duration in s at which ``params.u_star`` holds, > 0. Its table is built here (0.2–8 s) and never
        evicted; if it cannot be built (a model too stiff for the solver) the planner is still made, and answers
        every request at that duration infeasible with the reason.
    cache_size : int
        Tables of other settings kept, least recently used evicted first, >= 1.
    background_builds : bool
        Build missing tables on a worker thread (see the module docstring); :meth:`close` stops it.
    build_queue_size : int
        Most builds waiting for the worker, the running one included, >= 1.
    """

    def __init__(
        self,
        *,
        params: ModelParams,
        profile: str = "triangular",
        limits: PlannerLimits = PlannerLimits(),
        policy: PlannerPolicy = PlannerPolicy(),
        reference_duration: float,
        cache_size: int = DEFAULT_CACHE_SIZE,
        background_builds: bool = False,
        build_queue_size: int = DEFAULT_BUILD_QUEUE,
    ) -> None:
        if not isinstance(params, ModelParams):
            checks.fail("params", "a ModelParams", params)
        validate_profile(profile)
        if not (isinstance(reference_duration, (int, float)) and math.isfinite(reference_duration)
                and reference_duration > 0.0):
            checks.fail("reference_duration", "a finite number > 0 s", reference_duration)
        if policy.nominal_sweep > limits.max_sweep:
            raise ValueError(f"policy.nominal_sweep ({math.degrees(policy.nominal_sweep):.1f} deg) must not exceed "
                             f"limits.max_sweep ({math.degrees(limits.max_sweep):.1f} deg)")
        checks.integer("cache_size", cache_size, minimum=1)
        checks.integer("build_queue_size", build_queue_size, minimum=1)
        checks.boolean("background_builds", background_builds)
        self.params, self.profile, self.limits, self.policy = params, profile, limits, policy
        self.reference_duration = float(reference_duration)
        self.cache_size, self.build_queue_size, self.background_builds = cache_size, build_queue_size, background_builds
        self._cond = threading.Condition()  # guards everything below, up to the worker
        self._tables: OrderedDict[_Setting, _Entry] = OrderedDict()  # LRU: least recently used first
        self._waiting: OrderedDict[_Setting, float] = OrderedDict()  # builds for the worker, oldest first -> t_f
        self._building: _Setting | None = None
        self._closed = False
        self._counts = {"tables_built": 0, "builds_failed": 0, "builds_queued": 0, "builds_refused": 0,
                        "internal_errors": 0}
        self._reference = self._setting(self.reference_duration)
        self._pinned = self._build(self._reference, self.reference_duration)
        self._worker: threading.Thread | None = None
        if background_builds:
            self._worker = threading.Thread(target=self._work, name="rollflap-table-builder", daemon=True)
            self._worker.start()

    # --- the settings and their tables
    def _setting(self, duration: float) -> _Setting:
        params = self.params.with_stroke_duration(duration=duration, reference_duration=self.reference_duration)
        cap = self.limits.max_sweep
        if self.limits.max_wing_speed is not None:
            cap = min(cap, self.limits.max_wing_speed * duration / 2.0)
        peak_lo = self.limits.peak_time_min
        if self.limits.max_wing_accel is not None:
            peak_lo = max(peak_lo, _PEAK_ACCEL[self.profile] * cap / (self.limits.max_wing_accel * duration**2))
        return _Setting(params=params, mean_sweep=min(self.policy.nominal_sweep, cap), sweep_cap=cap,
                        peak_lo=peak_lo)

    def _build(self, setting: _Setting, duration: float) -> _Entry:
        """Solve the table of ``setting`` (t_f = ``duration`` s, for the reasons); never raises."""
        p = setting.params
        model = f"C*={p.c_star:g}, I*={p.i_star:g}, U={p.u_star:g} at t_f = {duration:g} s"
        n_steps = steps_for(params=p, sweep_cap=setting.sweep_cap)
        if n_steps is None:
            entry = _Entry(None, f"cannot plan: the model ({model}) is too stiff for the planner's solver (stiffness "
                                 f"{stiffness(params=p, sweep_cap=setting.sweep_cap):.3g} would need more than "
                                 f"{MAX_STEPS} RK4 steps); a shorter stroke (smaller U) or a smaller C* or sweep cap "
                                 f"is within its range")
        else:
            try:
                with np.errstate(all="ignore"):  # a failing solve says why in its exception
                    table = build_reach(params=p, profile=self.profile, rule=self.policy.rule,
                                        mean_sweep=setting.mean_sweep, sweep_cap=setting.sweep_cap,
                                        peak_lo=setting.peak_lo, widen=self.policy.widen, n_steps=n_steps)
                entry = _Entry(table)
            except Exception as error:  # noqa: BLE001 - any failure of a solve is an answer, never an exception
                entry = _Entry(None, f"cannot plan: the reach table for {model} could not be solved "
                                     f"({type(error).__name__}: {error})")
        with self._cond:
            self._counts["builds_failed" if entry.problem else "tables_built"] += 1
        return entry

    def _store(self, setting: _Setting, entry: _Entry) -> None:
        """Put a solved setting in the LRU cache (caller holds the lock)."""
        self._tables[setting] = entry
        self._tables.move_to_end(setting)
        while len(self._tables) > self.cache_size:
            self._tables.popitem(last=False)

    def _entry(self, setting: _Setting, duration: float, *, build: bool) -> _Entry | str:
        """The solved setting; or, in background mode without ``build``, why the request must be retried."""
        if setting == self._reference:
            return self._pinned
        with self._cond:
            entry = self._tables.get(setting)
            if entry is not None:
                self._tables.move_to_end(setting)
                return entry
            if self.background_builds and not build:
                return self._queue(setting, duration)
        entry = self._build(setting, duration)
        with self._cond:
            self._store(setting, entry)
        return entry

    def _queue(self, setting: _Setting, duration: float) -> str:
        """Hand a build to the worker if there is room; the reason the request is not answered now (lock held)."""
        if self._closed:
            return "planner is shutting down, no table is built any more"
        if setting == self._building or setting in self._waiting:
            ahead = list(self._waiting).index(setting) + 1 if setting in self._waiting else 0
            return (f"table for t_f = {duration:g} s is being built ({ahead} builds ahead of it), retry in a few "
                    f"seconds; t_f = {self.reference_duration:g} s and durations already built are answered at once")
        busy = len(self._waiting) + (self._building is not None)
        if busy >= self.build_queue_size:
            self._counts["builds_refused"] += 1
            return (f"table build queue full: {busy} stroke durations are waiting for their tables (at most "
                    f"{self.build_queue_size}), retry later; t_f = {self.reference_duration:g} s and durations "
                    f"already built are answered at once")
        self._waiting[setting] = duration
        self._counts["builds_queued"] += 1
        self._cond.notify_all()
        return (f"table for t_f = {duration:g} s is being built ({busy} builds ahead of it), retry in a few seconds; "
                f"t_f = {self.reference_duration:g} s and durations already built are answered at once")

    def _work(self) -> None:
        """The worker thread: build waiting settings, oldest first, until closed."""
        while True:
            with self._cond:
                while not self._waiting and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                setting, duration = self._waiting.popitem(last=False)
                self._building = setting
            entry = self._build(setting, duration)
            with self._cond:
                self._store(setting, entry)
                self._building = None
                self._cond.notify_all()

    def wait_for_builds(self, *, timeout: float) -> bool:
        """Block until no build waits or runs, at most ``timeout`` s; return whether that happened."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._waiting and self._building is None, timeout=timeout)

    def close(self) -> None:
        """Stop the worker: waiting builds are dropped, a running one finishes in the background. Idempotent."""
        with self._cond:
            self._closed = True
            self._waiting.clear()
            self._cond.notify_all()

    def counters(self) -> PlannerCounters:
        """A snapshot of what the table cache and builder have done."""
        with self._cond:
            return PlannerCounters(builds_waiting=len(self._waiting) + (self._building is not None),
                                   tables_cached=len(self._tables), **self._counts)

    # --- queries
    def reachable_range(self, *, stroke_duration: float) -> tuple[float, float]:
        """Reachable roll [ψ_min, ψ_max] in rad at a stroke duration [s].

        (0, 0) when the limits leave only the symmetric stroke (or none). Builds a missing table on the calling thread,
        even in background mode.

        Raises
        ------
        ValueError
            A stroke duration outside the limits' range, or a setting whose table cannot be solved (the reason).
        """
        problem = self._duration_problem(stroke_duration)
        if problem:
            raise ValueError(problem)
        entry = self._entry(self._setting(float(stroke_duration)), float(stroke_duration), build=True)
        if entry.problem:
            raise ValueError(entry.problem)
        return self._range(entry.table)

    @staticmethod
    def _range(table: ReachTable | None) -> tuple[float, float]:
        if table is None:
            return 0.0, 0.0
        ends = [table.extreme(s) for s in (-1, 1)]
        return tuple(0.0 if end is None else table.stroke(*end)[4] for end in ends)

    def plan(self, *, roll: float, stroke_duration: float) -> RollPlan:
        """Plan the stroke for a requested roll ψ_des [rad] at stroke duration t_f [s]; never raises.

        Returns
        -------
        RollPlan
            Feasible, or infeasible with a specific reason (and the nearest reachable stroke when the request
            itself was valid but out of reach). In background mode a request whose table is not built yet is answered
            at once, without a stroke: "being built, retry" or "build queue full". A defect is answered
            "internal error: ..." (and counted) instead of raising.
        """
        try:
            return self._plan(roll, stroke_duration)
        except Exception as error:  # noqa: BLE001 - a defect must still produce an answer
            with self._cond:
                self._counts["internal_errors"] += 1
            try:
                roll = float(roll)
            except Exception:  # noqa: BLE001
                roll = math.nan
            return self._no_stroke(roll, math.nan, self.params, f"internal error: {type(error).__name__}: {error}")

    def _plan(self, roll: object, stroke_duration: object) -> RollPlan:
        try:
            roll = float(roll)
            duration = float(stroke_duration)
        except (TypeError, ValueError, OverflowError):
            return self._no_stroke(math.nan, math.nan, self.params,
                                   f"roll and stroke_duration must be numbers, got {roll!r}, {stroke_duration!r}")
        problem = self._duration_problem(duration)
        if problem:
            return self._no_stroke(roll, duration, self.params, problem)
        setting = self._setting(duration)
        if not math.isfinite(roll) or abs(roll) > math.pi:
            return self._no_stroke(roll, duration, setting.params,
                                   f"requested roll must be finite and within [-180, 180] deg, got {roll!r} rad")
        entry = self._entry(setting, duration, build=False)
        if isinstance(entry, str):
            return self._no_stroke(roll, duration, setting.params, entry)
        if entry.problem:
            return self._no_stroke(roll, duration, setting.params, entry.problem)
        table = entry.table
        if table is None:
            return self._no_stroke(roll, duration, setting.params, self._no_stroke_reason(roll, setting, duration))
        found = table.find(roll)
        if found is not None:
            return self._stroke_plan(table.stroke(*found), roll, duration, setting, "")
        sign = 1 if roll >= 0.0 else -1
        if table.is_empty(sign):
            symmetric = table.symmetric_stroke()
            reason = "" if roll == 0.0 else self._no_room_reason(roll, setting, duration)
            return self._stroke_plan(symmetric, roll, duration, setting, reason)
        low, high = self._range(table)
        reason = (f"out of reach: requested {math.degrees(roll):.1f} deg, reachable [{math.degrees(low):.1f}, "
                  f"{math.degrees(high):.1f}] deg with {self._describe(setting, duration)}; "
                  f"nearest reachable {math.degrees(high if roll > 0 else low):.2f} deg")
        return self._stroke_plan(table.stroke(*table.extreme(sign)), roll, duration, setting, reason)

    def _duration_problem(self, duration: object) -> str:
        """Why ``duration`` [s] is not a stroke duration this planner flies, or '' if it is."""
        shortest, longest = self.limits.stroke_duration_range
        if isinstance(duration, (int, float)) and math.isfinite(duration) and shortest <= duration <= longest:
            return ""
        return f"stroke_duration must be within [{shortest:g}, {longest:g}] s, got {duration!r}"

    def _cap_source(self, setting: _Setting, duration: float) -> str:
        """Which limit sets the sweep cap, as words."""
        speed = self.limits.max_wing_speed
        if speed is not None and setting.sweep_cap < self.limits.max_sweep:
            return (f"max_wing_speed {speed:g} rad/s allows sweeps up to {math.degrees(setting.sweep_cap):.1f} deg "
                    f"at t_f = {duration:g} s")
        return f"max_sweep {math.degrees(self.limits.max_sweep):.1f} deg"

    def _no_room_reason(self, roll: float, setting: _Setting, duration: float) -> str:
        """Reason for a request when the sweep cap leaves the mean sweep no differential sweep (only ψ = 0)."""
        speed = self.limits.max_wing_speed
        if speed is not None and setting.sweep_cap < self.limits.max_sweep:
            room = (f"a stroke longer than {2.0 * self.policy.nominal_sweep / speed:.3g} s or a nominal_sweep below "
                    f"{math.degrees(setting.sweep_cap):.1f} deg leaves room")
        else:
            room = "a nominal_sweep below max_sweep leaves room"
        return (f"out of reach: requested {math.degrees(roll):.1f} deg, reachable [0.0, 0.0] deg: "
                f"{self._cap_source(setting, duration)}, no more than the mean sweep the policy holds "
                f"({math.degrees(setting.mean_sweep):.1f} deg of nominal_sweep "
                f"{math.degrees(self.policy.nominal_sweep):.1f} deg), so no differential sweep is left and no stroke "
                f"reaches {math.degrees(roll):.1f} deg; {room}; nearest reachable 0.00 deg (the symmetric stroke)")

    def _no_stroke_reason(self, roll: float, setting: _Setting, duration: float) -> str:
        """Reason for a request when the acceleration bound leaves no peak time (no stroke at all)."""
        k, accel, speed = _PEAK_ACCEL[self.profile], self.limits.max_wing_accel, self.limits.max_wing_speed
        if accel is None:  # not reachable: peak_time_min < 1/2 is validated; kept for safety
            cause = f"peak times bounded to [{setting.peak_lo:.3f}, {1 - setting.peak_lo:.3f}]"
            room = "a smaller peak_time_min leaves room"
        else:
            cause = (f"max_wing_accel {accel:g} rad/s^2 allows no stroke at t_f = {duration:g} s (sweeps up to "
                     f"{math.degrees(setting.sweep_cap):.1f} deg would need both peak times at least "
                     f"{setting.peak_lo:.3g} of the stroke from either end, and 1/2 is the most there is)")
            longer = math.sqrt(2.0 * k * self.limits.max_sweep / accel)  # where k S / (a t²) = 1/2
            if speed is not None and speed * longer / 2.0 < self.limits.max_sweep:
                longer = k * speed / accel  # the speed cap v t / 2 binds there instead
            room = f"a stroke longer than {longer:.3g} s or a smaller max_sweep leaves room"
        return f"out of reach: requested {math.degrees(roll):.1f} deg, but {cause}; {room}"

    def _describe(self, setting: _Setting, duration: float) -> str:
        p = setting.params
        widen = (f"widened from {math.degrees(setting.mean_sweep):.1f} deg" if self.policy.widen
                 else f"held at {math.degrees(setting.mean_sweep):.1f} deg (widening off)")
        peaks = f"peak times in [{setting.peak_lo:.3g}, {1 - setting.peak_lo:.3g}]"
        if setting.peak_lo > self.limits.peak_time_min:
            peaks += f" (max_wing_accel {self.limits.max_wing_accel:g} rad/s^2)"
        return (f"the {self.profile} profile, C*={p.c_star:g}, I*={p.i_star:g}, U={p.u_star:g} at t_f={duration:g} s, "
                f"sweeps <= {math.degrees(setting.sweep_cap):.1f} deg ({self._cap_source(setting, duration)}), "
                f"{peaks}, {self.policy.rule} rule, mean sweep {widen}")

    def _stroke_plan(self, stroke: tuple[float, float, float, float, float, float], roll: float, duration: float,
                     setting: _Setting, reason: str) -> RollPlan:
        sweep_r, sweep_l, p_r, p_l, predicted, rate = stroke
        return RollPlan(
            feasible=not reason, reason=reason, profile=self.profile, params=setting.params,
            stroke_duration=duration, sweep_right=max(sweep_r, 0.0), sweep_left=max(sweep_l, 0.0),
            peak_right=p_r, peak_left=p_l, requested_roll=roll, predicted_roll=predicted,
            predicted_roll_rate=rate / duration,
        )

    def _no_stroke(self, roll: float, duration: float, params: ModelParams, reason: str) -> RollPlan:
        nan = math.nan
        return RollPlan(feasible=False, reason=reason, profile=self.profile, params=params, stroke_duration=duration,
                        sweep_right=nan, sweep_left=nan, peak_right=nan, peak_left=nan, requested_roll=roll,
                        predicted_roll=nan, predicted_roll_rate=nan)
