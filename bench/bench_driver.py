"""driver_node against the emulated rig over real DDS: profile latency, stream rate and period jitter at 500 Hz.

Three processes besides this one, each on loopback in this run's own ROS domain (every one calls
``rollflap_ros.harness.isolation.isolate_ros_environment()`` before ``rclpy.init``; children inherit the domain):

* the rig emulator (``RigEmulator`` on a pty, in a process of its own, as the real microcontroller would be);
* ``driver_node`` (the installed executable) streaming to it at ``stream_rate`` 500 Hz, configured and activated
  over its lifecycle services by this process;
* the baseline: a plain rclpy node with a 500 Hz timer in its own process, run first, alone, for as long.

Measured (all clocks are CLOCK_MONOTONIC of this machine: ``time.monotonic`` and ``time.perf_counter``):

* profile latency, two ways: (a) end to end, from this process publishing a ``/downstroke_profile`` to the rig
  receiving the stroke's first setpoint (includes the DDS hop, the wait for the next stream tick and the driver's
  ``settle_time``, set to its minimum 1 ms); (b) the driver's own figure, from the profile's arrival at the driver
  to the stroke's first setpoint written to the port (``profile_latency_max_s`` of ``/diagnostics``: the largest in
  each 1 s window, so its p50/p99 are over windows, not profiles);
* stream rate and period jitter |T - 2 ms|: on the wire (the emulator's receive timestamps of every SETPOINT) and
  at the driver (``achieved_rate_hz`` and ``period_jitter_p99_s`` of ``/diagnostics``, per 1 s window), against the
  baseline timer's periods.

The stream figures are taken with the emulated rig's firmware on rig link v2 (every stroke streamed: what they
measure); on v3 the rig plays strokes itself and the stream only carries holds and ``/wing_commands``.

With ``--timing``, instead: the same strokes through the driver (its shipped defaults) and the emulated rig (the
planner's own model, C* = 1, I* = 0, so that the prediction is the truth), first quiet and then with ``--load`` (2)
CPU-bound processes beside them (plain ``while True`` loops at the driver's own priority, bounded by the run), with
the rig on link v3 (it plays each stroke on its own clock) and then on v2 (the driver streams it: the baseline). Each
stroke is a planned roll (±10 to ±30 deg, 0.1 s), flown from rest (the rig re-centred before each). Per phase it
prints: strokes, worst |flown - predicted|, strokes not ``timing_ok``, and strokes beyond 0.25 deg + 2 % of the
prediction that were reported ``timing_ok`` (the figure that must be 0: a bent stroke reported as played on time).

Run: ``python bench/bench_driver.py [--seconds 6] [--profiles 40]``, or ``python bench/bench_driver.py --timing
[--strokes 12] [--load 2]``
"""
from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import deque
from pathlib import Path

import numpy as np

from rollflap_ros.harness.load import cpu_load

REPO = Path(__file__).resolve().parents[1]
RATE = 500.0


# ------------------------------------------------------------------------------------------------ child processes

def _baseline_timer(conn, rate: float, seconds: float) -> None:
    """Child: a plain rclpy timer at ``rate``; sends its callback times (after 1 s of settling)."""
    from rollflap_ros.harness.isolation import isolate_ros_environment

    isolate_ros_environment()
    import rclpy

    rclpy.init()
    node = rclpy.create_node("baseline_timer")
    stamps: list[float] = []
    start = time.monotonic()
    node.create_timer(1.0 / rate, lambda: stamps.append(time.monotonic()))
    while time.monotonic() - start < 1.0 + seconds:
        rclpy.spin_once(node, timeout_sec=0.1)
    conn.send([t for t in stamps if t - start >= 1.0])
    node.destroy_node()
    rclpy.try_shutdown()


def _emulator(conn, port: str, version: int) -> None:
    """Child: the rig emulator (C* = 1, I* = 0) at ``port``, its firmware speaking rig link ``version``; answers "log"
    with the SETPOINT receive times and values, and "recentre" by putting the body back at rest at 0."""
    from rollflap_ros.harness.isolation import isolate_ros_environment

    isolate_ros_environment()  # no rclpy here; called anyway so that every process of the bench is set up alike
    from rollflap_ros.emulators.rig import RigEmulator

    rig = RigEmulator(port=port, version=version)
    rig.start()
    conn.send(rig.pty_path)
    try:
        while (command := conn.recv()) != "stop":
            if command == "log":
                with rig._lock:
                    conn.send([(t, sp.right, sp.left) for t, _, sp in rig.setpoint_log])
            elif command == "recentre":
                rig.recentre()
                conn.send(True)
    finally:
        rig.stop()
        conn.send("stopped")


