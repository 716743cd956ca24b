"""Sim speed: fast-mode strokes per wall second, and real-time physics-timer jitter, each next to its baseline.

Prints two tables (issue 5, "Speed"):

a. Fast mode, a 0.1 s stroke at 1 kHz physics (100 ticks per stroke). In process: the adaptive reference
   (``dynamics.simulate`` per stroke), RigFlight ticks with IdealServo with the rig's previous numpy right-hand side
   and with its scalar one, and the per-call costs that make up a tick. End to end: ``sim_node`` with
   ``time_mode:=fast`` as a child process, N DownstrokeProfiles published at once, timed until N /stroke_result.
   Goal >= 1000x real time = 10,000 strokes/s. Also ``sim_node`` fast mode with no stroke to fly: how fast its /clock
   runs ahead of the wall clock (sim seconds per wall second, read from /clock over DDS).
b. Real time at 500 Hz and 1 kHz physics: ``sim_node`` as a child process, its physics timer's callback-to-callback
   wall periods measured inside the node and read from /diagnostics (the node's last 10 s window), next to a plain
   rclpy timer at the same rate in a process of its own, run one after the other in this run. /roll_state arrival
   intervals at this client are shown too (they add DDS delivery and this client's own scheduling). Goal p99 <= 1.5 ms
   at 1 kHz.

Every DDS participant stays on loopback in a domain of this run (``isolate_ros_environment``).
``python bench/bench_sim.py --baseline-timer RATE SECONDS`` is the baseline child (prints one JSON line).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rollflap_ros.harness.isolation import isolate_ros_environment  # noqa: E402
from rollflap_ros.harness.node_process import NodeProcess, installed_executable  # noqa: E402

STROKE_DURATION = 0.1
PHYSICS_RATE = 1000.0
GOAL_STROKES_PER_S = 1000.0 / STROKE_DURATION  # 1000x real time
REPEATS = 3


# ----------------------------------------------------------------------------------------------- a. in process

def _strokes(n: int, seed: int = 1):
    """``n`` zero-momentum strokes of random reachable rolls from the planner, and the planner's plans."""
    from rollflap_ros.domain.stroke import Stroke
    from rollflap_ros.model.inverse import RollPlanner
    from rollflap_ros.model.params import ModelParams

    planner = RollPlanner(params=ModelParams(c_star=1.0), profile="triangular", reference_duration=STROKE_DURATION)
    low, high = planner.reachable_range(stroke_duration=STROKE_DURATION)
    rolls = np.random.default_rng(seed).uniform(0.9 * low, 0.9 * high, n)
    plans = [planner.plan(roll=float(r), stroke_duration=STROKE_DURATION) for r in rolls]
    strokes = [Stroke(profile=p.profile, sweep_right=p.sweep_right, sweep_left=p.sweep_left, peak_right=p.peak_right,
                      peak_left=p.peak_left, duration=STROKE_DURATION) for p in plans]
    return strokes, plans


