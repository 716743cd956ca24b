"""Declarative ROS parameters: one table per node with units, defaults, ranges and allowed values.

rclpy enforces the numeric ranges itself (a set outside the range is rejected with a reason); the string choices are
checked by :func:`check_choices`, which nodes call from their on-set-parameters callback.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from rollflap_ros.model.kinematics import STROKE_DURATION_RANGE
from rollflap_ros.model.params import C_STAR_RANGE, I_STAR_RANGE, U_STAR_RANGE


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: name, default, unit, description, and its numeric range or allowed string values."""

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False

    def descriptor(self) -> ParameterDescriptor:
        text = f"{self.description} [{self.unit}]" if self.unit else self.description
        if self.choices:
            text += f" (one of: {', '.join(self.choices)})"
        descriptor = ParameterDescriptor(name=self.name, description=text)
        descriptor.read_only = self.read_only
        if self.low is not None and isinstance(self.default, float):
            descriptor.floating_point_range = [FloatingPointRange(from_value=self.low, to_value=self.high)]
        elif self.low is not None and isinstance(self.default, int) and not isinstance(self.default, bool):
            descriptor.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high), step=1)]
        return descriptor


MODEL_PARAMS = (
    ParamSpec("c_star", 1.0, "aerodynamic parameter C* = rho C_N0 c s^4 / (8 I_b)", "-", *C_STAR_RANGE),
    ParamSpec("i_star", 0.0, "relative wing inertia I* = I_w / I_b (per wing)", "-", *I_STAR_RANGE),
    ParamSpec("u_star", 0.0, "forward-speed parameter U = V_inf t_f / s at stroke_duration", "-", *U_STAR_RANGE),
    ParamSpec("stroke_duration", 0.1, "default down-stroke duration t_f, and the one u_star is given at", "s",
              *STROKE_DURATION_RANGE),
    ParamSpec("profile", "triangular", "wing kinematics family", choices=("triangular", "smooth")),
)


def declare(node: Node, specs: tuple[ParamSpec, ...]) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` and return their current values by name.

    Raises
    ------
    ValueError
        A value given at start-up (``-p``, a parameter file) is out of range, of the wrong type or not allowed.
    """
    for spec in specs:
        try:
            node.declare_parameter(spec.name, spec.default, spec.descriptor())
        except ParameterException as error:
            raise ValueError(f"parameter {spec.name}: {error}") from error
    values = {spec.name: node.get_parameter(spec.name).value for spec in specs}
    problem = check_choices(specs, values)
    if problem:
        raise ValueError(problem)
    return values


def check_choices(specs: tuple[ParamSpec, ...], values: dict[str, Any]) -> str | None:
    """Return why ``values`` break a string choice or are not finite, or None if they are fine."""
    by_name = {spec.name: spec for spec in specs}
    for name, value in values.items():
        spec = by_name.get(name)
        if spec is None:
            continue
        if spec.choices and value not in spec.choices:
            return f"{name} must be one of {', '.join(spec.choices)}, got {value!r}"
        if isinstance(value, float) and not math.isfinite(value):
            return f"{name} must be finite, got {value!r}"
    return None


def merged(node: Node, specs: tuple[ParamSpec, ...], changes: list) -> dict[str, Any]:
    """Current values of ``specs`` with the pending ``changes`` (rclpy Parameter objects) applied."""
    values = {spec.name: node.get_parameter(spec.name).value for spec in specs}
    values.update({p.name: p.value for p in changes if p.name in values})
    return values


def markdown_table(specs: tuple[ParamSpec, ...]) -> str:
    """The README's parameter table for ``specs`` (the README is checked against this, so they never drift)."""
    lines = ["| parameter | default | unit | range / values | description |", "|---|---|---|---|---|"]
    for spec in specs:
        if spec.choices:
            allowed = " \\| ".join(f"`{c}`" for c in spec.choices)
        elif spec.low is not None:
            allowed = f"[{_number(spec.low)}, {_number(spec.high)}]"
        else:
            allowed = ""
        default = str(spec.default)
        if isinstance(spec.default, float):
            default = f"{spec.default:.6g}"
            default += "" if any(c in default for c in ".en") else ".0"
        default = f"`{default}`" if default else '`""`'
        lines.append(f"| `{spec.name}` | {default} | {spec.unit} | {allowed} | {spec.description} |")
    return "\n".join(lines)


def _number(value: float) -> str:
    return str(value) if isinstance(value, int) else f"{value:g}"
