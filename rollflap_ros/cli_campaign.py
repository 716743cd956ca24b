"""``rollflap campaign PLAN.yaml --out DIR``: fly a plan of trials on whatever rig is running, record everything.

The rig is whatever answers on ``downstroke_profile`` / ``stroke_result`` in the namespace (``--namespace``, or
``--ros-args -r __ns:=/rig_a``): ``sim_node`` or ``driver_node``, the campaign cannot tell and does not care. Roll
trials are RollCommands on ``roll_command`` (the planner answers with a profile, the rig flies it); open-loop strokes
are DownstrokeProfiles built by the model (:func:`rollflap_ros.campaign.open_loop_plan`) and published on
``downstroke_profile``. One trial at a time: each waits for its StrokeResult, then the plan's rest in the rig's own
time (its roll_state stamps: sim time when the sim runs in fast mode; the wall clock if the rig publishes no state).

DIR gets ``run-001.mcap`` (everything on the package's topics, recorded in this process by
:class:`rollflap_ros.recording.Recorder`, with every rollflap node's parameters), ``plan.yaml`` (the plan as run and
the nodes' parameters), ``trials.csv`` (rewritten after every trial) and ``report.png``. ``--resume`` flies the
trials of the same plan that DIR has no row for, into ``run-002.mcap`` and so on.

Exit status: 0 when the plan is complete (every trial has a row, whatever its status); 130 after SIGINT (Ctrl-C) and
143 after SIGTERM with trials left (128 + the signal number, the shell's convention: a script running
``rollflap campaign ... && rollflap identify ...`` must not take a stopped campaign for a finished one; everything
flown is kept and the recording is closed validly either way); 1 when no rig (or, for roll trials, no planner) shows
up, or the recording fails; 2 for a bad plan or bad arguments.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from rollflap_ros.base import checks
from rollflap_ros.campaign import (FLOWN, NOT_PLANNED, PLAN_FILE, REPORT_FILE, TIMEOUT, TRIALS_FILE, Plan, Trial,
                                   TrialRecord, folder_state, load_plan, open_loop_plan, pending_trials,
                                   recording_name, report_figure, summary_record, write_plan_file, write_trials_csv)

__all__ = ["add_parser", "run"]

# How long a trial that is flying when SIGINT/SIGTERM comes may still take to answer [s] (wall clock), at most.
STOP_GRACE = 3.0
# After the graph shows the rig, how long to spin before the first trial so that every reader has matched [s].
SETTLE = 0.3
# How long to wait for the planner's parameters (the open-loop strokes' prediction model) [s].
PARAMETER_WAIT = 5.0
# With no roll_state for this long [s], the rest between trials is timed by the wall clock.
STATE_SILENCE = 1.0
# Longest sleep between two looks at DDS while waiting [s]: the loop wakes at most 1/POLL times a second however fast
# the rig publishes, which leaves the CPU to the recorder (a sim in fast mode publishes thousands of states a second).
POLL = 0.002


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``campaign`` on an argparse sub-parser collection and return its parser."""
    from rollflap_ros.cli import ranged

    parser = subparsers.add_parser(
        "campaign", help="fly a plan of trials on the running rig (sim or driver) and record everything",
        description=__doc__.split("\n\n")[0],
        epilog="Plan keys (YAML): roll_deg [deg], strokes [{sweep_right_deg, sweep_left_deg, peak_right, "
               "peak_left}], repeats (1), stroke_duration [s] (0.1), rest [s of rig time] (0.5), profile "
               "(triangular), model {c_star, i_star, u_star} (the planner's). See rollflap_ros/campaign.py.")
    parser.add_argument("plan", metavar="PLAN.yaml", help="the campaign plan")
    parser.add_argument("--out", required=True, metavar="DIR", help="the campaign folder (new, or --resume)")
    parser.add_argument("--resume", action="store_true",
                        help="finish the plan in an existing DIR; no trial is flown twice")
    parser.add_argument("--overwrite", action="store_true",
                        help="start a new campaign in an existing DIR that is not empty but holds no campaign (its "
                             "campaign-named files are replaced, others kept)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON (and no progress bar)")
    parser.add_argument("--namespace", default="/", help="ROS namespace of the rig, e.g. /rig_a (default: the root)")
    parser.add_argument("--timeout", action=ranged(0.0, 3600.0, above=True, unit="s"), default=10.0, metavar="S",
                        help="wall-clock seconds to wait for each trial's answer before it is recorded as a timeout "
                             "(default 10)")
    parser.add_argument("--wait", action=ranged(0.0, 3600.0, above=True, unit="s"), default=20.0, metavar="S",
                        help="how long to wait for the rig (and the planner) to show up (default 20 s)")
    parser.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=None,
                        help="ROS arguments for the campaign's nodes, e.g. --ros-args -r __ns:=/rig_a (last)")
    parser.set_defaults(func=run)
    return parser


