"""`rollflap record` without `--out`: a new file named after the date and time (as `ros2 bag record` names a bag),
never an existing one; so a second run in the same folder records too (what record.launch.py relies on)."""
from __future__ import annotations

import os
import re
import subprocess
import time

import pytest

from rollflap_ros.cli_record import default_name
from rollflap_ros.harness.node_process import package_prefix

ROLLFLAP = str(package_prefix() / "bin" / "rollflap")
NAME = re.compile(r"rollflap_\d{4}_\d{2}_\d{2}-\d{2}_\d{2}_\d{2}(_\d+)?\.mcap")


def test_the_default_name_is_the_local_date_and_time_and_never_an_existing_file(tmp_path):
    now = time.mktime((2025, 3, 4, 5, 6, 7, 0, 0, -1))
    first = default_name(now, folder=tmp_path)
    assert first == tmp_path / "rollflap_2025_03_04-05_06_07.mcap"
    first.write_bytes(b"")
    assert default_name(now, folder=tmp_path) == tmp_path / "rollflap_2025_03_04-05_06_07_2.mcap"
    # A link (a dangling one too) takes the name as much as a file does: nothing is written through it.
    (tmp_path / "rollflap_2025_03_04-05_06_07_2.mcap").symlink_to(tmp_path / "elsewhere.mcap")
    assert default_name(now, folder=tmp_path) == tmp_path / "rollflap_2025_03_04-05_06_07_3.mcap"
    assert not (tmp_path / "elsewhere.mcap").exists()


@pytest.mark.ros
def test_record_without_out_writes_a_new_dated_file_each_run(tmp_path):
    args = [ROLLFLAP, "record", "--namespace", "/rec_noname", "--topics", "roll_state", "--duration", "0.5"]
    outputs = []
    for _ in range(2):  # the second run must not meet the first one's file (both may start in one second)
        done = subprocess.run(args, capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert done.returncode == 0, done.stdout + done.stderr
        outputs.append(done.stdout)
    files = sorted(p.name for p in tmp_path.iterdir())
    assert len(files) == 2 and all(NAME.fullmatch(name) for name in files), files
    for name in files:
        assert (tmp_path / name).stat().st_size > 0
        assert any(f" s to {name}" in out for out in outputs), outputs
    assert not any(os.path.islink(tmp_path / name) for name in files)


def test_overwrite_without_out_replaces_nothing(tmp_path, monkeypatch):
    # --overwrite names no file without --out: the new name is checked as new, and nothing existing is touched.
    from rollflap_ros import cli_record

    monkeypatch.chdir(tmp_path)
    existing = default_name()
    existing.write_bytes(b"keep")
    args = type("Args", (), {"duration": 1.0, "out": None, "overwrite": True})()
    chosen = cli_record._check(args)
    assert chosen != existing and not chosen.exists() and existing.read_bytes() == b"keep"
