"""Declarative ROS parameters: one table per node with units, defaults, ranges and allowed values.

rclpy enforces the numeric ranges itself (a set outside the range is rejected with a reason); the string choices are
checked by :func:`check_choices`, which nodes call from their on-set-parameters callback.

Whole numbers: a user types ``-p c_star:=2`` (or ``c_star: 2`` in a parameters file, ``c_star:=2`` as a launch
argument, ``ros2 param set /planner c_star 2``), and ROS hands over an INTEGER where a DOUBLE is declared, which
rclpy refuses ("expecting type 'DOUBLE'"). Every parameter declared through :func:`declare_spec` (so every node's:
:func:`declare` uses it, the driver calls it itself) takes a whole number for a double parameter as that float, at
start-up and at run time; the range still applies to it, and a bool or a string is still refused:

- at start-up, :func:`declare_spec` converts an INTEGER start-up value of a double parameter before the parameter is
  declared (:func:`startup_value` reads it through rclpy's public API);
- at run time, the node's one pre-set-parameters callback (:func:`accept_whole_numbers`, installed by the first
  :func:`declare_spec`) turns an INTEGER value for a declared DOUBLE parameter into a DOUBLE one before rclpy checks
  the type (``Node.add_pre_set_parameters_callback``: rclpy >= 4, so Jazzy's rclpy 7 and Kilted's rclpy 9 alike; it
  runs for ``set_parameters``, ``set_parameters_atomically`` and the parameter services).
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidParameterTypeException, ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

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
            declare_spec(node, spec)
        except ParameterException as error:
            raise ValueError(f"parameter {spec.name}: {error}") from error
    values = {spec.name: node.get_parameter(spec.name).value for spec in specs}
    problem = check_choices(specs, values)
    if problem:
        raise ValueError(problem)
    return values


def declare_spec(node: Node, spec: ParamSpec) -> Parameter:
    """Declare one parameter ``spec`` on ``node`` with its start-up value (``-p``, a parameters file, a launch file),
    a whole number for a double parameter taken as that float; return the declared parameter.

    The first call on a node installs its pre-set-parameters callback (:func:`accept_whole_numbers`), so that the
    same holds for every later change. Declare before adding an on-set-parameters callback: a start-up value that is
    a whole number is read by declaring the name once more (:func:`startup_value`), which that callback would see.

    Raises
    ------
    rclpy.exceptions.ParameterException
        The start-up value is of the wrong type (a bool or a string for a double, ...) or out of range, as from
        ``Node.declare_parameter``.
    """
    accept_whole_numbers(node)
    try:
        return node.declare_parameter(spec.name, spec.default, spec.descriptor())
    except InvalidParameterTypeException:
        if not _is_double(spec):
            raise
        value = startup_value(node, name=spec.name)
        if not _whole_number(value):
            raise
    # The same checks (type, range, read-only) as any start-up value, on the converted one.
    return node.declare_parameter(spec.name, float(value), spec.descriptor(), ignore_override=True)


def startup_value(node: Node, *, name: str) -> Any:
    """The value given to the not yet declared parameter ``name`` at start-up (None if none was given).

    Read with rclpy's public API, the same on every distro: the name is declared dynamically typed (so any start-up
    value is taken as it is), read and undeclared again.
    """
    probe = ParameterDescriptor(name=name, dynamic_typing=True)
    value = node.declare_parameter(name, None, probe).value
    node.undeclare_parameter(name)
    return value


# Nodes whose pre-set-parameters callback is installed (one per node: rclpy concatenates what several return).
_ACCEPTING: weakref.WeakSet = weakref.WeakSet()


def accept_whole_numbers(node: Node) -> None:
    """Make ``node`` take a whole number set for any of its DOUBLE parameters as that float (idempotent).

    Installs one pre-set-parameters callback: in each change, an INTEGER value for a declared, statically typed
    DOUBLE parameter becomes the DOUBLE of the same value, which rclpy then checks as any double (its range, the
    node's on-set-parameters callbacks). Every other value passes unchanged: a bool, a string or an integer for an
    integer parameter is refused or taken as before.
    """
    if node in _ACCEPTING:
        return
    _ACCEPTING.add(node)

    # A weak reference: a callback that held the node would make a cycle, and a node whose constructor stopped at a
    # bad start-up parameter would then live on until rclpy's shutdown destroyed it half-built (a traceback, exit 1).
    node_ref = weakref.ref(node)

    def whole_numbers_as_doubles(parameters: list[Parameter]) -> list[Parameter]:
        owner = node_ref()
        return parameters if owner is None else [_as_double(owner, parameter) for parameter in parameters]

    node.add_pre_set_parameters_callback(whole_numbers_as_doubles)


def _as_double(node: Node, parameter: Parameter) -> Parameter:
    """``parameter`` as a DOUBLE if it is an INTEGER for a declared DOUBLE parameter of ``node``, else itself."""
    if parameter.type_ is not Parameter.Type.INTEGER or not node.has_parameter(parameter.name):
        return parameter
    descriptor = node.describe_parameter(parameter.name)
    if descriptor.dynamic_typing or descriptor.type != ParameterType.PARAMETER_DOUBLE:
        return parameter
    return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))


def _is_double(spec: ParamSpec) -> bool:
    return isinstance(spec.default, float)


def _whole_number(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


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
