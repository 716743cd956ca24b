"""``rollflap identify`` on MCAP files written here with mcap-ros2-support's writer, and ``rollflap params``.

The recordings come from the independent eq.-6 truth of tests/model/test_identify.py (solve_ivp in the paper's ψ̈
form), with a 4096-counts-per-turn roll encoder, 0.03 deg noise, a roll bias and noisy wing feedback, written as
``rollflap_ros/msg/RollState`` with the package's own .msg text as schema.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest
import yaml

from rollflap_ros.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parent / "model"))
from test_identify import DEG, TRUE_BIAS, TRUE_C, TRUE_I, Move, measured, paper_flight, random_moves  # noqa: E402

VENV = Path(sys.prefix)
SEPARATOR = "=" * 80
HEADER = """builtin_interfaces/Time stamp
string frame_id"""
TIME = """int32 sec
uint32 nanosec"""
KEYS = ("c_star", "i_star", "c_star_ci95", "i_star_ci95", "roll_bias_deg", "residual_rms_deg", "n_strokes",
        "n_samples")


def roll_state_schema() -> str:
    """The RollState definition in ros2msg multi-definition form (as rosbag2 stores it)."""
    msg = (VENV / "share" / "rollflap_ros" / "msg" / "RollState.msg").read_text()
    return (f"{msg}\n{SEPARATOR}\nMSG: std_msgs/Header\n{HEADER}\n"
            f"{SEPARATOR}\nMSG: builtin_interfaces/Time\n{TIME}\n")


def write_mcap(path: Path, rec, *, topic: str = "/roll_state", stamped: bool = True, epoch_ns: int = 1_700_000_000
               * 10**9) -> None:
    """One RollState message per sample; header stamps on the sample clock (or zero), log times 0.3 ms later."""
    from mcap_ros2.writer import Writer

    with open(path, "wb") as stream:
        writer = Writer(stream)
        schema = writer.register_msgdef("rollflap_ros/msg/RollState", roll_state_schema())
        for k in range(rec.t.size):
            ns = epoch_ns + int(round(rec.t[k] * 1e9))
            stamp = {"sec": ns // 10**9, "nanosec": ns % 10**9} if stamped else {"sec": 0, "nanosec": 0}
            writer.write_message(topic, schema, {
                "header": {"stamp": stamp, "frame_id": "base_link"}, "roll": float(rec.roll[k]),
                "roll_rate": float(rec.roll_rate[k]), "wing_right": float(rec.wing_right[k]),
                "wing_left": float(rec.wing_left[k]), "source": "hardware"}, log_time=ns + 300_000, sequence=k)
        writer.finish()


@pytest.fixture(scope="module")
def truth():
    return paper_flight(random_moves(12, seed=31), c_star=TRUE_C, i_star=TRUE_I)


def _run(capsys, argv):
    status = main(argv)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_identify_json_and_parameter_file(tmp_path, capsys, truth):
    folder = tmp_path / "campaign"
    folder.mkdir()
    write_mcap(folder / "run.mcap", measured(truth, seed=32, rate=False))  # an encoder: roll_rate NaN
    params = tmp_path / "identified.yaml"
    status, out, err = _run(capsys, ["identify", str(folder), "--json", "--write-params", str(params),
                                     "--reference-duration", "0.1"])
    assert status == 0, err
    record = json.loads(out)
    assert set(KEYS) <= set(record)
    assert abs(record["c_star"] / TRUE_C - 1) < 0.03 and abs(record["i_star"] - TRUE_I) < 0.02
    for key in ("c_star_ci95", "i_star_ci95"):
        assert isinstance(record[key], list) and len(record[key]) == 2 and record[key][0] < record[key][1]
    assert record["c_star_ci95"][0] <= TRUE_C <= record["c_star_ci95"][1]
    assert record["roll_bias_deg"] == pytest.approx(math.degrees(TRUE_BIAS), abs=0.02)
    assert record["n_strokes"] == 12 and isinstance(record["n_samples"], int) and record["n_samples"] > 600
    assert 0.0 < record["residual_rms_deg"] < 0.1
    assert record["files"] == [str(folder / "run.mcap")] and record["u_star"] == 0.0

    # A parameter file the nodes load with --params-file: every value a float (rclpy refuses an int for a double).
    loaded = yaml.safe_load(params.read_text())
    values = loaded["/**"]["ros__parameters"]
    assert set(values) == {"c_star", "i_star", "u_star", "stroke_duration"}
    assert all(type(v) is float for v in values.values()), values
    assert values["c_star"] == pytest.approx(record["c_star"]) and values["stroke_duration"] == 0.1
    import rclpy
    from rclpy.parameter import Parameter, parameter_dict_from_yaml_file

    parsed = parameter_dict_from_yaml_file(str(params), use_wildcard=True)
    assert {Parameter.from_parameter_msg(m).type_ for m in parsed.values()} == {Parameter.Type.DOUBLE}
    # What the planner and the sim do with --params-file: declare the model parameters with their ranges.
    from rollflap_ros.ros_params import MODEL_PARAMS, declare

    context = rclpy.context.Context()
    rclpy.init(context=context, args=["--ros-args", "--params-file", str(params)])
    try:
        node = rclpy.create_node("planner", context=context)
        declared = declare(node, MODEL_PARAMS)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert {k: declared[k] for k in values} == values


def test_identify_table_several_files_and_log_time(tmp_path, capsys, truth):
    """Two files (each starting at its own t = 0), one with zero header stamps (log time used), a table."""
    half = truth["t"].size // 2
    for k, (sl, stamped) in enumerate(((slice(0, half), True), (slice(half, None), False))):
        part = {key: value[sl] for key, value in truth.items() if key != "stroke_end"}
        part["t"] = part["t"] - part["t"][0]
        write_mcap(tmp_path / f"part{k}.mcap", measured(part, seed=33 + k), stamped=stamped)
    status, out, err = _run(capsys, ["identify", str(tmp_path / "part0.mcap"), str(tmp_path / "part1.mcap")])
    assert status == 0, err
    assert "c_star" in out and "n_strokes" in out and "part1.mcap" in out
    rows = dict(line.split(None, 1) for line in out.splitlines() if line and not line.startswith("note"))
    assert abs(float(rows["c_star"]) / TRUE_C - 1) < 0.03
    assert int(rows["n_strokes"]) >= 11


def test_identify_namespaced_topic_and_errors(tmp_path, capsys, truth):
    path = tmp_path / "rig_a.mcap"
    write_mcap(path, measured(truth, seed=35), topic="/rig_a/roll_state")
    status, out, _ = _run(capsys, ["identify", str(path), "--json"])  # "roll_state" matches /rig_a/roll_state
    assert status == 0 and json.loads(out)["n_strokes"] == 12
    status, _, err = _run(capsys, ["identify", str(path), "--topic", "/roll_state"])
    assert status == 2 and "no '/roll_state' messages" in err
    status, _, err = _run(capsys, ["identify", str(tmp_path / "missing.mcap")])
    assert status == 2 and "missing.mcap" in err
    status, _, err = _run(capsys, ["identify", str(path), "--u-star", "1"])
    assert status == 2 and "--reference-duration" in err


def test_identify_undetermined_exits_2(tmp_path, capsys):
    """Symmetric strokes: exit status 2 and the reason on stderr; with --i-star the fit goes through."""
    moves = [Move(s * DEG, s * DEG, p, p) for s, p in ((50, 0.3), (90, 0.5), (130, 0.6), (70, 0.4))]
    rec = measured(paper_flight(moves, c_star=TRUE_C, i_star=TRUE_I, mode="rezero", initial_rate=6.0, rest=0.05),
                   seed=36)
    path = tmp_path / "symmetric.mcap"
    write_mcap(path, rec)
    status, _, err = _run(capsys, ["identify", str(path)])
    assert status == 2 and "I* is not determined" in err
    status, out, err = _run(capsys, ["identify", str(path), "--i-star", str(TRUE_I), "--json"])
    assert status == 0, err
    record = json.loads(out)
    assert record["i_star"] == TRUE_I and record["i_star_ci95"] is None and record["roll_bias_deg"] is None
    assert abs(record["c_star"] / TRUE_C - 1) < 0.03


def test_identify_fit_friction_writes_the_sims_friction(tmp_path, capsys):
    """--fit-friction on trials with hidden bearing friction (tests/model/test_identify_friction.py's solve_ivp truth):
    b and c in the JSON with their intervals, and in the parameter file as the sim's bearing_viscous/bearing_coulomb,
    which the sim declares and the planner ignores."""
    from test_identify_friction import TRUE_B, TRUE_COULOMB, friction_flight

    truth = friction_flight(random_moves(4, seed=41), c_star=TRUE_C, i_star=TRUE_I, viscous=TRUE_B,
                            coulomb=TRUE_COULOMB)
    path = tmp_path / "friction.mcap"
    write_mcap(path, measured(truth, seed=42))
    params = tmp_path / "identified.yaml"
    status, out, err = _run(capsys, ["identify", str(path), "--fit-friction", "--json", "--write-params", str(params),
                                     "--reference-duration", "0.1"])
    assert status == 0, err
    record = json.loads(out)
    assert abs(record["c_star"] / TRUE_C - 1) < 0.03 and abs(record["i_star"] - TRUE_I) < 0.02
    assert abs(record["bearing_viscous"] - TRUE_B) < 0.15 and abs(record["bearing_coulomb"] - TRUE_COULOMB) < 0.15
    for key, true in (("bearing_viscous", TRUE_B), ("bearing_coulomb", TRUE_COULOMB)):
        lo, hi = record[f"{key}_ci95"]
        assert lo <= true <= hi and record[f"{key}_se"] > 0.0
    assert record["fitted"][-2:] == ["bearing_viscous", "bearing_coulomb"]
    text = params.read_text()
    assert "# bearing friction" in text
    values = yaml.safe_load(text)["/**"]["ros__parameters"]
    assert set(values) == {"c_star", "i_star", "u_star", "stroke_duration", "bearing_viscous", "bearing_coulomb"}
    assert all(type(v) is float for v in values.values()), values
    assert values["bearing_viscous"] == pytest.approx(record["bearing_viscous"])
    assert values["bearing_coulomb"] == pytest.approx(record["bearing_coulomb"])
    # What the sim and the planner do with --params-file: the sim declares the friction and takes it, the planner
    # declares only the model and never sees it.
    import rclpy

    from rollflap_ros.ros_params import MODEL_PARAMS, declare
    from rollflap_ros.sim_node import SIM_PARAMS

    context = rclpy.context.Context()
    rclpy.init(context=context, args=["--ros-args", "--params-file", str(params)])
    try:
        sim = rclpy.create_node("sim", context=context)
        planner = rclpy.create_node("planner", context=context)
        simmed = declare(sim, SIM_PARAMS)
        planned = declare(planner, MODEL_PARAMS)
        assert not planner.has_parameter("bearing_viscous")
        sim.destroy_node()
        planner.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert {k: simmed[k] for k in values} == values
    assert {k: planned[k] for k in ("c_star", "i_star")} == {k: values[k] for k in ("c_star", "i_star")}

    # Without --fit-friction the file is the model alone (a fit that assumed no friction says nothing of the rig's).
    status, out, err = _run(capsys, ["identify", str(path), "--json", "--write-params", str(params)])
    assert status == 2 and "exists (give --overwrite to replace it)" in err  # the file of the fit above is kept
    status, out, err = _run(capsys, ["identify", str(path), "--json", "--write-params", str(params), "--overwrite"])
    assert status == 0, err
    assert set(yaml.safe_load(params.read_text())["/**"]["ros__parameters"]) == {
        "c_star", "i_star", "u_star", "stroke_duration"}
    record = json.loads(out)
    assert record["bearing_viscous"] == 0.0 and record["bearing_viscous_ci95"] is None


# ------------------------------------------------------------------------------------------------------ params

# docs/model.md §2: ρ = 1.2, c̄ = 0.08 m, s̄ = 0.3 m, I_b = 1e-3, I_w = 1e-4, V∞ = 2 m/s, t_f = 0.1 s
# → κ = 1.944e-4 kg m², C* = 0.1944, I* = 0.1, U = 0.6667.
PHYSICAL = ["--air-density", "1.2", "--mean-chord", "0.08", "--wing-length", "0.3", "--body-inertia", "1e-3",
            "--wing-inertia", "1e-4", "--airspeed", "2", "--stroke-duration", "0.1"]


def test_params_forward(capsys):
    status, out, err = _run(capsys, ["params", *PHYSICAL, "--json"])
    assert status == 0, err
    record = json.loads(out)
    assert record["kappa"] == pytest.approx(1.944e-4)
    assert record["c_star"] == pytest.approx(0.1944) and record["i_star"] == pytest.approx(0.1)
    assert record["u_star"] == pytest.approx(2 * 0.1 / 0.3)
    assert record["c_n0"] == 2.0 and record["assumed"] == ["c_n0"]
    assert "between the paper's fly" in record["paper_scale"]


def test_params_back_from_dimensionless(capsys):
    status, out, err = _run(capsys, ["params", "--c-star", "0.1944", "--i-star", "0.1", "--u", str(2 * 0.1 / 0.3),
                                     "--air-density", "1.2", "--mean-chord", "0.08", "--wing-length", "0.3",
                                     "--stroke-duration", "0.1", "--json"])
    assert status == 0, err
    record = json.loads(out)
    assert record["body_inertia"] == pytest.approx(1e-3) and record["wing_inertia"] == pytest.approx(1e-4)
    assert record["airspeed"] == pytest.approx(2.0)
    # The wing length a body inertia needs for a C* (a bird-scale C* = 1): s̄ = (8 C* I_b / (ρ C_N0 c̄))^¼.
    status, out, err = _run(capsys, ["params", "--c-star", "1", "--i-star", "0.05", "--air-density", "1.2",
                                     "--mean-chord", "0.08", "--body-inertia", "1e-3", "--json"])
    assert status == 0, err
    record = json.loads(out)
    assert record["wing_length"] == pytest.approx((8 * 1e-3 / (1.2 * 2 * 0.08)) ** 0.25)
    assert record["u_star"] == 0.0 and set(record["assumed"]) == {"c_n0", "airspeed", "stroke_duration"}
    assert record["paper_scale"].startswith("bird/bat scale")


def test_params_errors_and_table(capsys):
    status, _, err = _run(capsys, ["params", "--c-star", "1", "--air-density", "1.2"])
    assert status == 2 and "cannot determine" in err
    status, _, err = _run(capsys, ["params", *PHYSICAL, "--c-star", "0.5"])
    assert status == 2 and "contradict" in err and "c_star = 0.1944" in err
    status, out, err = _run(capsys, ["params", *PHYSICAL[:-2]])
    assert status == 0 and "stroke_duration" in out and "(default)" in out
    status, _, err = _run(capsys, ["params", "--air-density", "-1", "--mean-chord", "0.08"])
    assert status == 2 and "--air-density" in err


def test_a_roll_state_schema_without_roll_or_with_a_text_roll_is_refused_by_name(tmp_path, capsys):
    """A file whose own RollState definition lacks ``roll`` (or makes it a string) decodes; its samples do not."""
    from mcap_ros2.writer import Writer

    for definition, sample, field in (("float64 roll_rate\nfloat64 wing_right\nfloat64 wing_left", {}, "roll"),
                                      ("string roll\nfloat64 roll_rate\nfloat64 wing_right\nfloat64 wing_left",
                                       {"roll": "ninety"}, "roll")):
        path = tmp_path / "odd.mcap"
        with open(path, "wb") as stream:
            writer = Writer(stream)
            schema = writer.register_msgdef("rollflap_ros/msg/RollState", (
                f"std_msgs/Header header\n{definition}\n{SEPARATOR}\nMSG: std_msgs/Header\n{HEADER}\n"
                f"{SEPARATOR}\nMSG: builtin_interfaces/Time\n{TIME}\n"))
            for k in range(3):
                writer.write_message("/roll_state", schema, {
                    "header": {"stamp": {"sec": 1, "nanosec": k}, "frame_id": ""}, "roll_rate": 0.0,
                    "wing_right": 0.0, "wing_left": 0.0, **sample}, log_time=k)
            writer.finish()
        status, out, err = _run(capsys, ["identify", str(path)])
        assert status == 2 and f"messages have no number field '{field}'" in err and "Traceback" not in err
        assert "ninety" not in err


@pytest.mark.parametrize("target_exists", [False, True])
def test_write_params_never_writes_through_a_link(tmp_path, capsys, truth, target_exists):
    path = tmp_path / "run.mcap"
    write_mcap(path, measured(truth, seed=2))
    target = tmp_path / "elsewhere.yaml"
    if target_exists:
        target.write_text("precious")
    link = tmp_path / "params.yaml"
    link.symlink_to(target)
    for extra in ([], ["--overwrite"]):
        status, out, err = _run(capsys, ["identify", str(path), "--write-params", str(link), *extra])
        assert status == 2 and "is a symbolic link; refusing to write through or replace it" in err
    assert (target.read_text() == "precious") if target_exists else not target.exists()


def test_identify_says_how_many_recorded_strokes_were_not_timing_ok(tmp_path, capsys, truth):
    """Issue 21 item 3: the StrokeResults recorded beside /roll_state are counted, and the late ones named in a note
    (they stay in the fit: it is made from the measured wings and roll)."""
    from mcap_ros2.writer import Writer

    rec = measured(truth, seed=33, rate=False)
    path = tmp_path / "rig.mcap"
    write_mcap(path, rec)
    with_results = tmp_path / "with_results.mcap"
    with open(with_results, "wb") as stream:  # the same samples, and three results, one of them late
        writer = Writer(stream)
        schema = writer.register_msgdef("rollflap_ros/msg/RollState", roll_state_schema())
        results = writer.register_msgdef("rollflap_ros/msg/StrokeResult", "uint32 command_id\nbool timing_ok\n")
        epoch = 1_700_000_000 * 10**9
        for k in range(rec.t.size):
            ns = epoch + int(round(rec.t[k] * 1e9))
            writer.write_message("/roll_state", schema, {
                "header": {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": "base_link"},
                "roll": float(rec.roll[k]), "roll_rate": float(rec.roll_rate[k]),
                "wing_right": float(rec.wing_right[k]), "wing_left": float(rec.wing_left[k]),
                "source": "hardware"}, log_time=ns + 300_000, sequence=k)
        for k, on_time in enumerate((True, False, True)):
            writer.write_message("/stroke_result", results, {"command_id": k, "timing_ok": on_time},
                                 log_time=epoch + k * 10**9, sequence=k)
        writer.finish()
    status, out, _ = _run(capsys, ["identify", str(with_results), "--json"])
    record = json.loads(out)
    assert status == 0 and record["strokes_recorded"] == 3 and record["strokes_not_timing_ok"] == 1
    assert any("1 of 3 recorded strokes were not timing_ok" in note for note in record["notes"])
    status, out, _ = _run(capsys, ["identify", str(path), "--json"])  # none recorded: said as 0, no note
    record = json.loads(out)
    assert record["strokes_recorded"] == 0 and record["strokes_not_timing_ok"] == 0
    assert not any("timing_ok" in note for note in record["notes"])
