"""``rollflap campaign`` over real DDS: the installed planner_node and sim_node in child processes, the campaign,
``rollflap identify`` on what it recorded.

Where no signal has to reach it, the campaign runs inside the pytest process (``rollflap_ros.cli.main``: the same
code as the installed command, its own rclpy default context next to the tests' own contexts, the signal handlers
put back afterwards); ``rollflap identify`` is pure and runs there too. A ``rollflap`` child takes about 10 s to
start on a loaded 2-core machine, which is most of what these tests used to take. The Ctrl-C test sends a real
SIGINT to the installed command in a child process, started at the same time as the nodes it waits for.

The sim hides its model (C* = 1.5, I* = 0.1, 0.03 deg roll noise) from a planner that assumes C* = 1, I* = 0. It runs
in fast mode (stamps are sim time, whatever the machine's load) with physics at 10 kHz: ten times the work per
published state, which keeps the states to what a recorder on a loaded 2-core machine takes without a loss (at 1 kHz
a fast sim out-publishes any Python recorder there and /roll_state arrives with gaps).
"""
from __future__ import annotations

import csv
import json
import math
import signal
import time
from pathlib import Path

import pytest
import yaml

from rollflap_ros.cli import main
from rollflap_ros.harness.node_process import package_prefix
from rollflap_ros.recording import RECORDING_METADATA, read_messages, read_parameters
from support import installed_executable, spin_until, wait_for_match

pytestmark = pytest.mark.ros
ROLLFLAP = str(package_prefix() / "bin" / "rollflap")
TRUE_C, TRUE_I, NOISE = 1.5, 0.1, 0.0005
SIM = ["-p", f"c_star:={TRUE_C}", "-p", f"i_star:={TRUE_I}", "-p", "time_mode:=fast", "-p", "physics_rate:=10000.0",
       "-p", f"roll_noise_stddev:={NOISE}", "-p", "noise_seed:=5"]
STROKES = [{"sweep_right_deg": 60, "sweep_left_deg": 100, "peak_right": 0.4, "peak_left": 0.6},
           {"sweep_right_deg": 120, "sweep_left_deg": 80, "peak_right": 0.7, "peak_left": 0.3},
           {"sweep_right_deg": 40, "sweep_left_deg": 130, "peak_right": 0.5, "peak_left": 0.5},
           {"sweep_right_deg": 140, "sweep_left_deg": 70, "peak_right": 0.3, "peak_left": 0.6}]
ROLLS = [10, -20, 30, -35, 25, -10]


def campaign(plan: dict, out: Path, tmp_path: Path, capsys, *extra: str) -> dict:
    """``rollflap campaign PLAN --out OUT --json ...`` in this process; its JSON document."""
    path = tmp_path / f"{out.name}.yaml"
    path.write_text(yaml.safe_dump(plan))
    capsys.readouterr()
    handler = signal.getsignal(signal.SIGINT)
    status = main(["campaign", str(path), "--out", str(out), "--json", "--wait", "60", *extra])
    captured = capsys.readouterr()
    assert status == 0, captured.out + captured.err
    assert "Traceback" not in captured.err
    assert signal.getsignal(signal.SIGINT) is handler  # the campaign put this process's Ctrl-C back
    return json.loads(captured.out)


def residual(document: dict) -> float:
    """Mean |final roll rate| [rad/s] of the flown roll trials."""
    rates = [abs(t["final_roll_rate"]) for t in document["trials"] if t["kind"] == "roll" and t["status"] == "flown"]
    assert rates
    return sum(rates) / len(rates)


