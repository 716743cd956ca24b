"""Per-servo calibration: device units, and the joint limits the one limit check (:mod:`rollflap_ros.domain.limits`)
applies before a setpoint is encoded.

Joint angles are radians, "down-stroke positive" for each wing (docs/model.md). A calibration maps a
joint angle to the device's own unit (Maestro quarter-microseconds, Dynamixel position ticks, rig
link micro-radians)::

    device = neutral + direction * scale * angle

YAML layout (see ``launch_scripts/calibration/*.yaml``)::

    backend: maestro            # maestro | dynamixel | rig
    device_range: [3968, 8000]  # device units the hardware accepts (optional)
    safe_pose: {right_wing_flap: 0.0, left_wing_flap: 0.0}     # rad
    joints:
      right_wing_flap:
        channel: 0              # Maestro channel / Dynamixel ID / rig link slot
        neutral: 6000           # device units at 0 rad
        scale: 2546.48          # device units per rad (> 0)
        direction: 1            # +1 or -1: sign of device units per down-stroke
        limits: [-0.6, 1.2]     # rad, [min, max]
        max_speed: 12.0         # rad/s (> 0)
      left_wing_flap: {...}
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from rollflap_ros.base import checks
from rollflap_ros.domain.limits import MAX_STEP_TIME, JointLimits, SetpointLimiter
from rollflap_ros.files.errors import FileRefused
from rollflap_ros.files.reading import read_text
from rollflap_ros.files.yaml_doc import load_yaml

__all__ = [
    "BACKENDS",
    "JOINT_NAMES",
    "Calibration",
    "JointCalibration",
    "calibration_from_dict",
    "load_calibration",
]

JOINT_NAMES: tuple[str, str] = ("right_wing_flap", "left_wing_flap")
BACKENDS: tuple[str, ...] = ("maestro", "dynamixel", "rig")

# Floating-point slack when checking that an already-limited angle is inside its limits.
_LIMIT_SLACK = 1e-9
# Largest calibration file read [bytes]: a real one is a few hundred bytes; a parameter naming a huge file (or a
# device such as /dev/zero) must not make the driver read it.
MAX_FILE_BYTES = 64 * 1024
# A value from the file is shown in a message only when it is a number or a short word: a calibration_file parameter
# may name any readable file, whose content must not reach a log (/rosout).
_WORD = re.compile(r"[A-Za-z0-9_.+-]{1,32}")


@dataclass(frozen=True)
class JointCalibration:
    """Calibration of one wing servo.

    Attributes
    ----------
    name
        Joint name (``right_wing_flap`` or ``left_wing_flap``).
    channel
        Maestro channel, Dynamixel ID or rig-link slot.
    neutral
        Device units at 0 rad.
    scale
        Device units per radian, > 0.
    direction
        +1 or -1: the sign of the device-unit change for a down-stroke.
    min_angle, max_angle
        Angle limits in rad (down-stroke positive), ``min_angle < max_angle``.
    max_speed
        Speed limit in rad/s, > 0.
    """

    name: str
    channel: int
    neutral: float
    scale: float
    direction: int
    min_angle: float
    max_angle: float
    max_speed: float

    def to_device(self, angle: float) -> int:
        """Convert an already-limited joint angle [rad] to device units, rounded to the nearest integer that maps
        inside the angle limits.

        Rounding to the nearest unit alone can leave the limits: -0.175 rad at 1273.24 units/rad from 4200 is
        3977.18 units, and 3977 is -0.175144 rad. A value whose nearest unit maps outside is rounded inwards instead,
        so ``from_device(to_device(a))`` is always within [min_angle, max_angle].

        Raises
        ------
        ValueError
            If ``angle`` is not finite or lies outside the angle limits: only setpoints that came out of
            :class:`~rollflap_ros.domain.limits.SetpointLimiter` may be encoded; or if no device unit maps inside the
            limits.
        """
        if not math.isfinite(angle) or not (
            self.min_angle - _LIMIT_SLACK <= angle <= self.max_angle + _LIMIT_SLACK
        ):
            raise ValueError(
                f"{self.name}: angle {angle!r} rad is outside [{self.min_angle}, {self.max_angle}]; "
                "pass setpoints through SetpointLimiter before encoding"
            )
        units = int(round(self.neutral + self.direction * self.scale * angle))
        # One unit towards the inside: +direction raises the angle.
        if self.from_device(units) < self.min_angle:
            units += self.direction
        elif self.from_device(units) > self.max_angle:
            units -= self.direction
        if not self.min_angle <= self.from_device(units) <= self.max_angle:
            raise ValueError(f"{self.name}: no device unit maps inside the limits [{self.min_angle}, "
                             f"{self.max_angle}] rad near {angle!r} rad (limits narrower than one unit?)")
        return units

    def from_device(self, value: int) -> float:
        """Convert device units to a joint angle in rad (down-stroke positive)."""
        return (value - self.neutral) / (self.direction * self.scale)

    @property
    def limits(self) -> JointLimits:
        """This joint's angle and speed limits, for the limit check."""
        return JointLimits(low=self.min_angle, high=self.max_angle, max_speed=self.max_speed)