class RigAndDriver:
    """The emulated rig in a child process and the installed driver_node streaming to it (rig backend, 1 Mbaud, the
    example calibration, plus ``driver_args``), in a temporary folder kept only when the run fails."""

    def __init__(self, context, *, prefix: str, driver_args: list[str], version: int = 3) -> None:
        self.workdir = Path(tempfile.mkdtemp(prefix=prefix))
        port = str(self.workdir / "rig-tty")
        self.emu_conn, child = context.Pipe()
        self.emu = context.Process(target=_emulator, args=(child, port, version), daemon=True)
        self.emu.start()
        self.emu_conn.recv()
        self.log = open(self.workdir / "driver.log", "w")
        self.driver = subprocess.Popen(
            [sys.executable, str(Path(sys.prefix) / "lib" / "rollflap_ros" / "driver_node"), "--ros-args",
             "-p", f"port:={port}", "-p", "backend:=rig", "-p", "baud:=1000000",
             "-p", f"calibration_file:={REPO / 'launch_scripts' / 'calibration' / 'rig.yaml'}", *driver_args],
            stdout=self.log, stderr=subprocess.STDOUT, cwd=REPO)

    def stop(self, *, succeeded: bool) -> None:
        """SIGINT the driver (then kill it after 10 s), stop the emulator; remove the folder if ``succeeded``."""
        if self.driver.poll() is None:
            self.driver.send_signal(signal.SIGINT)
            try:
                self.driver.wait(10)
            except subprocess.TimeoutExpired:
                self.driver.kill()
                self.driver.wait(10)
        self.log.close()
        self.emu_conn.send("stop")
        self.emu_conn.recv()
        self.emu.join(5)
        if succeeded:
            shutil.rmtree(self.workdir, ignore_errors=True)
        else:
            print(f"bench_driver failed; driver log kept in {self.workdir}", file=sys.stderr)


# ------------------------------------------------------------------------------------------------------- helpers

def change_state(node, client, transition_id: int, *, timeout: float = 15.0) -> None:
    """Ask the driver for a lifecycle transition through ``client`` (ChangeState), spinning ``node``; RuntimeError
    if it is refused or unanswered within ``timeout`` [s] (the driver's log says why)."""
    import rclpy
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    future = client.call_async(ChangeState.Request(transition=Transition(id=transition_id)))
    end = time.monotonic() + timeout
    while not future.done() and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    if not (future.done() and future.result().success):
        raise RuntimeError(f"driver transition {transition_id} failed (see its log)")


def jitter(periods: np.ndarray, period: float) -> tuple[float, float, float]:
    """(p50, p99, max) of |T - period| in ms."""
    dev = np.abs(periods - period) * 1e3
    return float(np.percentile(dev, 50)), float(np.percentile(dev, 99)), float(dev.max())


def percentiles(values, scale: float = 1e3) -> tuple[float, float, float]:
    v = np.asarray(values, dtype=float) * scale
    if v.size == 0:
        return math.nan, math.nan, math.nan
    return float(np.percentile(v, 50)), float(np.percentile(v, 99)), float(v.max())


def run(seconds: float, n_profiles: int) -> tuple[list[tuple], list[float], int, list[float]]:
    """(stream rows, end-to-end latencies [s], profiles published, the driver's per-window latency maxima [s])."""
    from rollflap_ros.harness.isolation import isolate_ros_environment

    isolate_ros_environment()
    context = multiprocessing.get_context("spawn")
    rows = []

    # 1. Baseline: a plain rclpy timer at 500 Hz in its own process, alone.
    parent, child = context.Pipe()
    proc = context.Process(target=_baseline_timer, args=(child, RATE, seconds))
    proc.start()
    stamps = np.array(parent.recv())
    proc.join(10)
    periods = np.diff(stamps)
    rows.append(("baseline: plain rclpy timer, own process", "timer callbacks", len(periods) / (stamps[-1] - stamps[0]),
                 *jitter(periods, 1.0 / RATE)))

    # 2. The driver streaming to the emulated rig.
    rig = RigAndDriver(context, prefix="rollflap-bench-driver-", driver_args=[
        "-p", f"stream_rate:={RATE}", "-p", "settle_time:=0.001", "-p", "preposition_speed:=50.0",
        "-p", "watchdog_timeout:=0.1"], version=2)
    succeeded = False
    try:
        driven_rows, latencies, n_published, driver_lat = _drive(rig.driver, rig.emu_conn, seconds, n_profiles)
        succeeded = True
    finally:
        rig.stop(succeeded=succeeded)
    return rows + driven_rows, latencies, n_published, driver_lat


