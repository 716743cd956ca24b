"""Hardware in the loop, the experiment loop of issue 10 on the emulated rig: campaign -> identify -> reload.

planner_node (assumes C* = 1, I* = 0) -> driver_node (lifecycle: configured, activated) -> pty -> the emulated rig
(:class:`~rollflap_ros.emulators.rig.RigEmulator` in a process of its own, hidden C* = 1.5, I* = 0.1, white noise of
NOISE rad on its roll encoder). ``rollflap campaign`` flies 20 strokes (6 roll requests through the planner, 4
open-loop shapes twice) and records /roll_state; ``rollflap identify`` must find C* within 3 % and I* within +-0.02;
a planner restarted with ``--params-file`` must leave at least 5x less median |final roll rate| on 6 roll strokes
from rest (the operator re-centres the body before each) than the mismatched one did. The campaign is the same
code as on the sim (tests/test_campaign_ros.py, run in
this process through ``rollflap_ros.cli.main``): it cannot tell which rig answers.

What the emulated rig adds over the sim, and why the tolerances still hold:

- **No re-centring.** Nothing puts the body back between trials (the campaign does not know it is a rig, and a real
  rig's body stays where it rolled): ψ and ψ̇ carry over from stroke to stroke, and the driver's flown roll is measured
  from each stroke's start. The driver holds each stroke's final pose (``watchdog_timeout`` 10 s, longer than a
  trial) and brings the wings back at its ``preposition_speed`` (3 rad/s) before the next stroke, so the return hardly
  rolls the body. Identification takes each window's roll as a free offset and its initial rate from the encoder
  (``rate_source`` "measured"), the returns included (slow wing motions, as informative on I* as any). The residual
  rate is compared on strokes from rest: a stroke planned from rest does not arrest a rate it starts on.
- **Servo playout.** The wings are the firmware's 8 ms setpoint playout (:class:`StreamServo`: straight lines between
  due setpoints, a late setpoint played from its arrival), not the planned kinematics; identification fits the
  *measured* wing angles of the telemetry, so what the servos did to the stroke is in the model's input, not in the
  residual.
- **Link timing.** /roll_state is one message per TELEMETRY frame (500 Hz), stamped with the time the frame describes:
  the rig's clock mapped onto the host's (:class:`~rollflap_ros.hardware.clock_map.ClockMap`), not the moment the
  driver got to it, so a busy host delays the messages but does not move their stamps. A long stall of the link
  splits a window rather than bending it (gaps of more than 5 median intervals).
- **Encoder noise** (added to the TELEMETRY roll, :func:`hil.support_hil._add_encoder_noise`): NOISE = 0.0005 rad
  (0.03 deg, about a 14-bit encoder's quantisation step), the level of the sim test.

Measured figures: docs/measurements.md ("Identification on the emulated rig"); ``-rP`` prints them.
Real device: not run here (a real rig's C* and I* are not known, which is the point of identifying them).
"""
from __future__ import annotations

import json
import math
import signal
import statistics
import time

import pytest
import yaml

from hil.driver_client import DriverClient, driver_args
from hil.support_hil import RigProcess
from rollflap_ros.cli import main
from rollflap_ros.msg import RollCommand
from support import REPO, installed_executable, wait_for_match

pytestmark = [pytest.mark.hil, pytest.mark.ros]
TRUE_C, TRUE_I, NOISE = 1.5, 0.1, 0.0005
CALIBRATION = str(REPO / "launch_scripts" / "calibration" / "rig.yaml")
STROKES = [{"sweep_right_deg": 60, "sweep_left_deg": 100, "peak_right": 0.4, "peak_left": 0.6},
           {"sweep_right_deg": 120, "sweep_left_deg": 80, "peak_right": 0.7, "peak_left": 0.3},
           {"sweep_right_deg": 40, "sweep_left_deg": 130, "peak_right": 0.5, "peak_left": 0.5},
           {"sweep_right_deg": 140, "sweep_left_deg": 70, "peak_right": 0.3, "peak_left": 0.6}]