@dataclass(frozen=True)
class Calibration:
    """Calibration of both wing servos of one backend.

    Attributes
    ----------
    backend
        ``maestro``, ``dynamixel`` or ``rig``.
    right, left
        The two joints' calibrations.
    safe_pose
        (right, left) joint angles in rad the servos hold when streaming stops; inside the limits.
    device_range
        (min, max) device units the hardware accepts, or None if unchecked.
    """

    backend: str
    right: JointCalibration
    left: JointCalibration
    safe_pose: tuple[float, float]
    device_range: tuple[int, int] | None = None

    @property
    def joints(self) -> tuple[JointCalibration, JointCalibration]:
        """(right, left), in the order of :data:`JOINT_NAMES`."""
        return (self.right, self.left)

    def limiter(self, *, max_step_time: float = MAX_STEP_TIME) -> SetpointLimiter:
        """The one limit check (:class:`~rollflap_ros.domain.limits.SetpointLimiter`) with these joints' angle and
        speed limits, starting at the safe pose; ``max_step_time`` [s] is the longest time one step may count for the
        speed limit."""
        return SetpointLimiter(joints=(self.right.limits, self.left.limits), safe_pose=self.safe_pose,
                               max_step_time=max_step_time)


def _shown(value: Any) -> str:
    """How a value read from the file appears in a message: numbers and short words as they are, nothing else."""
    if isinstance(value, (bool, int, float)) or value is None:
        return repr(value)
    if isinstance(value, str) and _WORD.fullmatch(value):
        return repr(value)
    return f"a {type(value).__name__}"


def _keys(keys: set) -> str:
    return "[" + ", ".join(_shown(k) for k in sorted(keys, key=str)) + "]"


def _require(mapping: Mapping[str, Any], key: str, where: str) -> Any:
    if not isinstance(mapping, Mapping) or key not in mapping:
        raise ValueError(f"calibration: missing key '{where}{key}'")
    return mapping[key]


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"calibration: '{key}' must be a finite number, got {_shown(value)}")
    return float(value)


def _integer(value: Any, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"calibration: '{key}' must be an integer, got {_shown(value)}")
    return value