def _drive(driver, emu_conn, seconds: float, n_profiles: int) -> tuple[list[tuple], list[float], int, list[float]]:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from rollflap_ros.msg import DownstrokeProfile

    rclpy.init()
    node = rclpy.create_node("bench_driver")
    diagnostics: list[dict] = []
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: diagnostics.append({kv.key: kv.value for kv in m.status[0].values}), 10)
    profiles = node.create_publisher(DownstrokeProfile, "/downstroke_profile",
                                     QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    change = node.create_client(ChangeState, "/driver/change_state")

    def spin_for(duration: float) -> None:
        end = time.monotonic() + duration
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def transition(tid: int) -> None:
        change_state(node, change, tid)

    try:
        if not change.wait_for_service(timeout_sec=20.0):
            raise RuntimeError("driver_node did not come up")
        transition(Transition.TRANSITION_CONFIGURE)
        transition(Transition.TRANSITION_ACTIVATE)
        while profiles.get_subscription_count() == 0:
            spin_for(0.05)
        spin_for(1.0)
        # a. steady streaming (the driver sends the safe pose every tick while nothing else is due)
        emu_conn.send("log")
        before = len(emu_conn.recv())
        diagnostics.clear()
        spin_for(seconds)
        emu_conn.send("log")
        steady = np.array([t for t, _, _ in emu_conn.recv()[before:]])
        steady_diag = list(diagnostics)
        # b. profiles: small symmetric strokes (no roll), one every 0.25 s
        sweep = 0.05
        published = []
        for k in range(n_profiles):
            published.append(time.monotonic())
            profiles.publish(DownstrokeProfile(command_id=k + 1, feasible=True, profile="triangular",
                                               stroke_duration=0.05, sweep_right=sweep, sweep_left=sweep,
                                               peak_time_right=0.5, peak_time_left=0.5, requested_roll=0.0,
                                               predicted_roll=0.0))
            spin_for(0.25)
        spin_for(1.2)
        emu_conn.send("log")
        log = emu_conn.recv()
        profile_diag = list(diagnostics[len(steady_diag):])
    finally:
        node.destroy_node()
        rclpy.try_shutdown()

    rows = []
    periods = np.diff(steady)
    rows.append(("driver_node -> pty, on the wire", "rig receive times", len(periods) / (steady[-1] - steady[0]),
                 *jitter(periods, 1.0 / RATE)))
    rates = [float(d["achieved_rate_hz"]) for d in steady_diag if "achieved_rate_hz" in d]
    jit = [float(d["period_jitter_p99_s"]) * 1e3 for d in steady_diag if "period_jitter_p99_s" in d]
    rows.append(("driver_node tick (its /diagnostics, per 1 s)", f"{len(rates)} windows",
                 float(np.mean(rates)) if rates else math.nan, math.nan,
                 float(np.median(jit)) if jit else math.nan, float(max(jit)) if jit else math.nan))
    # The stroke's first setpoint is its start pose (0, 0), the same as the rest before it; the driver sends one
    # setpoint per tick, so the first stroke setpoint is the one received just before the first that moves.
    arrivals = [(t, r) for t, r, _ in log]
    latencies = []
    for t_pub in published:
        k = next((i for i, (t, r) in enumerate(arrivals) if t > t_pub and abs(r) > 1e-7), None)
        if k is not None and k > 0 and 0.0 < arrivals[k - 1][0] - t_pub < 0.2:
            latencies.append(arrivals[k - 1][0] - t_pub)
    driver_lat = [float(d["profile_latency_max_s"]) for d in profile_diag
                  if math.isfinite(float(d.get("profile_latency_max_s", "nan")))]
    return rows, latencies, len(published), driver_lat


# ------------------------------------------------------------------------------------------------ --timing

ABSOLUTE, RELATIVE = math.radians(0.25), 0.02  # the HIL roll test's bound of a stroke flown as planned


def _timing_phase(node, profiles, results: list, states: deque, emu_conn, plans: list, *, first_id: int) -> list:
    """Fly each of ``plans`` (RollPlan) from rest; return their StrokeResults (None where none came in 10 s)."""
    import rclpy

    from rollflap_ros.messages import profile_msg

    out = []
    for k, plan in enumerate(plans):
        # From rest, as the HIL roll test flies: the driver's watchdog has parked the wings at the start pose (so
        # no way back rolls the body before the stroke), then the rig is re-centred.
        end = time.monotonic() + 10.0
        while time.monotonic() < end and not (states and max(abs(states[-1].wing_right),
                                                              abs(states[-1].wing_left)) < 1e-3):
            rclpy.spin_once(node, timeout_sec=0.01)
        emu_conn.send("recentre")
        emu_conn.recv()
        end = time.monotonic() + 0.02
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.01)
        command_id = first_id + k
        profiles.publish(profile_msg(plan, command_id=command_id, trajectory_rate=500.0))
        end = time.monotonic() + 10.0
        while time.monotonic() < end and not any(r.command_id == command_id for r in results):
            rclpy.spin_once(node, timeout_sec=0.01)
        out.append(next((r for r in results if r.command_id == command_id), None))
    return out


