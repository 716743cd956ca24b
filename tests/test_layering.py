"""The rooms of the package import only what docs/architecture.md allows them to (read from the source, not run).

Every import statement counts, at module level or inside a function, relative ones resolved.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "rollflap_ros"

# Room -> the rooms of the package it may import (itself always). Top-level modules (node shells, CLI) are not a room.
ALLOWED = {
    "base": set(),
    "model": {"base"},
    "files": {"base"},
    "domain": {"base", "model"},
    "sim": {"base", "model", "domain"},
    "hardware": {"base", "model", "domain", "files"},
    "emulators": {"base", "model", "domain", "sim", "hardware"},
    "harness": {"base", "model", "domain", "sim"},
    "control": {"base", "model", "domain"},
}
# Rooms that run without ROS: no rclpy, no generated interfaces (rosidl), no launch.
ROS_FREE = ("base", "model", "files", "domain", "sim", "hardware", "emulators", "control")
ROS_MODULES = ("rclpy", "rosidl_runtime_py", "launch", "launch_ros", "rollflap_ros.msg", "rollflap_ros.srv")


def _modules(room: str) -> list[Path]:
    return sorted((PACKAGE / room).glob("*.py"))


def _imports(path: Path) -> set[str]:
    """Absolute names of every module ``path`` imports."""
    package = ["rollflap_ros", *path.relative_to(PACKAGE).parent.parts]
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package[: len(package) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            names.add(base)
            # `from rollflap_ros.hardware import dynamixel` imports the module rollflap_ros.hardware.dynamixel.
            names.update(f"{base}.{alias.name}" for alias in node.names
                         if (PACKAGE.parent / Path(*f"{base}.{alias.name}".split("."))).with_suffix(".py").exists())
    return names


def _room(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "rollflap_ros" or len(parts) < 2:
        return None
    return parts[1] if (PACKAGE / parts[1]).is_dir() else "top level"


def test_every_room_is_checked():
    rooms = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert rooms == set(ALLOWED), "a new sub-package needs its line in ALLOWED (and in docs/architecture.md)"


@pytest.mark.parametrize("room", sorted(ALLOWED))
def test_a_room_imports_only_the_rooms_it_may(room):
    bad = []
    for path in _modules(room):
        for module in _imports(path):
            other = _room(module)
            if other is not None and other != room and other not in ALLOWED[room]:
                bad.append(f"{path.relative_to(PACKAGE.parent)} imports {module} ({other})")
    assert not bad, f"{room}/ may import only {sorted(ALLOWED[room]) or 'nothing'} of the package:\n  " + \
        "\n  ".join(bad)


@pytest.mark.parametrize("room", ROS_FREE)
def test_a_ros_free_room_never_imports_ros(room):
    bad = [f"{path.relative_to(PACKAGE.parent)} imports {module}"
           for path in _modules(room) for module in _imports(path)
           if any(module == ros or module.startswith(ros + ".") for ros in ROS_MODULES)]
    assert not bad, f"{room}/ runs without ROS:\n  " + "\n  ".join(bad)


def test_the_import_reader_sees_relative_and_from_package_imports():
    assert "rollflap_ros.model.kinematics" in _imports(PACKAGE / "model" / "maps.py")  # a relative import
    assert "rollflap_ros.base.checks" in _imports(PACKAGE / "model" / "params.py")  # an absolute import
    assert "rollflap_ros.hardware.dynamixel" in _imports(PACKAGE / "hardware" / "dynamixel_backend.py")
    assert _room("rollflap_ros.sim.rig") == "sim" and _room("rollflap_ros.sim_node") == "top level"
    assert _room("numpy") is None