def _check(args: argparse.Namespace) -> None:
    for name in ("timeout", "wait"):
        value = getattr(args, name)
        if not (math.isfinite(value) and 0.0 < value <= 3600.0):
            checks.fail(f"--{name}", "within (0, 3600] s", value)


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _deg(value: float) -> float:
    return math.degrees(value) if math.isfinite(value) else math.nan


def _record(trial: Trial, exchange: Any, *, run: int, recording: str, status: str | None = None,
            reason: str = "") -> TrialRecord:
    """A trial's record from what came back (the planner's profile or ours, the rig's StrokeResult)."""
    profile, result = exchange.profile, exchange.result
    command_id = exchange.command.id if exchange.command is not None else profile.command_id
    record = TrialRecord(trial_id=trial.trial_id, index=trial.index, kind=trial.kind, repeat=trial.repeat,
                         command_id=int(command_id), status=status or TIMEOUT, reason=reason,
                         requested_roll_deg=trial.requested_roll_deg, stroke_duration=trial.stroke_duration,
                         run=run, recording=recording)
    if profile is not None:
        record.feasible = bool(profile.feasible)
        record.predicted_roll_deg = _deg(profile.predicted_roll)
        record.predicted_roll_rate = float(profile.predicted_roll_rate)
        record.sweep_right_deg, record.sweep_left_deg = _deg(profile.sweep_right), _deg(profile.sweep_left)
        record.peak_right, record.peak_left = float(profile.peak_time_right), float(profile.peak_time_left)
        record.stroke_duration = float(profile.stroke_duration)
    if result is not None:
        record.status, record.reason = result.status, result.reason
        record.predicted_roll_deg = _deg(result.predicted_roll)
        record.flown_roll_deg = _deg(result.flown_roll)
        record.roll_error_deg = _deg(result.roll_error)
        record.final_roll_rate = float(result.final_roll_rate)
        record.max_wing_tracking_error_deg = _deg(result.max_wing_tracking_error)
        record.servo_model = result.servo_model
        record.setpoints_rejected = int(result.setpoints_rejected)
        record.setpoints_clamped = int(result.setpoints_clamped)
        record.setpoints_rate_limited = int(result.setpoints_rate_limited)
        record.timing_ok, record.max_setpoint_gap = bool(result.timing_ok), float(result.max_setpoint_gap)
    return record


class _RigClock:
    """The rig's time from the stamps of its roll_state (kept cheap: a depth-1 best-effort reader)."""

    def __init__(self, node: Any) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        from rollflap_ros.msg import RollState

        self.stamp: float | None = None   # [s]
        self.seen = -math.inf             # monotonic time of the last state [s]
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        node.create_subscription(RollState, "roll_state", self._on_state, qos)

    def _on_state(self, msg: Any) -> None:
        self.stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.seen = time.monotonic()