ROLLS = [10, -20, 30, -35, 25, -10]
DRIVER = dict(backend="rig", baud=1000000, calibration_file=CALIBRATION, settle_time=0.2, watchdog_timeout=10.0,
              preposition_speed=3.0)


def planner(start_process, *args: str, name: str):
    return start_process([installed_executable("planner_node"), "--ros-args", "-p", "stroke_duration:=0.1", *args],
                         name=name)


def wait_for_planner(driver: DriverClient, publishers: int) -> None:
    """The planner's profiles reach the driver once its publisher matched: the driver counts the matched publishers
    (the planner, this client, the campaign's own) in /diagnostics."""
    assert wait_for_match(driver, driver.commands, subscriber="/planner", timeout=30.0)
    assert driver.wait(lambda: int(driver.diag_value("profile_publishers", "0")) >= publishers, 30.0), driver.diag()


def planner_answers(driver: DriverClient, *, first_id: int) -> None:
    """End to end: a small command is answered through the planner and the driver (a result, whatever it says), sent
    again under a new id every 3 s until one is. The graph's match counts can still include a planner just stopped
    (on Jazzy a command sent on them was lost in two of three runs); an answer cannot. One publisher's messages
    arrive in order, so once a probe is answered every earlier one was answered before it or lost before the match:
    none flies into the next measurement."""
    sent: list[int] = []
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        command_id = first_id + len(sent)
        sent.append(command_id)
        driver.commands.publish(RollCommand(id=command_id, roll_angle=math.radians(1.0), stroke_duration=0.1))
        if driver.result_for(command_id, 3.0) is not None:
            return
    raise AssertionError(("the planner does not answer", sent, driver.diag()))


def campaign(plan: dict, out, tmp_path, capsys) -> dict:
    path = tmp_path / f"{out.name}.yaml"
    path.write_text(yaml.safe_dump(plan))
    capsys.readouterr()
    handler = signal.getsignal(signal.SIGINT)
    status = main(["campaign", str(path), "--out", str(out), "--json", "--wait", "60"])
    captured = capsys.readouterr()
    assert status == 0, captured.out + captured.err
    assert signal.getsignal(signal.SIGINT) is handler
    return json.loads(captured.out)


def sampling(out) -> dict:
    """How regular the recorded /roll_state is: intervals [ms], republished frames, gaps of > 5 median intervals."""
    import numpy as np

    from rollflap_ros.cli_identify import read_recordings

    (rec,), _ = read_recordings(paths=[str(out)])
    dt = np.diff(rec.t)
    repeated = (np.diff(rec.roll) == 0) & (np.diff(rec.wing_right) == 0) & (np.diff(rec.wing_left) == 0)
    return {"samples": len(rec), "interval_ms_p50_p95_max": [round(float(x) * 1e3, 2) for x in (
        np.median(dt), np.percentile(dt, 95), dt.max())], "repeated_frames": round(float(repeated.mean()), 3),
        "gaps": int((dt > 5 * np.median(dt)).sum())}


def residual_rates(rig: RigProcess, driver: DriverClient, *, first_id: int) -> list[float]:
    """|final roll rate| [rad/s] of one stroke per ROLLS, each from a body at rest: the rig's operator re-centres it
    (roll and rate 0, wings untouched) before each command. On the never re-centred campaign a stroke starts on the
    rate the one before left, and a stroke planned from rest does not arrest it (issue 11's question), so the rate a
    plan leaves is measured here, from rest, before and after identification alike."""
    rates = []
    for k, roll_deg in enumerate(ROLLS):
        rig.recentre()
        command_id = first_id + k
        driver.commands.publish(RollCommand(id=command_id, roll_angle=math.radians(roll_deg), stroke_duration=0.1))
        result = driver.result_for(command_id, 30.0)
        assert result is not None and result.status == "flown", (result, driver.process.output()[-2000:], driver.diag())
        rates.append(abs(result.final_roll_rate))
    return rates