def planner_reaches_the_rig(context, namespace: str = "") -> None:
    """Probe commands until one is flown: a started or restarted planner's profiles reach the sim only once its
    publisher has matched the sim's reader (a reliable message published before that is lost, and the campaign
    records its trial as a timeout: CI runs lost the first trial so, once after a restart and once at the start).
    The campaign waits for what it can see, its own matches; the planner's match with the rig it cannot see."""
    import rclpy

    from rollflap_ros.messages import RELIABLE_QOS
    from rollflap_ros.msg import RollCommand, StrokeResult

    node = rclpy.create_node("planner_probe", namespace=namespace or "/", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    results: list = []
    try:
        node.create_subscription(StrokeResult, "stroke_result", results.append, RELIABLE_QOS)
        commands = node.create_publisher(RollCommand, "roll_command", RELIABLE_QOS)
        for attempt in range(10):
            wait_for_match(node, commands, timeout=2.0)  # a planner just restarted: retried
            commands.publish(RollCommand(id=900 + attempt, roll_angle=math.radians(5.0), stroke_duration=0.1))
            # Any probe's result will do: on a loaded machine a stroke of the continuous sim (its wings brought back
            # to the start pose first, 1.8 s of sim time) outlasted 2 s, and the result of one probe came in the
            # next one's wait, which looked only for its own.
            if spin_until(node, lambda: any(900 <= r.command_id < 910 for r in results), timeout=2.0,
                          executor=executor):
                # The probes still queued fly first: wait for their results, so that the campaign's first trial
                # does not wait behind them.
                spin_until(node, lambda: {r.command_id for r in results} >= set(range(900, 901 + attempt)),
                           timeout=30.0, executor=executor)
                return
        raise AssertionError("the restarted planner's profiles never reached the sim")
    finally:
        executor.remove_node(node)
        node.destroy_node()


def test_mismatched_model_identified_from_a_campaign_and_the_residual_rate_drops(start_process, tmp_path, capsys,
                                                                                 ros_context):
    planner = start_process([installed_executable("planner_node"), "--ros-args", "-p", "c_star:=1.0"],
                            name="planner")
    start_process([installed_executable("sim_node"), "--ros-args", *SIM], name="sim")
    planner_reaches_the_rig(ros_context)
    out = tmp_path / "before"
    plan = {"roll_deg": ROLLS, "strokes": STROKES, "repeats": 2, "stroke_duration": 0.1, "rest": 0.2}
    before = campaign(plan, out, tmp_path, capsys)
    assert before["n_trials"] == before["n_flown"] == 20 and before["complete"]
    # /roll_state and /joint_states are best-effort sensor streams, and a fast sim publishes them faster than real
    # time: the in-process recorder of a busy test process can miss some (a CI run on a loaded machine missed 111 of
    # about 12,000 states; tests/test_recording.py requires none missed at real time). What was missed is reported,
    # and must stay a small part: the fit below needs most strokes, not every sample.
    missed = sum(before["recording_missed"].values())
    assert missed <= 0.02 * before["recorded_messages"], before["recording_missed"]
    assert before["prediction_model"]["c_star"] == 1.0 and before["prediction_model"]["source"].startswith("planner")
    trials = before["trials"]
    assert len({t["command_id"] for t in trials}) == 20
    assert [t["requested_roll_deg"] for t in trials[:6]] == ROLLS and trials[6]["requested_roll_deg"] is None
    for t in trials:  # the rig's results, the planner's (or the model's) predictions
        assert t["roll_error_deg"] == pytest.approx(t["flown_roll_deg"] - t["predicted_roll_deg"], abs=1e-9)
    # The folder: the recording (every result, the nodes' parameters), the plan as run, trials.csv, report.png.
    recording = out / "run-001.mcap"
    results = [m.msg for m in read_messages(recording, topics="/stroke_result")]
    assert sorted(r.command_id for r in results) == sorted(t["command_id"] for t in trials)
    parameters = read_parameters(recording)
    assert parameters["sim"]["c_star"] == "1.5" and parameters["planner"]["c_star"] == "1.0"
    document = yaml.safe_load((out / "plan.yaml").read_text())
    assert document["runs"][0]["parameters"]["sim"]["i_star"] == "0.1" and document["runs"][0]["stop"] == "complete"
    rows = list(csv.DictReader((out / "trials.csv").open()))
    assert [r["trial_id"] for r in rows] == [t["trial_id"] for t in trials]
    assert float(rows[3]["final_roll_rate"]) == trials[3]["final_roll_rate"]
    assert (out / "report.png").read_bytes()[:4] == b"\x89PNG"

    params = tmp_path / "identified.yaml"
    assert main(["identify", str(out), "--json", "--write-params", str(params), "--reference-duration", "0.1"]) == 0
    fit = json.loads(capsys.readouterr().out)
    assert abs(fit["c_star"] / TRUE_C - 1) < 0.03, fit
    assert abs(fit["i_star"] - TRUE_I) < 0.02, fit
    assert fit["n_strokes"] >= 18

    planner.stop()
    start_process([installed_executable("planner_node"), "--ros-args", "--params-file", str(params)],
                  name="planner-identified")
    planner_reaches_the_rig(ros_context)
    after = campaign({"roll_deg": ROLLS, "rest": 0.2}, tmp_path / "after", tmp_path, capsys)
    assert after["n_flown"] == 6
    assert after["prediction_model"] is not None
    before_rate, after_rate = residual(before), residual(after)
    assert after_rate * 5 <= before_rate, (before_rate, after_rate)


def _rows(path: Path) -> list[dict]:
    return list(csv.DictReader(path.open())) if path.exists() else []


def test_ctrl_c_keeps_what_was_flown_and_resume_finishes_without_repeating(ros_context, start_process, tmp_path,
                                                                           capsys):
    """A real SIGINT to the campaign process mid-plan (rig and campaign in /rig_c, by --ros-args): exit 130, a valid
    recording, every flown trial kept; --resume flies exactly the rest, into a second recording."""
    remap = ["-r", "__ns:=/rig_c"]
    plan = {"roll_deg": [10, -15, 20], "strokes": STROKES[:1], "repeats": 2, "rest": 0.3}
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(plan))
    out = tmp_path / "interrupted"
    # The planner's profiles reach the sim once its publisher has matched the sim's reader, which the campaign
    # cannot see (a loaded CI run recorded the first trial as a timeout, started with both): probed first.
    start_process([installed_executable("planner_node"), "--ros-args", *remap], name="planner")
    start_process([installed_executable("sim_node"), "--ros-args", "-p", "time_mode:=fast", *remap], name="sim")
    planner_reaches_the_rig(ros_context, namespace="/rig_c")
    args = [ROLLFLAP, "campaign", str(path), "--out", str(out), "--wait", "90", "--ros-args", *remap]
    run = start_process(args, name="campaign")
    deadline = time.monotonic() + 120.0
    while len(_rows(out / "trials.csv")) < 3 and time.monotonic() < deadline:
        assert run.proc.poll() is None, run.output()
        time.sleep(0.05)
    run.proc.send_signal(signal.SIGINT)
    assert run.proc.wait(timeout=60) == 130, run.output()
    output = run.output()
    assert "Traceback" not in output and "stopped by SIGINT" in output and "--resume" in output
    first = _rows(out / "trials.csv")
    assert 3 <= len(first) < 8 and all(r["status"] == "flown" for r in first), first
    assert f"{sum(r['status'] == 'flown' for r in first)} of 8 trials flown" in output
    from mcap.reader import make_reader

    with open(out / "run-001.mcap", "rb") as stream:  # finished: summary and the recorder's closing metadata
        reader = make_reader(stream)
        assert reader.get_summary() is not None
        meta = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
    assert meta[RECORDING_METADATA]["stop_reason"] == "SIGINT"
    assert meta[RECORDING_METADATA]["namespace"] == "/rig_c"
    flown_ids = {m.msg.command_id for m in read_messages(out / "run-001.mcap", topics="/rig_c/stroke_result")}
    assert {int(r["command_id"]) for r in first} <= flown_ids

    changed = tmp_path / "changed.yaml"
    changed.write_text(yaml.safe_dump({**plan, "repeats": 4}))
    assert main(["campaign", str(changed), "--out", str(out), "--resume"]) == 2  # refused before any DDS
    assert "changed: repeats" in capsys.readouterr().err

    document = campaign(plan, out, tmp_path, capsys, "--resume", "--ros-args", *remap)
    assert document["complete"] and document["n_flown"] == 8 and document["run"] == 2
    assert document["n_this_run"] == 8 - len(first)
    rows = _rows(out / "trials.csv")
    ids = [r["trial_id"] for r in rows]
    assert len(ids) == len(set(ids)) == 8
    assert [r for r in rows if r["run"] == "1"] == first  # run 1's rows untouched
    assert len({r["command_id"] for r in rows}) == 8
    resumed = {m.msg.command_id for m in read_messages(out / "run-002.mcap", topics="/rig_c/stroke_result")}
    assert {int(r["command_id"]) for r in rows if r["run"] == "2"} <= resumed
    assert not ({int(r["command_id"]) for r in first} & resumed)  # nothing of run 1 flown again
    runs = yaml.safe_load((out / "plan.yaml").read_text())["runs"]
    assert [r["stop"] for r in runs] == ["SIGINT", "complete"]