def run_timing(n_strokes: int, n_load: int, *, version: int) -> list[tuple]:
    """Rows (phase, strokes, flown, worst |flown - predicted| [deg], not timing_ok, beyond the bound yet timing_ok,
    beyond the bound, worst setpoint gap [ms]) of the quiet and the loaded phase, with the emulated rig's firmware
    speaking rig link ``version`` (3: it plays the strokes; 2: the driver streams them)."""
    from rollflap_ros.harness.isolation import isolate_ros_environment

    isolate_ros_environment()
    import rclpy
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    from rclpy.qos import qos_profile_sensor_data

    from rollflap_ros.messages import RELIABLE_QOS
    from rollflap_ros.model.inverse import PlannerLimits, PlannerPolicy, RollPlanner
    from rollflap_ros.model.params import ModelParams
    from rollflap_ros.msg import DownstrokeProfile, RollState, StrokeResult

    planner = RollPlanner(params=ModelParams(c_star=1.0), profile="triangular",
                          limits=PlannerLimits(max_sweep=math.radians(160.0), peak_time_min=0.05, max_wing_speed=60.0),
                          policy=PlannerPolicy(rule="mirror", nominal_sweep=math.pi / 2, widen=True),
                          reference_duration=0.1, background_builds=False)
    rolls = [10.0, -20.0, 30.0, -10.0, 20.0, -30.0]
    plans = [planner.plan(roll=math.radians(rolls[k % len(rolls)]), stroke_duration=0.1) for k in range(n_strokes)]
    context = multiprocessing.get_context("spawn")
    # The driver as hil.launch.py starts it for the rig: every other parameter at its shipped default.
    rig = RigAndDriver(context, prefix="rollflap-bench-timing-", driver_args=[], version=version)
    emu_conn = rig.emu_conn
    rows = []
    succeeded, node = False, None
    try:  # from here on, whatever fails, the driver and the emulator are stopped
        rclpy.init()
        node = rclpy.create_node("bench_driver_timing")
        results: list = []
        node.create_subscription(StrokeResult, "/stroke_result", results.append, RELIABLE_QOS)
        states: deque = deque(maxlen=100)  # the latest roll_state messages
        node.create_subscription(RollState, "/roll_state", lambda m: states.append(m), qos_profile_sensor_data)
        profiles = node.create_publisher(DownstrokeProfile, "/downstroke_profile", RELIABLE_QOS)
        change = node.create_client(ChangeState, "/driver/change_state")
        if not change.wait_for_service(timeout_sec=20.0):
            raise RuntimeError("driver_node did not come up")
        for tid in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            change_state(node, change, tid)
        while profiles.get_subscription_count() == 0:
            rclpy.spin_once(node, timeout_sec=0.05)
        for phase, load in (("quiet", 0), (f"beside {n_load} CPU-bound processes", n_load)):
            with cpu_load(processes=load, seconds=30.0 + 1.5 * n_strokes):
                flown = _timing_phase(node, profiles, results, states, emu_conn, plans,
                                      first_id=1000 * (len(rows) + 1))
            answered = [r for r in flown if r is not None and r.status == "flown"]
            errors = [abs(r.flown_roll - r.predicted_roll) for r in answered]
            beyond = [abs(r.flown_roll - r.predicted_roll) > ABSOLUTE + RELATIVE * abs(r.predicted_roll)
                      for r in answered]
            rows.append((f"v{version}, {phase}", len(plans), len(answered), math.degrees(max(errors, default=math.nan)),
                         sum(not r.timing_ok for r in answered),
                         sum(b and r.timing_ok for b, r in zip(beyond, answered)), sum(beyond),
                         1e3 * max((r.max_setpoint_gap for r in answered), default=math.nan)))
        succeeded = True
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        rig.stop(succeeded=succeeded)
    return rows


