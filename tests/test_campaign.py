"""The pure part of ``rollflap campaign`` (rollflap_ros/campaign.py): plan validation, trial ids, resume
bookkeeping, the CSV and JSON records, the report figure; and the CLI's refusals (exit status 2) before any DDS."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from rollflap_ros.campaign import (CSV_FIELDS, FLOWN, TIMEOUT, OpenLoopStroke, PlanError, TrialRecord,
                                   folder_state, load_plan, open_loop_plan, parse_plan, pending_trials,
                                   read_trials_csv, report_figure, summary_record, trials_of, write_plan_file,
                                   write_trials_csv)
from rollflap_ros.cli import main
from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.params import ModelParams

STROKE = {"sweep_right_deg": 60, "sweep_left_deg": 100, "peak_right": 0.4, "peak_left": 0.6}
PLAN = {"roll_deg": [10, -20], "strokes": [STROKE], "repeats": 2, "stroke_duration": 0.1, "rest": 0.3}


def test_defaults_and_normalised_form():
    plan = parse_plan(data={"roll_deg": [5]})
    assert plan.to_dict() == {"roll_deg": [5.0], "strokes": [], "repeats": 1, "stroke_duration": 0.1, "rest": 0.5,
                              "profile": "triangular", "model": None}
    # The same plan written differently has the same fingerprint; another plan another one.
    same = parse_plan(data={"rest": 0.5, "roll_deg": [5.0], "repeats": 1.0, "strokes": None})
    assert same.fingerprint == plan.fingerprint
    assert parse_plan(data={"roll_deg": [5.0001]}).fingerprint != plan.fingerprint
    full = parse_plan(data={**PLAN, "model": {"c_star": 2}})
    assert full.model == {"c_star": 2.0, "i_star": 0.0, "u_star": 0.0} and full.n_trials == 6


@pytest.mark.parametrize("data, message", [
    (None, "is empty"),
    ([1, 2], "must be a mapping"),
    ({"roll_deg": []}, "has no trial"),
    ({"roll_deg": [10], "repeat": 2}, r"unknown key\(s\) repeat; the keys are roll_deg"),
    ({"roll_deg": [float("nan")]}, r"roll_deg\[0\] must be a finite number"),
    ({"roll_deg": [10, float("inf")]}, r"roll_deg\[1\] must be a finite number"),
    ({"roll_deg": [1e308]}, r"roll_deg\[0\] must be within \[-180, 180\] deg"),
    ({"roll_deg": ["ten"]}, r"roll_deg\[0\] must be a number"),
    ({"roll_deg": [True]}, r"roll_deg\[0\] must be a number"),
    ({"roll_deg": 10}, "roll_deg must be a list"),
    ({"roll_deg": [10], "repeats": 0}, r"repeats must be within \[1, 10000\]"),
    ({"roll_deg": [10], "repeats": 1e9}, r"repeats must be within"),
    ({"roll_deg": [10], "repeats": 2.5}, "repeats must be a whole number"),
    ({"roll_deg": [10] * 200, "repeats": 1000}, "200000 trials"),
    ({"roll_deg": [10], "stroke_duration": 0}, r"stroke_duration must be within \[0.005, 10\] s"),
    ({"roll_deg": [10], "stroke_duration": float("nan")}, "stroke_duration must be a finite number"),
    ({"roll_deg": [10], "rest": -1}, r"rest must be within \[0, 3600\] s"),
    ({"roll_deg": [10], "profile": "square"}, "profile must be one of triangular, smooth"),
    ({"strokes": [{**STROKE, "peak_left": 1.5}]}, r"strokes\[0\].peak_left must be within \[0, 1\]"),
    ({"strokes": [{**STROKE, "sweep_right_deg": 181}]}, r"strokes\[0\].sweep_right_deg must be within \[0, 180\]"),
    ({"strokes": [STROKE, {"sweep_right_deg": 60}]}, r"strokes\[1\]: missing key\(s\) sweep_left_deg"),
    ({"strokes": [{**STROKE, "sweep": 1}]}, r"strokes\[0\]: unknown key\(s\) sweep"),
    ({"strokes": [[60, 100, 0.4, 0.6]]}, r"strokes\[0\] must be a mapping"),
    ({"roll_deg": [10], "model": {"c_star": 0}}, r"model.c_star must be within \[0.001, 100\]"),
    ({"roll_deg": [10], "model": {"C": 1}}, r"model: unknown key\(s\) C"),
])
def test_bad_plans_are_refused_with_the_key_named(data, message):
    with pytest.raises(PlanError, match=message):
        parse_plan(data=data)


def test_load_plan_reports_yaml_and_file_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("roll_deg: [10, 20\nrest: 1\n")
    with pytest.raises(PlanError, match="not valid YAML.*line"):
        load_plan(path=bad)
    with pytest.raises(PlanError, match="cannot read the plan"):
        load_plan(path=tmp_path / "missing.yaml")
    nan = tmp_path / "nan.yaml"
    nan.write_text("roll_deg: [.nan]\n")
    with pytest.raises(PlanError, match="finite"):
        load_plan(path=nan)


def test_trial_ids_are_deterministic_and_ordered():
    plan = parse_plan(data=PLAN)
    trials = trials_of(plan=plan)
    assert [t.trial_id for t in trials] == ["roll00.r0", "roll01.r0", "stroke00.r0",
                                            "roll00.r1", "roll01.r1", "stroke00.r1"]
    assert [t.index for t in trials] == list(range(6))
    assert trials[1].requested_roll == pytest.approx(math.radians(-20)) and trials[1].requested_roll_deg == -20
    assert math.isnan(trials[2].requested_roll) and trials[2].stroke == OpenLoopStroke(60.0, 100.0, 0.4, 0.6)
    assert [t.trial_id for t in trials_of(plan=parse_plan(data=PLAN))] == [t.trial_id for t in trials]
    left = pending_trials(plan=plan, done_ids=["roll00.r0", "stroke00.r0"])
    assert [t.trial_id for t in left] == ["roll01.r0", "roll00.r1", "roll01.r1", "stroke00.r1"]
    with pytest.raises(PlanError, match="roll07.r0"):
        pending_trials(plan=plan, done_ids=["roll07.r0"])


def test_open_loop_prediction_is_the_models():
    """The open-loop stroke's predicted roll is the model's (checked against the adaptive reference integrator)."""
    plan = parse_plan(data={**PLAN, "stroke_duration": 0.2})
    trial = trials_of(plan=plan)[2]
    params = ModelParams(c_star=1.5, i_star=0.1)
    roll_plan = open_loop_plan(trial=trial, params=params, profile="triangular", reference_duration=0.1)
    reference = simulate(params=params, profile="triangular", sweep_right=math.radians(60),
                         sweep_left=math.radians(100), peak_right=0.4, peak_left=0.6)
    assert roll_plan.feasible and roll_plan.reason == "" and math.isnan(roll_plan.requested_roll)
    assert roll_plan.predicted_roll == pytest.approx(reference.roll_final, abs=1e-5)
    assert roll_plan.predicted_roll_rate == pytest.approx(reference.roll_rate_final / 0.2, abs=1e-4)  # rad/s
    assert roll_plan.stroke_duration == 0.2 and roll_plan.sweep_left == pytest.approx(math.radians(100))
    t, q_r, q_l, *_ = roll_plan.sample(rate_hz=500.0)
    assert t[-1] == pytest.approx(0.2) and q_l[-1] == pytest.approx(math.radians(100))


def _record(trial_id: str, index: int, status: str = FLOWN, kind: str = "roll", **values) -> TrialRecord:
    return TrialRecord(trial_id=trial_id, index=index, kind=kind, repeat=0, command_id=1000 + index,
                       status=status, **values)


def test_csv_round_trip_and_json(tmp_path):
    records = [_record("roll01.r0", 1, requested_roll_deg=-20.0, predicted_roll_deg=-20.0, flown_roll_deg=-20.14,
                       roll_error_deg=-0.14, final_roll_rate=0.283, feasible=True, setpoints_clamped=3),
               _record("roll00.r0", 0, status=TIMEOUT, reason="no StrokeResult from the rig within 10 s, \"quoted\"",
                       requested_roll_deg=10.0)]
    path = tmp_path / "trials.csv"
    write_trials_csv(path=path, records=records)
    assert path.read_text().splitlines()[0].split(",") == list(CSV_FIELDS)
    back = read_trials_csv(path=path)
    assert [r.trial_id for r in back] == ["roll00.r0", "roll01.r0"]  # campaign order
    assert back[1] == records[0] and back[0].reason == records[1].reason
    assert math.isnan(back[0].flown_roll_deg) and back[0].feasible is None
    assert not list(tmp_path.glob("*.tmp"))
    plan = parse_plan(data=PLAN)
    document = json.loads(json.dumps(summary_record(out="DIR", plan=plan, records=back)))  # JSON, no NaN
    assert document["n_trials"] == 6 and document["n_flown"] == 1 and document["n_pending"] == 4
    assert document["by_status"]["timeout"] == 1 and document["residual_roll_rate_rms"] == pytest.approx(0.283)
    first = document["trials"][0]
    assert first["command_id"] == 1000 and first["flown_roll_deg"] is None and first["requested_roll_deg"] == 10.0
    assert {"command_id", "requested_roll_deg", "predicted_roll_deg", "flown_roll_deg", "roll_error_deg",
            "final_roll_rate"} <= set(first)
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(PlanError, match="not a campaign's trials.csv"):
        read_trials_csv(path=tmp_path / "other.csv")


def test_folder_rules_new_resume_and_changed_plan(tmp_path):
    plan = parse_plan(data=PLAN)
    out = tmp_path / "campaign"
    assert folder_state(out=out, plan=plan, resume=False).next_run == 1  # does not exist yet: fine
    with pytest.raises(PlanError, match="nothing to resume"):
        folder_state(out=out, plan=plan, resume=True)
    out.mkdir()
    (out / "stray.txt").write_text("x")
    with pytest.raises(PlanError, match="not empty"):
        folder_state(out=out, plan=plan, resume=False)
    (out / "stray.txt").unlink()
    write_plan_file(path=out / "plan.yaml", plan=plan, runs=[{"run": 1, "recording": "run-001.mcap"}])
    write_trials_csv(path=out / "trials.csv", records=[_record("roll00.r0", 0),
                                                                _record("stroke00.r0", 2, kind="open_loop")])
    with pytest.raises(PlanError, match="holds a campaign already: give --resume"):
        folder_state(out=out, plan=plan, resume=False)
    state = folder_state(out=out, plan=plan, resume=True)
    assert [r.trial_id for r in state.records] == ["roll00.r0", "stroke00.r0"] and state.next_run == 2
    document = yaml.safe_load((out / "plan.yaml").read_text())
    assert document["fingerprint"] == plan.fingerprint and document["plan"] == plan.to_dict()
    changed = parse_plan(data={**PLAN, "rest": 0.4, "repeats": 3})
    with pytest.raises(PlanError, match=r"differs from the one .* \(changed: repeats, rest\)"):
        folder_state(out=out, plan=changed, resume=True)


def test_report_figure_is_a_png(tmp_path):
    records = [_record(f"roll{k:02d}.r0", k, requested_roll_deg=10.0 * k, predicted_roll_deg=10.0 * k,
                       flown_roll_deg=10.2 * k, roll_error_deg=0.2 * k, final_roll_rate=0.1 * k) for k in range(4)]
    records.append(TrialRecord(trial_id="stroke00.r0", index=4, kind="open_loop", repeat=0, command_id=5,
                               status=FLOWN, predicted_roll_deg=19.7, flown_roll_deg=20.4, roll_error_deg=0.7,
                               final_roll_rate=4.5))
    records.append(_record("roll04.r0", 5, status=TIMEOUT))
    path = tmp_path / "report.png"
    report_figure(records=records, path=path, title="test")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000
    report_figure(records=[], path=tmp_path / "empty.png")  # nothing flown yet: still a figure
    assert (tmp_path / "empty.png").stat().st_size > 1000


def test_cli_refuses_bad_plans_and_folders_with_exit_2(tmp_path, capsys):
    plan = tmp_path / "plan.yaml"
    plan.write_text("roll_deg: [10, .inf]\n")
    assert main(["campaign", str(plan), "--out", str(tmp_path / "c")]) == 2
    assert "roll_deg[1] must be a finite number" in capsys.readouterr().err
    plan.write_text(yaml.safe_dump(PLAN))
    assert main(["campaign", str(plan), "--out", str(tmp_path / "c"), "--timeout", "nan"]) == 2
    assert "--timeout" in capsys.readouterr().err
    assert main(["campaign", str(plan), "--out", str(tmp_path / "c"), "--resume"]) == 2
    assert "nothing to resume" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()  # refused before anything was made


def test_cli_resume_of_a_finished_campaign_flies_nothing(tmp_path):
    """Every trial has a row: --resume says so and exits 0 without looking for a rig (no DDS, no recording)."""
    plan_path = tmp_path / "plan.yaml"
    plan_path.write_text(yaml.safe_dump({"roll_deg": [10]}))
    plan = load_plan(path=plan_path)
    out = tmp_path / "c"
    out.mkdir()
    write_plan_file(path=out / "plan.yaml", plan=plan, runs=[])
    write_trials_csv(path=out / "trials.csv", records=[_record("roll00.r0", 0)])
    done = subprocess.run([sys.executable, "-m", "rollflap_ros", "campaign", str(plan_path), "--out", str(out),
                           "--resume", "--json"], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == 0, done.stderr
    document = json.loads(done.stdout)
    assert document["complete"] and document["n_flown"] == 1 and document["n_this_run"] == 0
    assert (out / "report.png").exists() and not list(out.glob("*.mcap"))


@pytest.mark.parametrize("name", ["campaign_plan.yaml", "campaign_roll_only.yaml"])
def test_the_shipped_example_plans_load(name):
    plan = load_plan(path=Path(__file__).resolve().parents[1] / "docs" / "examples" / name)
    trials = trials_of(plan=plan)
    assert len({t.trial_id for t in trials}) == len(trials) > 0


# ------------------------------------------------------------------------------------------- hostile folders

def _campaign_folder(tmp_path, records=None):
    plan = parse_plan(data=PLAN)
    out = tmp_path / "campaign"
    out.mkdir()
    write_plan_file(path=out / "plan.yaml", plan=plan, runs=[{"run": 1, "recording": "run-001.mcap"}])
    write_trials_csv(path=out / "trials.csv", records=records if records is not None else [_record("roll00.r0", 0)])
    return plan, out


@pytest.mark.parametrize("name", ["trials.csv.tmp", "plan.yaml.tmp", "run-002.mcap", "report.png", "notes"])
def test_a_link_planted_in_a_campaign_folder_is_refused_and_its_target_untouched(tmp_path, name):
    plan, out = _campaign_folder(tmp_path)
    outside = tmp_path / "outside"
    outside.write_text("precious")
    (out / name).symlink_to(outside)
    with pytest.raises(PlanError, match=rf"holds a symbolic link, '{name}': a campaign folder holds none"):
        folder_state(out=out, plan=plan, resume=True)
    assert outside.read_text() == "precious"


def test_the_campaigns_own_files_are_never_written_through_a_link(tmp_path):
    plan, out = _campaign_folder(tmp_path)
    outside = tmp_path / "outside"
    outside.write_text("precious")
    for name in ("trials.csv", "plan.yaml", "report.png"):
        (out / name).unlink(missing_ok=True)
        (out / name).symlink_to(outside)
    with pytest.raises(PlanError, match="is a symbolic link"):
        write_trials_csv(path=out / "trials.csv", records=[_record("roll00.r0", 0)])
    with pytest.raises(PlanError, match="is a symbolic link"):
        write_plan_file(path=out / "plan.yaml", plan=plan, runs=[])
    with pytest.raises(PlanError, match="is a symbolic link"):
        report_figure(records=[], path=out / "report.png")
    assert outside.read_text() == "precious"
    (tmp_path / "link").symlink_to(out, target_is_directory=True)
    with pytest.raises(PlanError, match="is a symbolic link; give the folder itself"):
        folder_state(out=tmp_path / "link", plan=plan, resume=True)


@pytest.mark.parametrize("edit, message", [
    (lambda d: {**d, "runs": [1, 2]}, "runs must be a list of mappings, each with its run number"),
    (lambda d: {**d, "runs": [{"run": "2"}]}, "runs must be a list of mappings"),
    (lambda d: {**d, "plan": [1, 2]}, "not a campaign's plan file"),
    (lambda d: [d], "not a campaign's plan file"),
    (lambda d: {**d, "plan": {**d["plan"], "repeats": 3}}, "changed by hand: its plan does not match its fingerprint"),
    (lambda d: {**d, "plan": {**d["plan"], "rest": "soon"}}, r"plan.yaml was changed: .*rest must be a number"),
])
def test_a_tampered_plan_file_is_refused_with_the_reason(tmp_path, edit, message):
    plan, out = _campaign_folder(tmp_path)
    document = yaml.safe_load((out / "plan.yaml").read_text())
    (out / "plan.yaml").write_text(yaml.safe_dump(edit(document)))
    with pytest.raises(PlanError, match=message):
        folder_state(out=out, plan=plan, resume=True)


@pytest.mark.parametrize("edit, message", [
    (lambda row: {**row, "status": "glorious"}, r"line 2: status 'glorious' is not one of flown"),
    (lambda row: {**row, "kind": "teleport"}, "kind 'teleport' is not roll or open_loop"),
    (lambda row: {**row, "index": "7"}, "trial roll00.r0 has index, kind or repeat other than the plan's"),
    (lambda row: {**row, "index": "1" * 5000}, "column index holds 5000 characters; at most 4096"),
    (lambda row: {**row, "command_id": "12x"}, "line 2: column command_id must be a whole number, got '12x'"),
    (lambda row: {**row, "flown_roll_deg": "inf"}, "column flown_roll_deg must be finite or empty"),
    (lambda row: {**row, "reason": "x" * 200_000}, r"line 2: not CSV \(field larger than field limit"),
    (lambda row: {**row, "feasible": "maybe"}, "column feasible must be true, false or empty"),
])
def test_a_tampered_trials_csv_is_refused_with_the_line_and_column(tmp_path, edit, message):
    import csv
    import io

    plan, out = _campaign_folder(tmp_path)
    row = next(csv.DictReader(io.StringIO((out / "trials.csv").read_text())))
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=CSV_FIELDS)
    writer.writeheader()
    writer.writerow(edit(row))
    (out / "trials.csv").write_text(text.getvalue())
    with pytest.raises(PlanError, match=message) as error:
        folder_state(out=out, plan=plan, resume=True)
    assert len(str(error.value)) < 400  # never the cell itself when it is long


def test_a_trials_csv_of_the_version_before_the_timing_columns_reads_back_with_them_unknown(tmp_path):
    """A campaign begun before StrokeResult told its timing can be resumed: its rows read back with timing_ok None
    and max_setpoint_gap NaN; any other set of columns is refused, naming what is missing or unknown."""
    import csv
    import io

    old = [name for name in CSV_FIELDS if name not in ("timing_ok", "max_setpoint_gap")]
    assert len(old) == len(CSV_FIELDS) - 2
    record = _record("roll00.r0", 0, requested_roll_deg=10.0, flown_roll_deg=9.9, timing_ok=True,
                     max_setpoint_gap=0.002)
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=old, extrasaction="ignore")
    writer.writeheader()
    writer.writerow({k: ("" if v is None else v) for k, v in record.to_json().items()})
    path = tmp_path / "trials.csv"
    path.write_text(text.getvalue())
    (back,) = read_trials_csv(path=path)
    assert back.flown_roll_deg == 9.9 and back.timing_ok is None and math.isnan(back.max_setpoint_gap)
    write_trials_csv(path=path, records=[back])  # rewritten with every column
    assert path.read_text().splitlines()[0].split(",") == list(CSV_FIELDS)
    path.write_text(",".join([*old[:-1], "colour"]) + "\n")
    with pytest.raises(PlanError, match="missing timing_ok, max_setpoint_gap, recording; unknown 'colour'"):
        read_trials_csv(path=path)


def test_a_row_with_missing_cells_and_a_non_regular_trials_csv_are_refused(tmp_path):
    plan, out = _campaign_folder(tmp_path)
    lines = (out / "trials.csv").read_text().splitlines()
    (out / "trials.csv").write_text(lines[0] + "\n" + ",".join(lines[1].split(",")[:5]) + "\n")
    with pytest.raises(PlanError, match=f"line 2: 5 cells; a row has {len(CSV_FIELDS)}"):
        folder_state(out=out, plan=plan, resume=True)
    (out / "trials.csv").unlink()
    (out / "trials.csv").mkdir()
    with pytest.raises(PlanError, match="trials.csv is not a regular file"):
        folder_state(out=out, plan=plan, resume=True)


def test_overwrite_starts_a_campaign_in_a_folder_without_one_after_its_recordings(tmp_path):
    plan = parse_plan(data=PLAN)
    out = tmp_path / "data"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "run-001.mcap").write_bytes(b"an earlier recording")
    with pytest.raises(PlanError, match=r"exists and is not empty; give a new folder \(or --overwrite"):
        folder_state(out=out, plan=plan, resume=False)
    state = folder_state(out=out, plan=plan, resume=False, overwrite=True)
    assert state.records == [] and state.next_run == 2  # run-001.mcap is not written over
    write_plan_file(path=out / "plan.yaml", plan=plan, runs=[{"run": 2, "recording": "run-002.mcap"}])
    (out / "run-005.mcap").write_bytes(b"")
    assert folder_state(out=out, plan=plan, resume=True).next_run == 6


def test_a_plan_that_is_a_device_a_fifo_or_too_large_is_refused(tmp_path):
    import os

    os.mkfifo(tmp_path / "fifo.yaml")
    for path, message in (("/dev/zero", "a device, not a regular file"),
                          (tmp_path / "fifo.yaml", "a FIFO, not a regular file")):
        with pytest.raises(PlanError, match=message):
            load_plan(path=path)
    big = tmp_path / "big.yaml"
    big.write_text("roll_deg: [" + "1, " * 1_000_000 + "1]\n")
    with pytest.raises(PlanError, match=r"bytes; the plan has at most 2097152 bytes"):
        load_plan(path=big)


def test_a_bad_value_in_a_huge_plan_is_named_not_echoed(tmp_path):
    path = tmp_path / "plan.yaml"
    path.write_text("roll_deg: [10]\nrepeats: [" + ", ".join(["1"] * 100_000) + "]\n")
    with pytest.raises(PlanError, match=r"repeats must be a whole number, got a list of 100000 entries"):
        load_plan(path=path)
    path.write_text("roll_deg: [10]\n" + "".join(f"k{i}: 1\n" for i in range(1000)))
    with pytest.raises(PlanError, match=r"unknown key\(s\) k0, k1, k10, k100, k101 and 995 more") as error:
        load_plan(path=path)
    assert len(str(error.value)) < 300


@pytest.mark.parametrize("gap", [math.nan, math.inf, -math.inf, 1e308])
def test_a_rigs_timing_fields_of_any_value_round_trip_through_trials_csv(tmp_path, gap):
    """A StrokeResult's timing fields come from whichever rig answered: a non-finite gap is written empty and reads
    back NaN, a huge one reads back as itself, and the flag as itself."""
    path = tmp_path / "trials.csv"
    write_trials_csv(path=path, records=[_record("roll00.r0", 0, timing_ok=False, max_setpoint_gap=gap)])
    (back,) = read_trials_csv(path=path)
    assert back.timing_ok is False
    assert back.max_setpoint_gap == gap if math.isfinite(gap) else math.isnan(back.max_setpoint_gap)