def test_campaign_on_the_emulated_rig_identifies_the_hidden_model_and_the_residual_rate_drops(
        ros_context, start_process, tmp_path, capsys):
    started = time.monotonic()
    rig = RigProcess(str(tmp_path / "rig-tty"), c_star=TRUE_C, i_star=TRUE_I, roll_noise=NOISE, noise_seed=11)
    driver = None
    try:
        mismatched = planner(start_process, "-p", "c_star:=1.0", "-p", "i_star:=0.0", name="planner")
        driver_proc = start_process(driver_args(port=rig.port, **DRIVER), name="driver")
        driver = DriverClient(ros_context, driver_proc)
        assert driver.transition("configure"), driver_proc.output()
        assert driver.transition("activate"), driver_proc.output()
        assert driver.wait(lambda: len(driver.states) > 0, 15.0), driver_proc.output()
        wait_for_planner(driver, 2)

        before_each = residual_rates(rig, driver, first_id=1000)
        out = tmp_path / "before"
        plan = {"roll_deg": ROLLS, "strokes": STROKES, "repeats": 2, "stroke_duration": 0.1, "rest": 0.3}
        before = campaign(plan, out, tmp_path, capsys)
        assert before["n_trials"] == before["n_flown"] == 20 and before["complete"], before["trials"]
        # What the recorder missed (best-effort state streams, a busy test process) is reported, not hidden; the fit
        # needs most strokes, not every sample (a gap splits a window).
        missed = before["recording_missed"]
        assert before["prediction_model"]["c_star"] == 1.0
        assert all(t["servo_model"] == "hardware" for t in before["trials"]), before["trials"]

        params = tmp_path / "identified.yaml"
        stream = sampling(out)
        status = main(["identify", str(out), "--json", "--write-params", str(params), "--reference-duration", "0.1"])
        captured = capsys.readouterr()
        assert status == 0, (captured.err, stream)
        fit = json.loads(captured.out)
        assert stream["repeated_frames"] <= 0.01, stream  # one /roll_state per TELEMETRY frame
        figures = {"roll_state": stream, "recording_missed": missed, **{k: fit[k] for k in (
            "c_star", "i_star", "c_star_ci95", "i_star_ci95", "residual_rms_deg", "n_strokes", "n_samples")}}

        mismatched.stop()
        # The stopped planner leaves the graph before its successor is waited for: while the graph still showed its
        # subscription and its publisher, the waits below passed on them, and the first command sent to the new
        # planner before it matched was lost (a Jazzy CI run: no StrokeResult in 30 s).
        assert driver.wait(lambda: not any(info.node_name == "planner" for info in
                                           driver.node.get_subscriptions_info_by_topic("/roll_command")), 30.0)
        planner(start_process, "--params-file", str(params), name="planner-identified")
        wait_for_planner(driver, 2)
        planner_answers(driver, first_id=1900)
        after_each = residual_rates(rig, driver, first_id=2000)
        before_rate, after_rate = statistics.median(before_each), statistics.median(after_each)
        figures.update(before_rate=before_rate, after_rate=after_rate, ratio=before_rate / after_rate,
                       before_each=[round(r, 4) for r in before_each], after_each=[round(r, 4) for r in after_each],
                       rig=rig.state(), elapsed_s=round(time.monotonic() - started, 1))
        print(f"\nHIL campaign figures: {json.dumps(figures)}")
    finally:
        # Closed whatever happened: a client node left in this process stays in the graph of the tests after it
        # (on Jazzy a context's shutdown does not take its nodes' participant down): two later tests once failed on it.
        if driver is not None:
            driver.transition("deactivate")
            driver.close()
        rig.stop()
    assert abs(fit["c_star"] / TRUE_C - 1) < 0.03, figures
    assert abs(fit["i_star"] - TRUE_I) < 0.02, figures
    assert fit["n_strokes"] >= 18, figures
    assert after_rate * 5 <= before_rate, figures
