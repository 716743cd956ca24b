"""Static checks of the launch files, parameter files and URDF (launch itself is not on PyPI; a distro runs them).

They may import only launch / launch_ros API (plus ament_index_python, lifecycle_msgs and os, which launch files use
on every distro, and the package's own calibration loader, so that the planner gets the speed limit from the file the
driver loads); every executable, parameter file and URDF they name must be installed by the package.
"""
from __future__ import annotations

import ast
import xml.etree.ElementTree as ElementTree

import pytest
import yaml

from rollflap_ros.hardware.calibration import BACKENDS, load_calibration
from rollflap_ros.messages import ROLL_JOINT, WING_JOINTS
from rollflap_ros.harness.node_process import package_prefix
from support import REPO

LAUNCH = REPO / "launch_scripts"
INSTALLED_SHARE = package_prefix() / "share" / "rollflap_ros" / "launch"
INSTALLED_LIB = package_prefix() / "lib" / "rollflap_ros"
ALLOWED_IMPORTS = {"launch", "launch_ros", "ament_index_python", "lifecycle_msgs", "os"}
# Of the package itself, only the calibration loader (imported inside a function, when the launch runs).
ALLOWED_PACKAGE_IMPORTS = {"rollflap_ros.hardware.calibration": {"load_calibration"}}
# The launch and launch_ros names the launch files may use: each is in Jazzy (launch 3.4.3, launch_ros 0.26.6, read
# in their jazzy-branch sources) and in Kilted. Anything newer (e.g. PathJoinSubstitution with nested lists, from
# ros2/launch #838) fails on Jazzy, which the README promises.
JAZZY_API = {
    "launch": {"LaunchDescription", "LaunchContext"},
    "launch.actions": {"DeclareLaunchArgument", "EmitEvent", "ExecuteProcess", "GroupAction", "IncludeLaunchDescription",
                       "LogInfo", "OpaqueFunction", "RegisterEventHandler", "TimerAction"},
    "launch.conditions": {"IfCondition", "UnlessCondition"},
    "launch.event_handlers": {"OnProcessExit", "OnProcessIO"},
    "launch.events": {"Shutdown", "matches_action"},
    "launch.launch_description_sources": {"PythonLaunchDescriptionSource"},
    "launch.substitutions": {"EqualsSubstitution", "FindExecutable", "LaunchConfiguration", "NotEqualsSubstitution",
                             "NotSubstitution", "PathJoinSubstitution"},
    "launch_ros.actions": {"LifecycleNode", "Node", "PushRosNamespace"},
    "launch_ros.event_handlers": {"OnStateTransition"},
    "launch_ros.events.lifecycle": {"ChangeState"},
}
LAUNCH_FILES = sorted(LAUNCH.glob("*.launch.py"))


def test_the_three_user_facing_launch_files_exist():
    names = {p.name for p in LAUNCH_FILES}
    assert {"sim.launch.py", "hil.launch.py", "hardware.launch.py"} <= names


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_a_launch_file_uses_only_launch_api_and_names_only_installed_things(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            modules = [node.module]
        else:
            continue
        for module in modules:
            if module in ALLOWED_PACKAGE_IMPORTS:
                assert isinstance(node, ast.ImportFrom), f"{path.name} imports {module}"
                names = {alias.name for alias in node.names}
                assert names <= ALLOWED_PACKAGE_IMPORTS[module], f"{path.name}: {names}"
                continue
            assert module.split(".")[0] in ALLOWED_IMPORTS, f"{path.name} imports {module}"
            if isinstance(node, ast.ImportFrom) and module.split(".")[0] in ("launch", "launch_ros"):
                names = {alias.name for alias in node.names}
                assert names <= JAZZY_API.get(module, set()), f"{path.name}: {names - JAZZY_API.get(module, set())}"
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)

    for call in (n for n in ast.walk(tree) if isinstance(n, ast.Call)):
        keywords = {k.arg: k.value for k in call.keywords}
        package, executable = keywords.get("package"), keywords.get("executable")
        if isinstance(package, ast.Constant) and package.value == "rollflap_ros":
            assert isinstance(executable, ast.Constant)
            assert (INSTALLED_LIB / executable.value).exists(), executable.value
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)]
    names = {getattr(c.func, "id", getattr(c.func, "attr", None)) for c in calls}
    # Launch arguments are data, never code: conditions and substitutions instead of PythonExpression.
    assert "PythonExpression" not in names, path.name
    for call in calls:
        if getattr(call.func, "id", None) == "PathJoinSubstitution":
            (parts,) = call.args
            assert not any(isinstance(p, (ast.List, ast.Tuple)) for p in parts.elts), \
                f"{path.name}: nested lists in PathJoinSubstitution need Kilted's launch"
    for constant in (n for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)):
        # File names (not a suffix joined to a substitution, as hil.launch.py does for calibration/<backend>.yaml).
        if constant.value.endswith((".yaml", ".urdf", ".launch.py")) and not constant.value.startswith("."):
            assert (LAUNCH / constant.value).exists(), constant.value
            assert (INSTALLED_SHARE / constant.value).exists(), f"{constant.value} is not installed"


