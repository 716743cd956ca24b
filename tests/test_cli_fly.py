"""``rollflap fly`` against the installed planner, a continuous sim and the controller, over real DDS.

The Ctrl-C case runs the installed ``rollflap`` in a child process (a real SIGINT), started together with the nodes
it waits for (one start-up time, not two); the JSON case runs ``rollflap_ros.cli.main`` in the pytest process, its
own rclpy context next to none of the tests'. Usage errors and a missing controller need no nodes.
"""
from __future__ import annotations

import json
import math
import signal
import time

import pytest

from rollflap_ros.cli import main
from rollflap_ros.harness.node_process import package_prefix
from support import installed_executable

pytestmark = pytest.mark.ros
ROLLFLAP = str(package_prefix() / "bin" / "rollflap")
SIM = ["-p", "trial_from_rest:=false", "-p", "c_star:=1.5", "-p", "i_star:=0.1", "-p", "time_mode:=fast",
       "-p", "physics_rate:=10000.0"]
# The planner and the controller start from the sim's own model: this file checks the client, not the adaptation
# (tests/test_controller_node.py does), and a goal flown with the right model needs fewer strokes and less time.
MODEL = ["-p", "c_star:=1.5", "-p", "i_star:=0.1"]


def _lines(capsys) -> list[dict]:
    return [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]


def test_ctrl_c_cancels_the_goal_after_its_stroke_and_exits_130_then_a_goal_is_flown_with_json_lines(
        start_process, capsys):
    remap = ["-r", "__ns:=/fly"]
    fly = start_process([ROLLFLAP, "fly", "--roll-deg", "120", "--relative", "--timeout", "90", "--namespace", "/fly"],
                        name="fly")
    start_process([installed_executable("planner_node"), "--ros-args", *remap, *MODEL], name="planner")
    start_process([installed_executable("sim_node"), "--ros-args", *SIM, *remap], name="sim")
    # Started together, the goal may reach the controller before the sim's first roll_state: it waits up to 15 s for
    # one (the node's default of 2 s once aborted the goal on a loaded machine).
    controller = start_process([installed_executable("controller_node"), "--ros-args", *remap, *MODEL,
                                "-p", "roll_state_timeout:=15.0"], name="controller")
    deadline = time.monotonic() + 120.0
    while "stroke 1:" not in fly.output() and time.monotonic() < deadline:
        assert fly.proc.poll() is None, fly.output() + controller.output()
        time.sleep(0.05)
    fly.proc.send_signal(signal.SIGINT)
    assert fly.proc.wait(timeout=60) == 130, fly.output()
    text = fly.output()
    assert "Traceback" not in text, text
    # One line per stroke's feedback in degrees, then the result: canceled after the stroke in the air.
    assert "deg" in text.split("stroke 1:")[1].splitlines()[0]
    last = text.strip().splitlines()[-1]
    assert last.startswith("canceled: canceled;") and "after 1 strokes" in last, text

    capsys.readouterr()
    status = main(["fly", "--roll-deg", "20", "--relative", "--json", "--namespace", "/fly", "--timeout", "60"])
    records = _lines(capsys)
    assert status == 0, (records, controller.output())
    *feedback, result = records
    assert result["status"] == "succeeded" and result["success"] and result["reason"] == "reached", records
    assert [r["stroke"] for r in feedback] == list(range(1, result["strokes"] + 1)) and feedback
    assert set(feedback[0]) == {"stroke", "roll_deg", "roll_rate", "error_deg", "predicted_roll_deg",
                                "c_star_estimate", "i_star_estimate"}
    assert abs(result["error_deg"]) <= 0.5
    target = feedback[-1]["roll_deg"] + feedback[-1]["error_deg"]  # every error is from the same target
    assert result["roll_deg"] + result["error_deg"] == pytest.approx(target, abs=1e-6)


@pytest.mark.parametrize("flags, words", [
    (["--roll-deg", "nan"], "--roll-deg"),
    (["--roll-deg", "10", "--tolerance-deg", "-1"], "--tolerance-deg"),
    (["--roll-deg", "10", "--max-strokes", "-1"], "--max-strokes"),
    (["--roll-deg", "10", "--stroke-duration", "20"], "--stroke-duration"),
    (["--roll-deg", "10", "--timeout", "0"], "--timeout"),
])
def test_bad_arguments_exit_2_with_the_reason_before_any_dds(flags, words, capsys):
    assert main(["fly", *flags]) == 2
    assert words in capsys.readouterr().err


def test_no_controller_exits_1_with_a_reason(capsys):
    started = time.monotonic()
    assert main(["fly", "--roll-deg", "10", "--namespace", "/nobody_flies_here", "--timeout", "1"]) == 1
    assert time.monotonic() - started < 10.0
    err = capsys.readouterr().err
    assert "no FlyRoll server at /nobody_flies_here/fly_roll" in err, err


def test_usage_without_the_roll_is_an_argparse_error():
    with pytest.raises(SystemExit) as exit_info:
        main(["fly"])
    assert exit_info.value.code == 2


def test_json_records_convert_angles_to_degrees_and_keep_the_rate_in_rad_per_s():
    from rollflap_ros.action import FlyRoll
    from rollflap_ros.cli_fly import feedback_record, result_record

    record = feedback_record(FlyRoll.Feedback(stroke=2, roll=math.pi / 6, roll_rate=0.25, error=-math.pi / 180,
                                              predicted_roll=math.pi / 4, c_star_estimate=1.5, i_star_estimate=0.1))
    assert record == pytest.approx({"stroke": 2, "roll_deg": 30.0, "roll_rate": 0.25, "error_deg": -1.0,
                                    "predicted_roll_deg": 45.0, "c_star_estimate": 1.5, "i_star_estimate": 0.1})
    done = result_record(FlyRoll.Result(success=True, roll=math.pi / 2, error=0.0, strokes=3, reason="reached"),
                         status="succeeded")
    assert done == {"status": "succeeded", "success": True, "roll_deg": pytest.approx(90.0), "error_deg": 0.0,
                    "strokes": 3, "reason": "reached"}
