"""Each launch file's arguments, read statically (ast: no `launch` needed), against the README's launch table.

A launch file's arguments are the ones it declares and the ones of the launch files it includes that it does not set
itself (``launch_arguments``): what a user can give on ``ros2 launch rollflap_ros <file> name:=value``. An argument
an include sets (hil.launch.py's ``baud`` for the driver) is not the user's. tests/launch_scripts/test_launch_files.py
checks the same reading against launch's own where `launch` is importable.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from support import REPO

LAUNCH = REPO / "launch_scripts"
LAUNCH_FILES = sorted(LAUNCH.glob("*.launch.py"))
README = REPO / "README.md"


def _name(func: ast.expr) -> str | None:
    return getattr(func, "id", getattr(func, "attr", None))


def _module_constants(tree: ast.Module) -> dict[str, object]:
    constants = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            try:
                constants[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                pass
    return constants


def _iterated(iterable: ast.expr, constants: dict[str, object], where: str) -> list:
    """The values a comprehension's ``for`` runs over: a literal, a module constant, or ``CONSTANT.items()``."""
    if isinstance(iterable, ast.Call) and _name(iterable.func) == "items" and not iterable.args:
        return list(_literal(iterable.func.value, constants, where).items())
    return list(_literal(iterable, constants, where))


def _literal(node: ast.expr, constants: dict[str, object], where: str):
    if isinstance(node, ast.Name) and node.id in constants:
        return constants[node.id]
    try:
        return ast.literal_eval(node)
    except ValueError:
        raise AssertionError(f"{where}: cannot read {ast.unparse(node)} statically") from None


def _loop_values(tree: ast.Module, variable: str, constants: dict[str, object], where: str) -> list[str]:
    """The values ``variable`` takes in the comprehension that binds it."""
    for node in ast.walk(tree):
        for generator in getattr(node, "generators", ()):
            target = generator.target
            values = None
            if isinstance(target, ast.Name) and target.id == variable:
                values = _iterated(generator.iter, constants, where)
            elif isinstance(target, ast.Tuple):
                names = [getattr(t, "id", None) for t in target.elts]
                if variable in names:
                    values = [item[names.index(variable)] for item in _iterated(generator.iter, constants, where)]
            if values is not None:
                return values
    raise AssertionError(f"{where}: the argument name {variable} is bound by no comprehension")


def _strings(node: ast.expr, tree: ast.Module, constants: dict[str, object], where: str) -> list[str]:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, ast.Name):
        return [str(v) for v in _loop_values(tree, node.id, constants, where)]
    raise AssertionError(f"{where}: cannot read the name {ast.unparse(node)} statically")


def _passed(call: ast.Call, tree: ast.Module, constants: dict[str, object], where: str) -> set[str]:
    """The argument names an IncludeLaunchDescription sets: ``launch_arguments={...}.items()`` (a dict literal or a
    comprehension over names)."""
    arguments = {k.arg: k.value for k in call.keywords}.get("launch_arguments")
    if arguments is None:
        return set()
    assert isinstance(arguments, ast.Call) and _name(arguments.func) == "items", where
    mapping = arguments.func.value
    if isinstance(mapping, ast.Dict):
        return {name for key in mapping.keys for name in _strings(key, tree, constants, where)}
    if isinstance(mapping, ast.DictComp):
        return set(_strings(mapping.key, tree, constants, where))
    raise AssertionError(f"{where}: cannot read launch_arguments {ast.unparse(mapping)} statically")


def declared_arguments(path: Path) -> set[str]:
    """The arguments a user can give to the launch file at ``path`` (see the module docstring)."""
    tree = ast.parse(path.read_text())
    constants = _module_constants(tree)
    names: set[str] = set()
    for call in (n for n in ast.walk(tree) if isinstance(n, ast.Call)):
        if _name(call.func) == "DeclareLaunchArgument":
            first = call.args[0] if call.args else {k.arg: k.value for k in call.keywords}["name"]
            names.update(_strings(first, tree, constants, path.name))
        elif _name(call.func) == "IncludeLaunchDescription":
            included = [n.value for n in ast.walk(call.args[0])
                        if isinstance(n, ast.Constant) and isinstance(n.value, str) and n.value.endswith(".launch.py")]
            assert len(included) == 1, f"{path.name}: an include of {included}"
            names |= declared_arguments(LAUNCH / included[0]) - _passed(call, tree, constants, path.name)
    return names


def readme_launch_table() -> dict[str, set[str]]:
    """The README's launch table: file -> the arguments named (backticked, outside parentheses) in its last column."""
    lines = README.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("Launch files (installed to"))
    table: dict[str, set[str]] = {}
    for line in lines[start + 1:]:
        if not line.strip():
            if table:
                break
            continue
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
        match = re.fullmatch(r"`([\w.]+\.launch\.py)`", cells[0])
        if match is None:
            continue  # the header and its rule
        arguments = cells[-1]
        while re.search(r"\([^()]*\)", arguments):  # explanations, e.g. (`realtime`/`fast`; ...)
            arguments = re.sub(r"\([^()]*\)", "", arguments)
        table[match.group(1)] = set(re.findall(r"`(\w+)`", arguments))
    return table


def test_the_readme_table_lists_every_launch_file():
    assert set(readme_launch_table()) == {p.name for p in LAUNCH_FILES}


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_the_readme_table_gives_each_launch_files_arguments(path):
    assert readme_launch_table()[path.name] == declared_arguments(path), path.name


def test_the_static_reading_sees_included_arguments_and_leaves_out_what_an_include_sets():
    hil = declared_arguments(LAUNCH / "hil.launch.py")
    # Declared in a comprehension over MODEL_ARGUMENTS, and from record.launch.py / controller.launch.py:
    assert {"c_star", "stroke_duration", "record", "record_file", "controller"} <= hil
    assert not {"baud", "calibration_file"} & hil  # hil.launch.py sets them for the driver
    hardware = declared_arguments(LAUNCH / "hardware.launch.py")
    assert {"baud", "calibration_file", "autostart", "record", "controller"} <= hardware
    assert declared_arguments(LAUNCH / "driver.launch.py") == {
        "port", "backend", "baud", "calibration_file", "params_file", "namespace", "autostart"}