def test_a_rig_that_never_answers_gives_timeout_rows(ros_context, tmp_path, capsys):
    """A node that looks like a rig (reads downstroke_profile, publishes stroke_result) but never answers: the trial
    is recorded as a timeout, with the reason, not dropped. The silent rig spins in a thread of its own context while
    the campaign runs in this process."""
    import threading

    import rclpy

    from rollflap_ros.messages import RELIABLE_QOS
    from rollflap_ros.msg import DownstrokeProfile, StrokeResult

    node = rclpy.create_node("silent_rig", namespace="/rig_silent", context=ros_context)
    seen = []
    node.create_subscription(DownstrokeProfile, "downstroke_profile", seen.append, RELIABLE_QOS)
    node.create_publisher(StrokeResult, "stroke_result", RELIABLE_QOS)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    done = threading.Event()

    def spin() -> None:
        while not done.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        document = campaign({"strokes": STROKES[:2], "rest": 0.0, "model": {"c_star": 1.2}}, tmp_path / "silent",
                            tmp_path, capsys, "--timeout", "1", "--namespace", "/rig_silent")
        deadline = time.monotonic() + 10.0  # what DDS delivered before the campaign closed, taken by the spinner
        while len(seen) < len(document["trials"]) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        done.set()
        spinner.join(5.0)
        node.destroy_node()
    assert [t["status"] for t in document["trials"]] == ["timeout", "timeout"]
    assert "no StrokeResult from the rig within 1 s" in document["trials"][0]["reason"]
    assert document["prediction_model"]["source"] == "plan" and document["n_flown"] == 0
    assert sorted(m.command_id for m in seen) == sorted(t["command_id"] for t in document["trials"])
    assert all(math.isfinite(t["predicted_roll_deg"]) for t in document["trials"])