def _pair(value: Any, key: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ValueError(f"calibration: '{key}' must be a list [min, max], got {_shown(value)}")
    low, high = (_number(v, key) for v in value)
    if not low < high:
        raise ValueError(f"calibration: '{key}' needs min < max, got [{low!r}, {high!r}]")
    return low, high


def _joint(name: str, raw: Any) -> JointCalibration:
    where = f"joints.{name}."
    if not isinstance(raw, Mapping):
        checks.fail(f"calibration: 'joints.{name}'", "a mapping")
    channel = _integer(_require(raw, "channel", where), where + "channel")
    if channel < 0:
        checks.fail(f"calibration: '{where}channel'", ">= 0", channel)
    scale = _number(_require(raw, "scale", where), where + "scale")
    if scale <= 0:
        checks.fail(f"calibration: '{where}scale'", "> 0 (use direction for the sign)")
    direction = _integer(_require(raw, "direction", where), where + "direction")
    if direction not in (1, -1):
        checks.fail(f"calibration: '{where}direction'", "+1 or -1", direction)
    low, high = _pair(_require(raw, "limits", where), where + "limits")
    max_speed = _number(_require(raw, "max_speed", where), where + "max_speed")
    if max_speed <= 0:
        checks.fail(f"calibration: '{where}max_speed'", "> 0 rad/s", max_speed)
    unknown = set(raw) - {"channel", "neutral", "scale", "direction", "limits", "max_speed"}
    if unknown:
        raise ValueError(f"calibration: unknown key(s) {_keys(unknown)} under 'joints.{name}'")
    return JointCalibration(
        name=name,
        channel=channel,
        neutral=_number(_require(raw, "neutral", where), where + "neutral"),
        scale=scale,
        direction=direction,
        min_angle=low,
        max_angle=high,
        max_speed=max_speed,
    )


def calibration_from_dict(raw: Any) -> Calibration:
    """Validate a parsed calibration mapping and build a :class:`Calibration`.

    Raises
    ------
    ValueError
        Naming the offending key when anything is missing, of the wrong type or inconsistent.
    """
    if not isinstance(raw, Mapping):
        checks.fail("calibration: top level", "a mapping")
    backend = _require(raw, "backend", "")
    if backend not in BACKENDS:
        raise ValueError(f"calibration: 'backend' must be one of {BACKENDS}, got {_shown(backend)}")
    joints_raw = _require(raw, "joints", "")
    if not isinstance(joints_raw, Mapping):
        checks.fail("calibration: 'joints'", "a mapping")
    unknown = set(joints_raw) - set(JOINT_NAMES)
    if unknown:
        raise ValueError(f"calibration: unknown joint(s) {_keys(unknown)}; expected {JOINT_NAMES}")
    right, left = (_joint(name, _require(joints_raw, name, "joints.")) for name in JOINT_NAMES)
    if right.channel == left.channel:
        raise ValueError("calibration: 'joints.*.channel' must differ between the two wings")

    device_range = None
    if raw.get("device_range") is not None:
        low, high = _pair(raw["device_range"], "device_range")
        device_range = (int(low), int(high))
        for joint in (right, left):
            for limit in (joint.min_angle, joint.max_angle):
                units = joint.to_device(limit)
                if not device_range[0] <= units <= device_range[1]:
                    raise ValueError(
                        f"calibration: 'joints.{joint.name}.limits' value {limit} rad maps to "
                        f"{units} device units, outside 'device_range' {list(device_range)}"
                    )

    safe_raw = _require(raw, "safe_pose", "")
    safe = []
    for joint in (right, left):
        angle = _number(_require(safe_raw, joint.name, "safe_pose."), f"safe_pose.{joint.name}")
        if not joint.min_angle <= angle <= joint.max_angle:
            raise ValueError(
                f"calibration: 'safe_pose.{joint.name}' = {angle} rad is outside 'joints."
                f"{joint.name}.limits' [{joint.min_angle}, {joint.max_angle}]"
            )
        safe.append(angle)
    return Calibration(
        backend=backend, right=right, left=left, safe_pose=(safe[0], safe[1]),
        device_range=device_range,
    )


def load_calibration(path: str | Path) -> Calibration:
    """Load and validate a calibration YAML file.

    Only a regular file of at most :data:`MAX_FILE_BYTES` is read (:func:`rollflap_ros.files.reading.read_text`),
    as strict YAML (:func:`rollflap_ros.files.yaml_doc.load_yaml`: no aliases, no key given twice). No message
    quotes the file: a YAML error names the file, the line and the column; a validation error names the key (and
    shows a value only when it is a number or a short word).

    Raises
    ------
    ValueError
        If the file cannot be read or parsed, or fails validation (message names the key).
    """
    try:
        raw = load_yaml(text=read_text(path=path, max_bytes=MAX_FILE_BYTES, what="the calibration"),
                        source=str(path))
    except FileRefused as exc:
        raise ValueError(f"calibration: {exc}") from None
    return calibration_from_dict(raw)
