"""Numbers at the human edge: every numeric flag of ``rollflap`` refuses what leaves its range, with exit status 2.

NaN, ±inf, 1e308, text that is no number and a value just out of the flag's range (the model's ranges, the nodes'
parameter ranges): ``main`` returns 2 and stderr names the flag and the range, before the subcommand runs (the ROS
subcommands are only parsed here; nothing starts a node). ``rollflap params`` also refuses values whose C*, I*, U or
t_f overflow or leave the model's ranges. Valid values, the range ends included, still go through.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rollflap_ros.cli import build_parser, main
from support import REPO

BASE = {
    "simulate": ["simulate", "--sweep-right-deg", "30", "--sweep-left-deg", "20", "--peak-right", "0.5",
                 "--peak-left", "0.5"],
    "solve": ["solve", "--sweep-right-deg", "30", "--sweep-left-deg", "20"],
    "map": ["map", "--resolution-deg", "20"],
    "plan": ["plan", "--roll-deg", "10"],
    "command": ["command", "--roll-deg", "10"],
    "fly": ["fly", "--roll-deg", "10"],
    "record": ["record", "--out", "never-written.mcap"],
    "campaign": ["campaign", "plan.yaml", "--out", "never-made"],
    "identify": ["identify", "never-read.mcap"],
    "params": ["params"],
}
MODEL = [("--c-star", "0", "1e3", "0.001", "[0.001, 100]"), ("--i-star", "-1", "11", "10", "[0, 10]"),
         ("--u", "-1", "51", "50", "[0, 50]")]
SWEEPS = [("--sweep-right-deg", "-1", "181", "180", "[0, 180] deg"),
          ("--sweep-left-deg", "-1", "181", "0", "[0, 180] deg")]
PEAK_MIN = ("--peak-min", "-0.1", "0.5", "0.49", "[0, 0.5)")
# subcommand, flag, a value below its range (or meaningless there), one above, a valid one, the range as printed.
FLAGS = [
    *[("simulate", *flag) for flag in MODEL + SWEEPS],
    ("simulate", "--peak-right", "-0.1", "1.5", "1", "[0, 1]"),
    ("simulate", "--peak-left", "-0.1", "1.5", "0", "[0, 1]"),
    *[("solve", *flag) for flag in MODEL + SWEEPS + [PEAK_MIN]],
    *[("map", *flag) for flag in MODEL + [PEAK_MIN]],
    ("map", "--resolution-deg", "0.01", "181", "30", "[0.1, 180] deg"),
    ("map", "--max-sweep-deg", "0", "181", "180", "(0, 180] deg"),
    ("plan", "--roll-deg", "-181", "181", "-180", "[-180, 180] deg"),
    *[("plan", *flag) for flag in MODEL],
    ("plan", "--stroke-duration", "0", "11", "10", "[0.005, 10] s"),
    ("plan", "--max-sweep-deg", "0", "181", "180", "(0, 180] deg"),
    ("plan", "--peak-time-min", "-0.1", "0.5", "0", "[0, 0.5)"),
    ("plan", "--nominal-sweep-deg", "0", "181", "90", "(0, 180] deg"),
    ("command", "--roll-deg", "-181", "181", "180", "[-180, 180] deg"),
    ("command", "--stroke-duration", "0.001", "11", "0", "0 or within [0.005, 10] s"),
    ("command", "--timeout", "0", "3601", "3600", "(0, 3600] s"),
    ("command", "--rig-timeout", "-1", "3601", "0", "[0, 3600] s"),
    ("fly", "--roll-deg", "-3601", "3601", "-720", "[-3600, 3600] deg"),
    ("fly", "--tolerance-deg", "-1", "181", "0.5", "0 or within [5.72958e-05, 180] deg"),
    ("fly", "--max-strokes", "-1", "10001", "10000", "0 or an integer within [1, 10000]"),
    ("fly", "--stroke-duration", "0.001", "11", "0.005", "0 or within [0.005, 10] s"),
    ("fly", "--timeout", "0", "3601", "0.5", "(0, 3600] s"),
    ("record", "--duration", "0", "1e6", "60", "(0, 604800] s"),
    ("campaign", "--timeout", "0", "3601", "10", "(0, 3600] s"),
    ("campaign", "--wait", "-1", "3601", "20", "(0, 3600] s"),
    ("identify", "--u-star", "-1", "51", "1", "[0, 50]"),
    ("identify", "--reference-duration", "0", "11", "0.1", "[0.005, 10] s"),
    ("identify", "--i-star", "-1", "11", "0.1", "[0, 10]"),
    ("params", "--air-density", "0", None, "1.2", "finite and > 0 kg/m^3"),
    ("params", "--mean-chord", "0", None, "0.08", "finite and > 0 m"),
    ("params", "--wing-length", "-1", None, "0.3", "finite and > 0 m"),
    ("params", "--body-inertia", "0", None, "1e-3", "finite and > 0 kg m^2"),
    ("params", "--wing-inertia", "-1e-9", None, "0", "finite and >= 0 kg m^2"),
    ("params", "--airspeed", "-1", None, "0", "finite and >= 0 m/s"),
    ("params", "--stroke-duration", "0", "11", "0.1", "[0.005, 10] s"),
    ("params", "--c-n0", "0", None, "2", "finite and > 0"),
    ("params", "--c-star", "0", "1e3", "100", "[0.001, 100]"),
    ("params", "--i-star", "-1", "11", "0", "[0, 10]"),
    ("params", "--u", "-1", "51", "0.5", "[0, 50]"),
    ("params", "--u-star", "-1", "51", "0.5", "[0, 50]"),
]
NOT_NUMBERS = ("nan", "inf", "-inf", "1e308", "-1e308", "1e400", "abc", "")
# A flag with no upper bound (a physical value of `params`) takes 1e308: what it makes is checked, further down.
BAD = [(command, flag, value, shown) for command, flag, low, high, _, shown in FLAGS
       for value in (*NOT_NUMBERS, low, *([high] if high else [])) if high or value != "1e308"]


def _numeric_flags() -> set[tuple[str, str]]:
    """(subcommand, option string) of every flag that takes a number: the ranged ones and any left on type=float/int."""
    parser = build_parser()
    found = set()
    for command, sub in parser._subparsers._group_actions[0].choices.items():
        for action in sub._actions:
            if type(action).__name__ == "Ranged" or action.type in (float, int):
                found.update((command, option) for option in action.option_strings)
    return found


def test_every_numeric_flag_is_ranged_and_tried_here():
    parser = build_parser()
    for sub in parser._subparsers._group_actions[0].choices.values():
        assert not [a.option_strings for a in sub._actions if a.type in (float, int)], sub.prog
    assert _numeric_flags() == {(command, flag) for command, flag, *_ in FLAGS}


@pytest.mark.parametrize("command, flag, value, shown", BAD)
def test_a_bad_number_exits_2_naming_the_flag_and_its_range(command, flag, value, shown, capsys):
    assert main([*BASE[command], f"{flag}={value}"]) == 2
    captured = capsys.readouterr()
    line = captured.err.strip()
    assert line.startswith(f"rollflap {command}: {flag} must be ") and line.endswith(f"{shown}, got {value!r}"), line
    assert "\n" not in line  # the reason alone, no traceback
    assert captured.out == ""


@pytest.mark.parametrize("command, flag, valid", [(command, flag, valid) for command, flag, _, _, valid, _ in FLAGS])
def test_a_valid_number_is_parsed(command, flag, valid):
    args = build_parser().parse_args([*BASE[command], flag, valid])
    dest = {"--u-star": "u_star"}.get(flag, "u_star" if (command, flag) == ("params", "--u") else
                                      flag.lstrip("-").replace("-", "_"))
    value = getattr(args, dest)
    value = value[0] if isinstance(value, list) else value
    assert value == float(valid) and type(value) is (int if flag == "--max-strokes" else float)


def test_a_negative_infinity_after_a_space_is_an_argparse_usage_error(capsys):
    """``--timeout -inf`` does not look like a number to argparse (it takes it for an option): still exit 2."""
    with pytest.raises(SystemExit) as stop:
        main([*BASE["fly"], "--timeout", "-inf"])
    assert stop.value.code == 2
    assert "--timeout" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["fly", "--roll-deg=nan"], ["command", "--roll-deg", "1", "--timeout=0"],
                                  ["record", "--out", "x.mcap", "--duration=inf"],
                                  ["campaign", "p.yaml", "--out", "c", "--wait=1e308"]])
def test_the_ros_subcommands_refuse_before_rclpy_is_imported(argv):
    probe = ("import sys; from rollflap_ros.cli import main; status = main(sys.argv[1:]); "
             "print('rclpy' in sys.modules); sys.exit(status)")
    done = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert done.returncode == 2 and done.stdout.strip() == "False", done.stdout + done.stderr
    assert argv[-1].split("=")[0] in done.stderr and "must be" in done.stderr


# ----------------------------------------------------------------------------------------------------- params

PHYSICAL = ["--air-density", "1.2", "--mean-chord", "0.08", "--body-inertia", "1e-3", "--wing-inertia", "1e-4"]
RANGES = "C* within [0.001, 100], I* within [0, 10], U within [0, 50] and t_f within [0.005, 10] s"


def test_the_issue_s_two_commands_exit_2_with_the_range_and_no_traceback():
    """Issue 25: ``--wing-length 1e100`` was an OverflowError traceback, ``--airspeed 1e308`` printed U = 3.3e307."""
    for flags, words in ((["--wing-length", "1e100"], RANGES),
                         (["--wing-length", "0.3", "--airspeed", "1e308"], "u_star (U = V_inf t_f / s) must be within "
                                                                          "[0, 50], got 3.3")):
        done = subprocess.run([sys.executable, "-m", "rollflap_ros", "params", *PHYSICAL, *flags],
                              capture_output=True, text=True, timeout=120, cwd=REPO)
        assert done.returncode == 2, done.stdout + done.stderr
        assert words in done.stderr and "Traceback" not in done.stderr and done.stdout == "", done.stderr


@pytest.mark.parametrize("flags, words", [
    (["--wing-length", "1e100"], f"overflow a float; they must make {RANGES}"),  # s**4 raises OverflowError
    (["--wing-length", "1e60"], "c_star (C* = rho C_N0 c s^4 / (8 I_b)) must be within [0.001, 100], got 2."),
    (["--wing-length", "1e-100"], f"(c_star must be finite and > 0, got 0.0); they must make {RANGES}"),  # underflow
    (["--wing-length", "0.3", "--airspeed", "1e308"], "u_star (U = V_inf t_f / s) must be within [0, 50], got 3.3"),
    (["--wing-length", "0.3", "--air-density=1e308", "--mean-chord=1e308"],  # the product overflows to inf
     f"(c_star must be finite and > 0, got inf); they must make {RANGES}"),
    (["--u", "1e-300", "--airspeed", "1e10", "--stroke-duration", "10"],  # s = V t_f / U overflows to inf
     f"(wing_length must be finite and > 0, got inf); they must make {RANGES}"),
    (["--u", "0.5", "--airspeed", "1e-3", "--wing-length", "0.3"], "stroke_duration must be within [0.005, 10] s"),
    (["--u", "0", "--airspeed", "1", "--wing-length", "0.3"], "(stroke_duration must be finite and > 0, got 0.0)"),
    (["--wing-length", "0.3", "--wing-inertia", "0.1"], "i_star (I* = I_w / I_b) must be within [0, 10], got 100"),
])
def test_params_refuses_values_whose_c_i_u_or_t_f_leave_the_model_s_ranges(flags, words, capsys):
    assert main(["params", *PHYSICAL, *flags]) == 2
    captured = capsys.readouterr()
    assert words in captured.err and captured.err.startswith("rollflap params: "), captured.err
    assert captured.out == ""


@pytest.mark.parametrize("flag, words", [
    ("--air-density", "c_star must be finite and > 0, got inf"), ("--mean-chord", "c_star must be finite and > 0"),
    ("--wing-length", "overflow a float"), ("--body-inertia", "must be within [0.001, 100], got 1.944e-312"),
    ("--wing-inertia", "i_star must be finite and >= 0, got inf"), ("--airspeed", "must be within [0, 50], got 3.3"),
    ("--c-n0", "must be within [0.001, 100], got 9.72e+306"),
])
def test_params_refuses_1e308_for_any_physical_value_by_what_it_makes(flag, words, capsys):
    assert main(["params", *PHYSICAL, "--wing-length", "0.3", f"{flag}=1e308"]) == 2
    err = capsys.readouterr().err
    assert words in err and "within [0" in err, err  # the range


def test_params_still_converts_valid_values_at_the_range_ends(capsys):
    assert main(["params", *PHYSICAL, "--wing-length", "0.3", "--airspeed", "2", "--stroke-duration", "0.1",
                 "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["c_star"] == pytest.approx(0.1944) and record["u_star"] == pytest.approx(2 * 0.1 / 0.3)
    assert main(["params", "--c-star", "100", "--i-star", "10", "--u", "50", "--air-density", "1.2",
                 "--mean-chord", "0.08", "--wing-length", "0.3", "--stroke-duration", "10", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert (record["c_star"], record["i_star"], record["u_star"]) == pytest.approx((100.0, 10.0, 50.0))


def test_the_model_subcommands_still_run_on_valid_values(capsys):
    assert main([*BASE["simulate"], "--c-star", "0.001", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["c_star"] == 0.001
    assert main(["solve", "--sweep-right-deg", "80", "--sweep-left-deg", "90", "--peak-min", "0.05", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["feasible"]
    assert main(["plan", "--range", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["reachable_max_deg"] == pytest.approx(63.8, abs=0.1)


@pytest.mark.parametrize("backend, args, words", [
    ("rig", ["--c-star", "nan"], "--c-star must be within [0.001, 100], got nan"),
    ("rig", ["--c-star", "1e308"], "--c-star must be within [0.001, 100]"),
    ("rig", ["--i-star", "-1"], "--i-star must be within [0, 10]"),
    ("rig", ["--u-star", "inf"], "--u-star must be within [0, 50]"),
    ("rig", ["--stroke-duration", "0"], "--stroke-duration must be within [0.005, 10] s"),
    ("rig", ["--telemetry-rate", "-5"], "--telemetry-rate must be within [1, 1000] Hz"),
    ("maestro", ["--serial-timeout", "inf"], "--serial-timeout must be within [0, 3600] s"),
    ("dynamixel", ["--ids", "1", "1"], "--ids must be different IDs"),
    ("dynamixel", ["--ids", "999"], "--ids must be within [0, 252]"),
])
def test_emulate_refuses_each_out_of_range_flag_before_it_serves(backend, args, words, capsys):
    """The emulators parse their own flags (``rollflap emulate --backend X -- ...``): checked before a pty exists."""
    assert main(["emulate", "--backend", backend, "--", *args]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err, err