def _per_call_us(fn, n: int) -> float:
    """Best of REPEATS runs of ``n`` calls, µs per call."""
    best = math.inf
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def bench_inprocess(n_strokes: int) -> list[tuple[str, float, float, str]]:
    """Rows (what, strokes/s, µs per 1 kHz tick or per call, note)."""
    from rollflap_ros.domain.outcome import StrokeTicket
    from rollflap_ros.harness.baselines import NumpyRigSimulator
    from rollflap_ros.model.dynamics import final_state, simulate
    from rollflap_ros.model.params import ModelParams
    from rollflap_ros.domain.limits import WING_RANGE, JointLimits
    from rollflap_ros.sim.flight import RigFlight
    from rollflap_ros.sim.rig import RigSimulator
    from rollflap_ros.sim.servo import IdealServo

    params = ModelParams(c_star=1.0)
    strokes, plans = _strokes(n_strokes)
    rows = []

    # The adaptive reference, one stroke per call (what the fixed-step stepper replaces).
    n_ref = min(10, n_strokes)
    t0 = time.perf_counter()
    for p in plans[:n_ref]:
        simulate(params=params, profile=p.profile, sweep_right=p.sweep_right, sweep_left=p.sweep_left,
                 peak_right=p.peak_right, peak_left=p.peak_left, n_eval=2)
    rate_ref = n_ref / (time.perf_counter() - t0)
    rows.append(("reference: dynamics.simulate (DOP853) per stroke", rate_ref, math.nan, f"{n_ref} strokes"))

    limits = JointLimits(low=WING_RANGE[0], high=WING_RANGE[1])
    variants = (("numpy rig step (before)", NumpyRigSimulator), ("scalar rig step (now)", RigSimulator))
    flown, best, ticks = {}, {label: math.inf for label, _ in variants}, 0
    for _ in range(REPEATS):  # interleaved, best of REPEATS: the machine is shared
        for label, rig_cls in variants:
            flight = RigFlight(rig=rig_cls(params=params, stroke_duration=STROKE_DURATION), servo_right=IdealServo(),
                               servo_left=IdealServo(), limits=limits, trial_from_rest=True)  # paper-style trials
            outcomes, ticks = [], 0
            t0 = time.perf_counter()
            for stroke in strokes:
                flight.queue(StrokeTicket(stroke=stroke))
                outcome = None
                while outcome is None:
                    outcome = flight.tick(dt=1.0 / PHYSICS_RATE)
                    ticks += 1
                outcomes.append(outcome.flown_roll)
            best[label] = min(best[label], time.perf_counter() - t0)
            flown[label] = np.array(outcomes)
    for label, _ in variants:
        rows.append((f"RigFlight.tick, IdealServo, {label}", n_strokes / best[label], best[label] / ticks * 1e6,
                     f"{n_strokes} strokes, {ticks // n_strokes} ticks each, best of {REPEATS}"))
    worst = float(np.max(np.abs(flown["scalar rig step (now)"] - flown["numpy rig step (before)"])))
    predicted = np.array([p.predicted_roll for p in plans])
    vs_plan = float(np.max(np.abs(flown["scalar rig step (now)"] - predicted)))

    # What a tick is made of.
    stroke = strokes[0]
    step = dict(dt=1e-3, wing_right=0.4, wing_left=0.9, wing_rate_right=12.0, wing_rate_left=25.0)
    for label, rig_cls in (("numpy (before)", NumpyRigSimulator), ("scalar (now)", RigSimulator)):
        rig = rig_cls(params=params, stroke_duration=STROKE_DURATION)
        rows.append((f"  RigSimulator.step alone, {label}", math.nan, _per_call_us(lambda: rig.step(**step), 10000),
                     "µs per call"))
    rows.append(("  Stroke.wings(t) alone (kinematics, numpy)", math.nan,
                 _per_call_us(lambda: stroke.wings(t=0.0421), 5000), "µs per call; not in rig.py"))
    servo = IdealServo()
    rows.append(("  IdealServo.update alone", math.nan,
                 _per_call_us(lambda: servo.update(setpoint=0.3, dt=1e-3, setpoint_rate=1.0), 50000), "µs per call"))

    # Context, not the sim: the planner's batch integrator, all strokes at once, 100 fixed steps each.
    batch = 4096
    sweeps_r = np.resize([p.sweep_right for p in plans], batch)
    sweeps_l = np.resize([p.sweep_left for p in plans], batch)
    peaks_r = np.resize([p.peak_right for p in plans], batch)
    peaks_l = np.resize([p.peak_left for p in plans], batch)
    t0 = time.perf_counter()
    final_state(params=params, profile="triangular", sweep_right=sweeps_r, sweep_left=sweeps_l, peak_right=peaks_r,
                peak_left=peaks_l, n_steps=100)
    rows.append(("context: dynamics.final_state, 4096 strokes batched", batch / (time.perf_counter() - t0), math.nan,
                 "vectorised over strokes, no per-step Python; not a sim"))
    rows.append(("check: |flown roll, scalar - numpy| max", math.nan, math.nan, f"{math.degrees(worst):.2e} deg"))
    rows.append(("check: |flown roll - planner's prediction| max", math.nan, math.nan, f"{math.degrees(vs_plan):.2e} deg"))
    return rows


