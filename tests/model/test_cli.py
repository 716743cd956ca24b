"""The rollflap command through main(argv): JSON keys and values checked against the library's reference paths."""

import json
import math

import numpy as np
import pytest

from rollflap_ros.cli import main
from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.zero_momentum import solve_peak_times_reference


def _run(capsys, argv):
    status = main(argv)
    return status, json.loads(capsys.readouterr().out)


def test_solve_json_matches_the_brentq_reference(capsys):
    status, out = _run(capsys, ["solve", "--c-star", "1", "--sweep-right-deg", "60", "--sweep-left-deg", "120",
                                "--json"])
    ref = solve_peak_times_reference(params=ModelParams(1.0), profile="triangular", sweep_right=math.radians(60),
                                     sweep_left=math.radians(120))
    assert status == 0 and out["feasible"] is True
    assert out["roll_final_deg"] == pytest.approx(math.degrees(float(ref.roll_final)), abs=1e-4)
    assert out["roll_final_rad"] == pytest.approx(math.radians(out["roll_final_deg"]))
    assert out["peak_right"] == pytest.approx(1 - out["peak_left"])


def test_solve_infeasible_exits_1(capsys):
    status, out = _run(capsys, ["solve", "--sweep-right-deg", "10", "--sweep-left-deg", "160", "--json"])
    assert status == 1 and out["feasible"] is False and out["roll_final_deg"] is None


def test_simulate_json_and_plot(capsys, tmp_path):
    png = tmp_path / "fig6.png"
    status, out = _run(capsys, ["simulate", "--profile", "smooth", "--u", "2", "--sweep-right-deg", "50",
                                "--sweep-left-deg", "110", "--peak-right", "0.6", "--peak-left", "0.3", "--json",
                                "--plot", str(png)])
    ref = simulate(params=ModelParams(1.0, 0.0, 2.0), profile="smooth", sweep_right=math.radians(50),
                   sweep_left=math.radians(110), peak_right=0.6, peak_left=0.3)
    assert status == 0 and png.stat().st_size > 10_000
    assert out["roll_final_rad"] == pytest.approx(ref.roll_final, rel=1e-12)
    assert out["roll_rate_final"] == pytest.approx(ref.roll_rate_final, rel=1e-12)
    assert abs(out["roll_peak_deg"]) >= abs(out["roll_final_deg"])


def test_map_json_npz_and_overlay(capsys, tmp_path):
    npz, png = tmp_path / "m.npz", tmp_path / "m.png"
    status, out = _run(capsys, ["map", "--resolution-deg", "20", "--c-star", "0.5", "2", "--json",
                                "--npz", str(npz), "--out", str(png)])
    assert status == 0 and out["varied"] == "c_star" and len(out["maps"]) == 2 and png.exists()
    data = np.load(npz)
    assert data["roll_rad"].shape == (2, 9, 9)
    for rec, roll in zip(out["maps"], data["roll_rad"]):
        assert rec["max_abs_roll_deg"] == pytest.approx(np.degrees(np.nanmax(np.abs(roll))))
        i = np.argmin(np.abs(np.degrees(data["sweeps_rad"]) - rec["max_at_sweep_right_deg"]))
        j = np.argmin(np.abs(np.degrees(data["sweeps_rad"]) - rec["max_at_sweep_left_deg"]))
        assert abs(np.degrees(roll[i, j])) == pytest.approx(rec["max_abs_roll_deg"])


def test_bad_input_is_reported_with_status_2(capsys):
    assert main(["solve", "--c-star", "-1", "--sweep-right-deg", "1", "--sweep-left-deg", "2"]) == 2
    assert "--c-star must be within [0.001, 100]" in capsys.readouterr().err
    assert main(["map", "--resolution-deg", "20", "--c-star", "1", "2", "--u", "0", "1"]) == 2


def test_outputs_need_overwrite_and_never_follow_a_link(capsys, tmp_path):
    npz, png = tmp_path / "m.npz", tmp_path / "m.png"
    args = ["map", "--resolution-deg", "40", "--json", "--npz", str(npz), "--out", str(png)]
    assert main(args) == 0
    capsys.readouterr()
    before = npz.read_bytes()
    assert main(args) == 2
    assert "--out " + str(png) + " exists (give --overwrite to replace it)" in capsys.readouterr().err
    assert npz.read_bytes() == before  # refused before the maps, nothing written
    assert main([*args, "--overwrite"]) == 0
    target = tmp_path / "outside.png"
    (tmp_path / "link.png").symlink_to(target)
    stroke = ["simulate", "--sweep-right-deg", "60", "--sweep-left-deg", "100", "--peak-right", "0.5",
              "--peak-left", "0.5", "--plot", str(tmp_path / "link.png")]
    for extra in ([], ["--overwrite"]):
        capsys.readouterr()
        assert main([*stroke, *extra]) == 2
        assert "is a symbolic link; refusing to write through or replace it" in capsys.readouterr().err
    assert not target.exists()