def main_timing(n_strokes: int, n_load: int) -> int:
    rows = run_timing(n_strokes, n_load, version=3) + run_timing(n_strokes, n_load, version=2)
    print(f"driver_node (shipped defaults, rig backend, stream_rate {RATE:.0f} Hz) -> emulated rig (the planner's "
          f"model): planned strokes of 0.1 s, each from rest; load average {os.getloadavg()[0]:.2f} at the end")
    print(f"{'rig link, phase':<38}{'strokes':>8}{'flown':>6}{'worst err deg':>14}{'not timing_ok':>14}"
          f"{'beyond bound':>13}{'beyond, timing_ok':>18}{'worst gap ms':>13}")
    for phase, n, flown, worst, late, fooled, beyond, gap in rows:
        print(f"{phase:<38}{n:>8}{flown:>6}{worst:>14.3f}{late:>14}{beyond:>13}{fooled:>18}{gap:>13.1f}")
    print("  bound: 0.25 deg + 2 % of the prediction (the HIL roll test's); 'beyond, timing_ok' must be 0: a bent "
          "stroke reported as played on time")
    print("  v3: the rig plays each stroke on its own clock; v2 (the baseline): the driver streams it at 500 Hz")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=6.0, help="steady streaming time (and baseline), s")
    parser.add_argument("--profiles", type=int, default=40, help="profiles sent for the latency figures")
    parser.add_argument("--timing", action="store_true", help="the quiet and loaded stroke-timing run instead")
    parser.add_argument("--strokes", type=int, default=12, help="--timing: strokes per phase")
    parser.add_argument("--load", type=int, default=2, help="--timing: CPU-bound processes in the loaded phase")
    args = parser.parse_args(argv)
    executable = Path(sys.prefix) / "lib" / "rollflap_ros" / "driver_node"
    if not executable.exists():
        print(f"{executable} is not installed: run `make interfaces` first", file=sys.stderr)
        return 1
    if args.timing:
        return main_timing(args.strokes, args.load)
    stream_rows, latencies, n_published, driver_lat = run(args.seconds, args.profiles)
    load = os.getloadavg()
    print(f"driver_node streaming at {RATE:.0f} Hz to the emulated rig over a pty (1 Mbaud set; a pty ignores it), "
          f"{args.seconds:.0f} s; load average {load[0]:.2f} (machine's other work included)")
    print(f"{'what':<48}{'measured at':<22}{'rate Hz':>9}{'|T-2ms| p50':>13}{'p99 ms':>9}{'max ms':>9}")
    for what, where, rate, p50, p99, worst in stream_rows:
        p50s = f"{p50:.3f}" if math.isfinite(p50) else "-"
        print(f"{what:<48}{where:<22}{rate:>9.1f}{p50s:>13}{p99:>9.3f}{worst:>9.3f}")
    print("  (driver /diagnostics row: p99 column = median over windows of the window's p99, max = worst window)")
    print()
    print(f"{'profile latency':<48}{'n':>6}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}")
    p50, p99, worst = percentiles(latencies)
    print(f"{'publish -> first stroke setpoint at the rig':<48}{len(latencies):>6}{p50:>9.2f}{p99:>9.2f}{worst:>9.2f}"
          + (f"   ({n_published - len(latencies)} not matched)" if len(latencies) < n_published else ""))
    p50, p99, worst = percentiles(driver_lat)
    print(f"{'arrival at driver -> written (diag, max/1 s)':<48}{len(driver_lat):>6}{p50:>9.2f}{p99:>9.2f}"
          f"{worst:>9.2f}")
    print(f"  (a tick is {1e3 / RATE:.0f} ms: a profile waits up to one tick for the player to see it, and one more "
          "for settle_time to pass)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