# ----------------------------------------------------------------------------------------------- child processes

def _start_sim(log_dir: Path, name: str, *overrides: str) -> NodeProcess:
    # Trials from rest, as the in-process rows: what is measured is the stroke, not the wings' way back before it.
    args = [installed_executable("sim_node"), "--ros-args", "-p", "c_star:=1.0", "-p", f"stroke_duration:={STROKE_DURATION}",
            "-p", "trial_from_rest:=true"]
    for override in overrides:
        args += ["-p", override]
    return NodeProcess(args, log_dir / f"{name}.log")


def baseline_timer_main(rate: float, seconds: float) -> int:
    """Child: a plain rclpy timer at ``rate`` in its own process; its periods after 1 s of settling, as JSON."""
    import rclpy

    from rollflap_ros.domain.periods import PeriodStats

    class Done(Exception):
        pass

    rclpy.init()
    node = rclpy.create_node("baseline_timer")
    stats = PeriodStats.over(rate=rate, window=seconds)
    start = time.perf_counter()

    def on_timer():
        now = time.perf_counter()
        if now - start >= 1.0:
            stats.tick(now)
        if now - start >= 1.0 + seconds:
            raise Done

    node.create_timer(1.0 / rate, on_timer)
    try:
        rclpy.spin(node)
    except Done:
        pass
    print(json.dumps(stats.summary()))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# ----------------------------------------------------------------------------------------------- a. end to end