class _Campaign:
    """The imperative shell around one run: nodes, recorder, signals, the trial loop, the files."""

    def __init__(self, args: argparse.Namespace, plan: Plan) -> None:
        self.args, self.plan = args, plan
        self.out = Path(args.out)
        self.stop_reason = ""
        self.stop = threading.Event()

    # -- signals
    def _on_signal(self, signum: int, frame: Any) -> None:  # noqa: ARG002 - signal handler signature
        if not self.stop_reason:
            self.stop_reason = signal.Signals(signum).name
        self.stop.set()
        for sig in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not cut the files short
            signal.signal(sig, signal.SIG_IGN)

    def _say(self, text: str) -> None:
        if not self.args.json:
            print(text, file=sys.stderr, flush=True)

    # -- waiting
    def _wait(self, predicate: Any, *, timeout: float) -> bool:
        """Take what DDS has for our node until ``predicate()`` or ``timeout`` [s]; return ``predicate()``."""
        import rclpy

        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            rclpy.spin_once(self.commander, timeout_sec=0.0)
            rclpy.spin_once(self.commander, timeout_sec=0.0)
            time.sleep(POLL)
        return predicate()

    def _rest(self, seconds: float) -> None:
        """Wait ``seconds`` of rig time (roll_state stamps), or of wall time while the rig publishes no state."""
        clock, start_wall = self.clock, time.monotonic()
        start = clock.stamp

        def rested() -> bool:
            nonlocal start
            if self.stop.is_set():
                return True
            if start is None:
                start = clock.stamp
            if start is not None and clock.stamp is not None and clock.stamp - start >= seconds:
                return True
            silent = time.monotonic() - clock.seen > STATE_SILENCE
            return silent and time.monotonic() - start_wall >= seconds

        self._wait(rested, timeout=seconds + 3600.0)

    def _fly(self, trial: Trial) -> TrialRecord:
        from rollflap_ros.messages import carries_no_stroke, profile_msg
        from rollflap_ros.model.inverse import trajectory_rate

        if trial.kind == "roll":
            exchange = self.commander.post(roll=trial.requested_roll, stroke_duration=trial.stroke_duration)
        else:
            plan = open_loop_plan(trial=trial, params=self.model, profile=self.plan.profile,
                                  reference_duration=self.reference_duration)
            rate = trajectory_rate(stroke_duration=trial.stroke_duration, rate_hz=self.trajectory_rate)
            exchange = self.commander.post_profile(profile_msg(plan, command_id=0, trajectory_rate=rate))

        def answered() -> bool:
            return exchange.result is not None or (exchange.profile is not None and carries_no_stroke(exchange.profile))

        deadline = time.monotonic() + self.args.timeout
        self._wait(lambda: answered() or self.stop.is_set(), timeout=self.args.timeout)
        if not answered() and self.stop.is_set():  # the stroke may be in the air: let it land
            self._wait(answered, timeout=max(0.0, min(STOP_GRACE, deadline - time.monotonic())))
        kwargs = dict(run=self.run_number, recording=self.recording.name)
        if exchange.result is not None:
            return _record(trial, exchange, **kwargs)
        if exchange.profile is not None and carries_no_stroke(exchange.profile):
            return _record(trial, exchange, status=NOT_PLANNED, reason=exchange.profile.reason, **kwargs)
        if self.stop.is_set() and time.monotonic() < deadline:
            why = f"the campaign was stopped ({self.stop_reason}) before the rig answered"
        elif exchange.profile is None:
            why = f"no answer from the planner within {self.args.timeout:g} s"
        else:
            why = f"no StrokeResult from the rig within {self.args.timeout:g} s"
        return _record(trial, exchange, status=TIMEOUT, reason=why, **kwargs)

    # -- setup
    def _discover(self, pending: list[Trial]) -> str:
        """Wait for the rig (and the planner); return "" or why the campaign cannot run."""
        commander, ns = self.commander, self.namespace
        prefix = ns.rstrip("/")
        needs_planner = any(t.kind == "roll" for t in pending)
        stop = self.stop.is_set

        def rig() -> bool:
            return commander.count_publishers(f"{prefix}/stroke_result") >= 1 \
                and commander.count_subscribers(f"{prefix}/downstroke_profile") >= 2  # the rig and us

        if not commander.spin_until(lambda: rig() or stop(), timeout=self.args.wait) or stop():
            return "" if stop() else (f"no rig in namespace {ns}: nothing publishes {prefix}/stroke_result (is "
                                      f"sim_node or driver_node running, active, in this ROS_DOMAIN_ID?)")
        if needs_planner and not commander.wait_for_planner(timeout=self.args.wait):
            return (f"no planner in namespace {ns}: nothing subscribes to {prefix}/roll_command and publishes "
                    f"{prefix}/downstroke_profile (the plan has roll trials; is planner_node running?)")
        return ""

    def _prediction_model(self) -> dict[str, Any]:
        """The model of the open-loop predictions: the plan's, else the planner's, else the package defaults."""
        from rollflap_ros.model.params import ModelParams

        planner = self.recorder.parameters().get("planner", {})
        self.trajectory_rate = float(planner.get("trajectory_rate", 500.0))
        if self.plan.model is not None:
            values, source = dict(self.plan.model), "plan"
            self.reference_duration = self.plan.stroke_duration
        elif planner:
            values = {k: float(planner[k]) for k in ("c_star", "i_star", "u_star")}
            source = f"planner {self.namespace.rstrip('/')}/planner"
            self.reference_duration = float(planner.get("stroke_duration", self.plan.stroke_duration))
        else:
            values, source = {"c_star": 1.0, "i_star": 0.0, "u_star": 0.0}, "defaults (no planner found)"
            self.reference_duration = self.plan.stroke_duration
        self.model = ModelParams(**values)
        return {**values, "reference_duration": self.reference_duration, "source": source}

    # -- the run
    def run(self, state: Any, pending: list[Trial]) -> int:
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        from tqdm import tqdm

        from rollflap_ros.commander import Commander
        from rollflap_ros.recording import Recorder, read_parameters

        args, plan = self.args, self.plan
        records = list(state.records)
        self.run_number = state.next_run
        # The handlers are put back at the end: ``rollflap.cli.main(["campaign", ...])`` may run inside another
        # program (the DDS tests run it in the pytest process), whose Ctrl-C must work again afterwards.
        previous = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        ros_args = ["rollflap", "--ros-args", *args.ros_args] if args.ros_args else []
        rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
        recorder = None
        try:
            self.commander = Commander(profiles=any(t.kind == "open_loop" for t in pending),
                                       namespace=args.namespace)
            self.namespace = self.commander.get_namespace()
            self.clock = _RigClock(self.commander)
            problem = self._discover(pending)
            if problem:
                print(f"rollflap campaign: {problem}", file=sys.stderr)
                return 1
            if self.stop.is_set():
                self._say(f"stopped by {self.stop_reason} before the first trial; nothing flown")
                return 130 if self.stop_reason == "SIGINT" else 143
            self.out.mkdir(parents=True, exist_ok=True)
            self.recording = self.out / recording_name(run=self.run_number)
            recorder = self.recorder = Recorder(out=self.recording, namespace=self.namespace)
            recorder.start()
            needs_planner_model = plan.model is None and any(t.kind == "open_loop" for t in pending)
            planner_there = ("planner", self.namespace) in self.commander.get_node_names_and_namespaces()
            self.commander.spin_until(
                lambda: self.stop.is_set() or (self.commander.matched() and (
                    not (needs_planner_model and planner_there) or "planner" in recorder.parameters())),
                timeout=PARAMETER_WAIT)
            self.commander.spin_for(SETTLE)
            model = self._prediction_model()
            run_entry: dict[str, Any] = {"run": self.run_number, "recording": self.recording.name,
                                         "started": _now(), "ended": None, "stop": "running",
                                         "namespace": self.namespace, "prediction_model": model,
                                         "trials_this_run": 0, "parameters": {}}
            runs = [*state.runs, run_entry]
            write_plan_file(path=self.out / PLAN_FILE, plan=plan, runs=runs)
            bar = tqdm(total=plan.n_trials, initial=len(records), desc="campaign", unit="stroke", file=sys.stderr,
                       disable=args.json, dynamic_ncols=True)
            flown_now = 0
            with bar:
                for trial in pending:
                    self._rest(plan.rest)
                    if self.stop.is_set():
                        break
                    record = self._fly(trial)
                    records.append(record)
                    flown_now += record.status == FLOWN
                    write_trials_csv(path=self.out / TRIALS_FILE, records=records)
                    bar.set_postfix_str(f"{record.trial_id} {record.status}", refresh=False)
                    bar.update(1)
                    run_entry["trials_this_run"] += 1
                    if self.stop.is_set():
                        break
                if not self.stop.is_set():
                    self._rest(plan.rest)  # the body's motion after the last stroke is data too
            summary = recorder.stop(reason=self.stop_reason or "complete")
            recorder_failed = recorder.failed is not None or summary.stop_reason.startswith("error")
            try:
                run_entry["parameters"] = read_parameters(self.recording)
            except Exception:  # noqa: BLE001 - the file could not be read back: keep what the recorder fetched
                run_entry["parameters"] = recorder.parameters()
            missed = {t.topic: t.missed for t in summary.topics if t.missed}
            run_entry.update(ended=_now(), stop=self.stop_reason or "complete", flown_this_run=flown_now,
                             recorded_messages=summary.messages, recording_missed=missed)
            write_plan_file(path=self.out / PLAN_FILE, plan=plan, runs=runs)
            write_trials_csv(path=self.out / TRIALS_FILE, records=records)
            report_figure(records=records, path=self.out / REPORT_FILE, title=f"campaign {self.out.name}")
        finally:
            if recorder is not None:
                recorder.stop(reason=self.stop_reason or "shutdown")
            rclpy.try_shutdown()
            for sig, handler in previous.items():
                if handler is not None:  # None: not set from Python; nothing to put back
                    signal.signal(sig, handler)
        left = plan.n_trials - len(records)
        document = summary_record(out=str(self.out), plan=plan, records=records, complete=left == 0,
                                  stopped_by=self.stop_reason or None, run=self.run_number,
                                  n_this_run=run_entry["trials_this_run"], n_flown_this_run=flown_now,
                                  recording=str(self.recording), recorded_messages=summary.messages,
                                  recording_missed=missed,
                                  prediction_model=model, plan_file=str(args.plan))
        if args.json:
            print(json.dumps(document, indent=2))
        else:
            print(f"flew {flown_now} of {run_entry['trials_this_run']} trials this run (run {self.run_number}); "
                  f"{document['n_flown']} of {plan.n_trials} flown in all, {left} left")
            others = {k: v for k, v in document["by_status"].items() if v and k != FLOWN}
            if others:
                print("not flown: " + ", ".join(f"{v} {k}" for k, v in others.items()))
            print(f"recorded {summary.messages} messages to {self.recording}; {self.out / TRIALS_FILE}, "
                  f"{self.out / REPORT_FILE}")
        if missed:
            # A sim in fast mode publishes as fast as the CPU lets it, more than a recorder may take on a small
            # machine: the results in trials.csv are whole, but identification needs every /roll_state sample.
            print("rollflap campaign: warning: the recording missed messages the rig published ("
                  + ", ".join(f"{topic}: {n}" for topic, n in missed.items()) + "); identification needs every state: "
                  "in fast mode give the sim more physics per state (e.g. -p physics_rate:=10000.0)", file=sys.stderr)
        if recorder_failed:
            print(f"rollflap campaign: the recording failed: {summary.stop_reason}", file=sys.stderr)
            return 1
        if left and self.stop_reason:
            print(f"rollflap campaign: stopped by {self.stop_reason}: {document['n_flown']} of {plan.n_trials} "
                  f"trials flown and kept in {self.out}; finish with: rollflap campaign {args.plan} --out "
                  f"{self.out} --resume", file=sys.stderr)
            return 130 if self.stop_reason == "SIGINT" else 143
        return 0


def run(args: argparse.Namespace) -> int:
    """Check the plan and the folder, fly what is pending, write the files; return the exit status."""
    _check(args)
    plan = load_plan(path=args.plan)
    state = folder_state(out=args.out, plan=plan, resume=args.resume, overwrite=args.overwrite)
    pending = pending_trials(plan=plan, done_ids=[r.trial_id for r in state.records])
    if not pending:
        out = Path(args.out)
        report_figure(records=state.records, path=out / REPORT_FILE, title=f"campaign {out.name}")
        document = summary_record(out=str(out), plan=plan, records=state.records, complete=True, stopped_by=None,
                                  run=None, n_this_run=0, n_flown_this_run=0, plan_file=str(args.plan))
        if args.json:
            print(json.dumps(document, indent=2))
        else:
            print(f"nothing to do: all {plan.n_trials} trials of {out} are done ({document['n_flown']} flown)")
        return 0
    return _Campaign(args, plan).run(state, pending)