def test_every_backend_has_an_installed_example_calibration_that_loads():
    # hil.launch.py builds calibration/<backend>.yaml from the backend argument.
    for backend in BACKENDS:
        installed = INSTALLED_SHARE / "calibration" / f"{backend}.yaml"
        assert installed.exists(), installed
        assert load_calibration(installed).backend == backend


def test_the_parameter_file_sets_only_parameters_the_nodes_declare():
    from rollflap_ros.driver_node import DRIVER_PARAMS
    from rollflap_ros.planner_node import PLANNER_PARAMS
    from rollflap_ros.sim_node import SIM_PARAMS

    raw = yaml.safe_load((LAUNCH / "rollflap.yaml").read_text())
    assert list(raw) == ["/**"]  # a node-specific entry would beat a user's override (see the file's header)
    specs = {s.name: s for s in (*PLANNER_PARAMS, *SIM_PARAMS, *DRIVER_PARAMS)}
    for name, value in raw["/**"]["ros__parameters"].items():
        assert name in specs, name
        # rclpy refuses a YAML int for a double parameter: the file must carry the declared type.
        assert type(value) is type(specs[name].default), (name, value)
    # A name two nodes declare must mean the same thing in both: the file gives it once, to every node.
    shared = {s.name for s in PLANNER_PARAMS} & {s.name for s in SIM_PARAMS}
    for name in shared:
        planner = next(s for s in PLANNER_PARAMS if s.name == name)
        sim = next(s for s in SIM_PARAMS if s.name == name)
        assert (planner.default, planner.unit, planner.low, planner.high) == (sim.default, sim.unit, sim.low, sim.high)


def test_the_urdf_declares_the_rig_joints_with_rep103_axes_and_down_stroke_positive_wings():
    robot = ElementTree.parse(LAUNCH / "rollflap_rig.urdf").getroot()
    joints = {j.get("name"): j for j in robot.iter("joint")}
    assert set(joints) == {ROLL_JOINT, *WING_JOINTS}
    axes = {name: tuple(float(v) for v in j.find("axis").get("xyz").split()) for name, j in joints.items()}
    assert axes[ROLL_JOINT] == (1.0, 0.0, 0.0)  # roll about +x (forward), REP 103
    assert axes["right_wing_flap"] == (1.0, 0.0, 0.0)  # +x rotation moves the right wing (at -y) down
    assert axes["left_wing_flap"] == (-1.0, 0.0, 0.0)  # so the left wing (at +y) needs -x
    right_y = float(joints["right_wing_flap"].find("origin").get("xyz").split()[1])
    left_y = float(joints["left_wing_flap"].find("origin").get("xyz").split()[1])
    assert right_y < 0.0 < left_y  # y is left
    assert (INSTALLED_SHARE / "rollflap_rig.urdf").exists()