def bench_fast_node(context, log_dir: Path, n_strokes: int) -> dict:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from rollflap_ros.messages import profile_msg
    from rollflap_ros.msg import DownstrokeProfile, StrokeResult

    _, plans = _strokes(n_strokes, seed=2)
    messages = [profile_msg(p, command_id=i + 1, trajectory_rate=1000.0) for i, p in enumerate(plans)]
    if n_strokes > 1000:
        raise ValueError("at most 1000 strokes: the sim queues at most 1000 (max_queued_strokes), newer ones "
                         "supersede the oldest")
    # All N published at once are flown, none superseded: the queue holds them all.
    sim = _start_sim(log_dir, "sim-fast", "time_mode:=fast", f"physics_rate:={PHYSICS_RATE}",
                     f"max_queued_strokes:={max(1, n_strokes)}")
    node = rclpy.create_node("bench_sim_fast", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    arrivals: dict[int, tuple[float, StrokeResult]] = {}
    node.create_subscription(StrokeResult, "/stroke_result", lambda m: arrivals.setdefault(
        m.command_id, (time.perf_counter(), m)), qos)
    pub = node.create_publisher(DownstrokeProfile, "/downstroke_profile", qos)
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not (pub.get_subscription_count() > 0
                                                    and node.count_publishers("/stroke_result") > 0):
            executor.spin_once(timeout_sec=0.02)
        executor.spin_once(timeout_sec=0.3)  # let the reliable endpoints match both ways
        t0 = time.perf_counter()
        for msg in messages:
            pub.publish(msg)
        deadline = time.monotonic() + 30.0 + n_strokes / 5.0
        while len(arrivals) < n_strokes and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if len(arrivals) < n_strokes:
            raise RuntimeError(f"only {len(arrivals)}/{n_strokes} stroke results arrived\n{sim.output()[-2000:]}")
        not_flown = [(m.command_id, m.status, m.reason) for _, m in arrivals.values() if m.status != "flown"]
        if not_flown:
            raise RuntimeError(f"{len(not_flown)} strokes not flown, e.g. {not_flown[:3]}")
        times = np.sort([t for t, _ in arrivals.values()])
        errors = [abs(m.flown_roll - m.predicted_roll) for _, m in arrivals.values()]
        return {"n": n_strokes, "total_s": times[-1] - t0,
                "rate_all": n_strokes / (times[-1] - t0),
                "rate_steady": (n_strokes - 1) / (times[-1] - times[0]),
                "first_s": times[0] - t0, "max_err_deg": math.degrees(max(errors))}
    finally:
        node.destroy_node()
        sim.stop()


def bench_fast_clock(context, log_dir: Path, seconds: float) -> dict:
    """sim_node in fast mode with nothing to fly: sim seconds its /clock advances per wall second, over ``seconds``."""
    import rclpy
    from rosgraph_msgs.msg import Clock

    sim = _start_sim(log_dir, "sim-fast-clock", "time_mode:=fast", f"physics_rate:={PHYSICS_RATE}")
    node = rclpy.create_node("bench_sim_clock", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    clocks: list[tuple[float, float]] = []  # (wall arrival [s], sim time [s])
    node.create_subscription(Clock, "/clock", lambda m: clocks.append(
        (time.perf_counter(), m.clock.sec + m.clock.nanosec * 1e-9)), 10)
    try:
        deadline = time.monotonic() + 20.0
        while not clocks and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        if not clocks:
            raise RuntimeError(f"no /clock from the sim\n{sim.output()[-2000:]}")
        executor.spin_once(timeout_sec=0.3)  # past start-up
        first = clocks[-1]
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            executor.spin_once(timeout_sec=0.02)
        last = clocks[-1]
        return {"speedup": (last[1] - first[1]) / (last[0] - first[0]), "wall_s": last[0] - first[0],
                "sim_s": last[1] - first[1]}
    finally:
        node.destroy_node()
        sim.stop()


# ----------------------------------------------------------------------------------------------- b. real time

def bench_realtime_sim(context, log_dir: Path, rate: float, seconds: float) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import qos_profile_sensor_data

    from rollflap_ros.msg import RollState

    sim = _start_sim(log_dir, f"sim-rt-{rate:.0f}", "time_mode:=realtime", f"physics_rate:={rate}",
                     f"publish_rate:={min(rate, 500.0)}")
    node = rclpy.create_node("bench_sim_rt", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    states: list[float] = []
    diagnostics: list[tuple[float, dict]] = []
    node.create_subscription(RollState, "/roll_state", lambda m: states.append(time.perf_counter()),
                             qos_profile_sensor_data)
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diagnostics.append(
        (time.perf_counter(), {kv.key: kv.value for kv in m.status[0].values})), 10)
    try:
        deadline = time.monotonic() + 20.0
        while not states and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        if not states:
            raise RuntimeError(f"no /roll_state from the sim\n{sim.output()[-2000:]}")
        mark = time.perf_counter() + 0.2  # everything before this is start-up
        while time.perf_counter() < mark + seconds + 3.0:
            executor.spin_once(timeout_sec=0.02)
            if diagnostics and diagnostics[-1][0] >= mark + seconds:
                break
        late = [d for t, d in diagnostics if t >= mark + seconds]
        if not late:
            raise RuntimeError(f"no /diagnostics after the window\n{sim.output()[-2000:]}")
        d = late[0]
        arrivals = np.array([t for t in states if mark <= t <= mark + seconds])
        gaps = np.diff(arrivals) * 1e3
        return {"rate": float(d["timer_rate_hz"]), "p50": float(d["timer_period_p50_ms"]),
                "p99": float(d["timer_period_p99_ms"]), "max": float(d["timer_period_max_ms"]),
                "n": int(d["timer_periods"]), "span": float(d["timer_window_s"]),
                "state_rate": gaps.size / (gaps.sum() / 1e3) if gaps.size else math.nan,
                "state_p99": float(np.percentile(gaps, 99)) if gaps.size else math.nan,
                "state_max": float(gaps.max()) if gaps.size else math.nan}
    finally:
        node.destroy_node()
        sim.stop()


def bench_baseline_timer(log_dir: Path, rate: float, seconds: float) -> dict:
    child = NodeProcess([str(Path(__file__).resolve()), "--baseline-timer", str(rate), str(seconds)],
                        log_dir / f"baseline-{rate:.0f}.log")
    child.proc.wait(timeout=seconds + 30.0)
    out = child.output()
    child.stop()
    for line in reversed(out.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise RuntimeError(f"baseline timer printed no result:\n{out[-2000:]}")


# ----------------------------------------------------------------------------------------------- main

def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--strokes", type=int, default=100, help="strokes per fast-mode measurement")
    parser.add_argument("--seconds", type=float, default=10.0, help="real-time window per rate (the node reports "
                        "its last 10 s)")
    parser.add_argument("--baseline-timer", nargs=2, type=float, metavar=("RATE", "SECONDS"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    isolate_ros_environment()
    if args.baseline_timer:
        return baseline_timer_main(*args.baseline_timer)
    started = time.perf_counter()

    import rclpy

    print(f"a. fast mode: {STROKE_DURATION:.1f} s stroke at {PHYSICS_RATE:.0f} Hz physics, C*=1 triangular; "
          f"goal >= {GOAL_STROKES_PER_S:,.0f} strokes/s (1000x real time)")
    rows = bench_inprocess(args.strokes)
    context = rclpy.context.Context()
    rclpy.init(context=context)
    log_dir = Path(tempfile.mkdtemp(prefix="rollflap_bench_sim-"))
    try:
        fast = bench_fast_node(context, log_dir, args.strokes)
        rows.append(("sim_node fast mode, end to end over DDS", fast["rate_steady"],
                     1e6 / (fast["rate_steady"] * STROKE_DURATION * PHYSICS_RATE),
                     f"{fast['n']} profiles at once; {fast['rate_all']:.1f}/s incl. first "
                     f"({fast['first_s'] * 1e3:.0f} ms); max |flown-pred| {fast['max_err_deg']:.1e} deg"))
        idle = bench_fast_clock(context, log_dir, seconds=3.0)
        rows.append(("sim_node fast mode, idle: /clock over DDS", idle["speedup"] / STROKE_DURATION, math.nan,
                     f"no stroke: /clock ran {idle['sim_s']:.1f} sim s in {idle['wall_s']:.1f} wall s = "
                     f"{idle['speedup']:.1f}x real time (strokes/s: that / {STROKE_DURATION} s)"))
        print(f"{'what':<58}{'strokes/s':>11}{'x real':>9}{'% goal':>8}{'µs':>9}  note")
        for what, rate, us, note in rows:
            cols = (f"{rate:>11.1f}{rate * STROKE_DURATION:>9.1f}{100 * rate / GOAL_STROKES_PER_S:>7.2f}%"
                    if math.isfinite(rate) else f"{'':>11}{'':>9}{'':>8}")
            print(f"{what:<58}{cols}{us:>9.1f}  {note}" if math.isfinite(us) else f"{what:<58}{cols}{'':>9}  {note}")

        print()
        print(f"b. real time, {args.seconds:.0f} s per run, physics timer periods measured inside each process "
              "(callback start to callback start); goal p99 <= 1.5 ms at 1 kHz")
        print(f"{'run':<40}{'rate Hz':>9}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}{'periods':>9}"
              f"{'/roll_state at client: Hz, p99, max ms':>42}")
        for rate in (500.0, 1000.0):
            sim = bench_realtime_sim(context, log_dir, rate, args.seconds)
            base = bench_baseline_timer(log_dir, rate, args.seconds)
            print(f"{f'sim_node physics timer {rate:.0f} Hz':<40}{sim['rate']:>9.1f}{sim['p50']:>9.3f}"
                  f"{sim['p99']:>9.3f}{sim['max']:>9.3f}{sim['n']:>9d}"
                  f"{sim['state_rate']:>20.1f}{sim['state_p99']:>11.3f}{sim['state_max']:>11.3f}")
            print(f"{f'  baseline: plain rclpy timer {rate:.0f} Hz':<40}{base['rate']:>9.1f}{base['p50']:>9.3f}"
                  f"{base['p99']:>9.3f}{base['max']:>9.3f}{base['n']:>9d}")
            print(f"{'  ratio sim / baseline (p99)':<40}{'':>9}{'':>9}{sim['p99'] / base['p99']:>9.2f}")
    finally:
        rclpy.shutdown(context=context)
    print(f"\n(total {time.perf_counter() - started:.0f} s; load average {os.getloadavg()[0]:.2f} on "
          f"{os.cpu_count()} CPUs; child logs in {log_dir})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
