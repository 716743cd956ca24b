"""A ROS 2 distro user's path: `colcon build` of this package in a fresh workspace, then source it and import.

colcon comes from PyPI (colcon-core, colcon-cmake, colcon-ros); ROS 2 is the venv's. The wheels' CMake export defect
is repaired by the same CMAKE_PROJECT_INCLUDE file that the Makefile uses (a no-op on a distro).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from support import REPO

# No node is started (so not `ros`), but the build takes both cores: it runs alone, after the parallel tests
# (Makefile `test`).
pytestmark = [pytest.mark.build, pytest.mark.slow]

VENV = Path(sys.prefix)
_NOT_SOURCE = shutil.ignore_patterns(".venv", ".venv-*", "build", "install", "log", ".git", "__pycache__", "*.pyc",
                                     ".pytest_cache", ".hypothesis", "demo_output")


def test_colcon_builds_the_package_and_the_result_can_be_sourced(tmp_path):
    colcon = VENV / "bin" / "colcon"
    assert colcon.exists(), "colcon is installed into the venv by requirements-dev.txt"
    workspace = tmp_path / "ws"
    shutil.copytree(REPO, workspace / "src" / "rollflap_ros", ignore=_NOT_SOURCE)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV), CMAKE_PREFIX_PATH=str(VENV))
    build = subprocess.run(
        [str(colcon), "build", "--event-handlers", "console_direct-",
         "--cmake-args", f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=ON",
         f"-DCMAKE_PROJECT_INCLUDE={REPO / 'cmake' / 'pypi_wheels_fixup.cmake'}"],
        cwd=workspace, env=env, capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout[-4000:] + build.stderr[-4000:]

    prefix = workspace / "install" / "rollflap_ros"
    # What `ros2 run` and `ros2 launch` look for.
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "rollflap_ros").exists()
    for node in ("planner_node", "sim_node", "driver_node"):
        assert os.access(prefix / "lib" / "rollflap_ros" / node, os.X_OK), node
    assert (prefix / "share" / "rollflap_ros" / "package.xml").exists()

    probe = ("import rollflap_ros.msg as m, rollflap_ros.srv as s; "
             "p = m.DownstrokeProfile(); p.trajectory.joint_names = ['right_wing_flap']; "
             "print(m.__file__); print(s.PlanRoll.Request().command.id)")
    sourced = subprocess.run(
        ["sh", "-c", f'. "{workspace}/install/setup.sh" && "{sys.executable}" -c "{probe}"'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert sourced.returncode == 0, sourced.stdout + sourced.stderr
    module_file, command_id = sourced.stdout.split()
    assert Path(module_file).is_relative_to(workspace / "install"), module_file
    assert command_id == "0"

    # `colcon test` runs the package's pytest suite: it is registered with CTest.
    listed = subprocess.run(["ctest", "-N"], cwd=workspace / "build" / "rollflap_ros", env=env, capture_output=True,
                            text=True, timeout=120)
    assert listed.returncode == 0, listed.stdout + listed.stderr
    assert "rollflap_ros_pytest" in listed.stdout, listed.stdout
