"""Argument checks shared by the whole package: each raises ValueError ``"<name> must be <requirement>, got <value>"``.

Use them at the top of a constructor or function, one call per argument::

    checks.positive("stroke_duration", stroke_duration, unit="s")
    checks.within("sweep_right", sweep_right, 0.0, MAX_SWEEP, unit="rad")
    checks.fractions("peak", peaks)  # a whole array at once

The scalar checks return the value, so a check can stand in an assignment. The array checks (``all_*``,
:func:`fractions`) test every element and leave the value out of the message (an array may be large). Bools are not
numbers here: ``True`` is refused wherever a number (or an integer) is asked for, and only a bool passes
:func:`boolean`. A requirement none of the checks states is refused with :func:`fail`, which words it the same way::

    if not 0.0 < max_sweep <= MAX_SWEEP:
        checks.fail("max_sweep", "in (0, pi] rad", max_sweep)

so a bad argument reads the same wherever in the package it is refused.
"""
from __future__ import annotations

import math
from typing import NoReturn

import numpy as np
from numpy.typing import ArrayLike

_NO_VALUE = object()


def fail(name: str, requirement: str, value: object = _NO_VALUE) -> NoReturn:
    """Raise ValueError ``"<name> must be <requirement>, got <value!r>"`` (without ", got …" when no value is given)."""
    got = "" if value is _NO_VALUE else f", got {value!r}"
    raise ValueError(f"{name} must be {requirement}{got}")


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def _is_real(value: object) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def finite(name: str, value: float) -> float:
    """``value`` if it is a finite real number, else ValueError "<name> must be a finite number"."""
    if not (_is_real(value) and math.isfinite(value)):
        fail(name, "a finite number", value)
    return value


def positive(name: str, value: float, *, unit: str = "", allow_inf: bool = False) -> float:
    """``value`` if it is a real number > 0 (and finite unless ``allow_inf``), else ValueError.

    The requirement reads "finite and > 0 <unit>", or "> 0 <unit>" with ``allow_inf``.
    """
    if not (_is_real(value) and value > 0.0 and (allow_inf or value < math.inf)):
        fail(name, ("> 0" if allow_inf else "finite and > 0") + _unit(unit), value)
    return value


def non_negative(name: str, value: float, *, unit: str = "") -> float:
    """``value`` if it is a finite real number >= 0, else ValueError "<name> must be finite and >= 0 <unit>"."""
    if not (_is_real(value) and 0.0 <= value < math.inf):
        fail(name, "finite and >= 0" + _unit(unit), value)
    return value


def positive_or_none(name: str, value: float | None, *, unit: str = "") -> float | None:
    """``value`` if it is None or a finite real number > 0, else ValueError "<name> must be None or a finite
    number > 0 <unit>"."""
    if value is not None and not (_is_real(value) and 0.0 < value < math.inf):
        fail(name, "None or a finite number > 0" + _unit(unit), value)
    return value


def within(name: str, value: float, low: float, high: float, *, unit: str = "") -> float:
    """``value`` if it is a real number in [low, high], else ValueError "<name> must be within [low, high] <unit>"."""
    if not (_is_real(value) and low <= value <= high):
        fail(name, f"within [{low:g}, {high:g}]{_unit(unit)}", value)
    return value


def fraction(name: str, value: float) -> float:
    """``value`` if it is a real number in [0, 1] (a fraction of the stroke), else ValueError "<name> must be in
    [0, 1] (fraction of the stroke)"."""
    if not (_is_real(value) and 0.0 <= value <= 1.0):
        fail(name, "in [0, 1] (fraction of the stroke)", value)
    return value


def integer(name: str, value: int, *, minimum: int) -> int:
    """``value`` if it is an integer >= ``minimum``, else ValueError "<name> must be an integer >= <minimum>".

    Parameters
    ----------
    name : str
        The argument's name, as the message shows it.
    value : int
        The argument: a Python or NumPy integer (a bool is not one).
    minimum : int
        The smallest value accepted (a count, so no unit).

    Returns
    -------
    int
        ``value``, unchanged.

    Raises
    ------
    ValueError
        ``value`` is not an integer, is a bool, or is below ``minimum``.
    """
    if not (isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) and value >= minimum):
        fail(name, f"an integer >= {minimum}", value)
    return value


def boolean(name: str, value: bool) -> bool:
    """``value`` if it is a bool, else ValueError "<name> must be a bool".

    Parameters
    ----------
    name : str
        The argument's name, as the message shows it.
    value : bool
        The argument: ``True`` or ``False`` (not 0, 1 or a NumPy bool).

    Returns
    -------
    bool
        ``value``, unchanged.

    Raises
    ------
    ValueError
        ``value`` is not a bool.
    """
    if not isinstance(value, bool):
        fail(name, "a bool", value)
    return value


def all_non_negative(name: str, values: ArrayLike, *, unit: str = "") -> None:
    """ValueError "<name> must be finite and >= 0 <unit>" unless every element of ``values`` is."""
    values = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(values)) or np.any(values < 0.0):
        fail(name, "finite and >= 0" + _unit(unit))


def fractions(name: str, values: ArrayLike) -> None:
    """ValueError "<name> must be in [0, 1] (fraction of the stroke)" unless every element of ``values`` is."""
    values = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(values)) or np.any((values < 0.0) | (values > 1.0)):
        fail(name, "in [0, 1] (fraction of the stroke)")
