"""The README is the package's front page: its parameter tables must be the nodes' own declarations."""
from __future__ import annotations

import re

import pytest

from rollflap_ros.ros_params import markdown_table
from support import REPO

README = (REPO / "README.md").read_text()


def node_params():
    from rollflap_ros.driver_node import DRIVER_PARAMS
    from rollflap_ros.planner_node import PLANNER_PARAMS
    from rollflap_ros.controller_node import CONTROLLER_PARAMS
    from rollflap_ros.sim_node import SIM_PARAMS

    return {"planner": PLANNER_PARAMS, "sim": SIM_PARAMS, "driver": DRIVER_PARAMS, "controller": CONTROLLER_PARAMS}


@pytest.mark.parametrize("node", ["planner", "sim", "driver", "controller"])
def test_the_readme_parameter_table_is_the_nodes_declared_parameters(node):
    block = re.search(rf"<!-- params:{node} -->\n(.*?)\n<!-- /params -->", README, re.S)
    assert block, f"README has no params:{node} block"
    expected = markdown_table(node_params()[node])
    assert block.group(1) == expected, f"replace the README's params:{node} block with:\n{expected}"


def test_the_readme_names_every_topic_and_service_the_nodes_use():
    names = set()
    pattern = r'create_(?:lifecycle_)?(?:publisher|subscription|service|client)\(\s*[\w.]+,\s*"([^"]+)"'
    for module in ("planner_node", "sim_node", "driver_node", "controller_node"):
        source = (REPO / "rollflap_ros" / f"{module}.py").read_text()
        names |= set(re.findall(pattern, source))
    assert {"/diagnostics", "~/reset", "~/estop"} <= names and len(names) >= 10, names
    # A relative name appears in the README as it resolves in the root namespace (`/roll_command`).
    shown = {n if n.startswith(("/", "~")) else f"/{n}" for n in names}
    missing = sorted(n for n in shown if f"`{n}`" not in README)
    assert not missing, missing
