"""The package's argument checks: what each accepts, and the one message form "<name> must be <requirement>, got
<value>" each refuses with."""

import math
import re

import numpy as np
import pytest

from rollflap_ros.base import checks


def _refused(call, message: str) -> None:
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        call()


def test_fail_words_the_requirement_with_and_without_the_value():
    _refused(lambda: checks.fail("max_sweep", "in (0, pi] rad", 4.0), "max_sweep must be in (0, pi] rad, got 4.0")
    _refused(lambda: checks.fail("profile", "one of ('a', 'b')", "c"), "profile must be one of ('a', 'b'), got 'c'")
    _refused(lambda: checks.fail("tau", "in [0, 1]"), "tau must be in [0, 1]")
    _refused(lambda: checks.fail("x", "set", None), "x must be set, got None")  # None is a value like any other


@pytest.mark.parametrize("value", [0.0, -3, 2.5, np.float64(1e300), np.int64(7)])
def test_finite_returns_a_finite_number(value):
    assert checks.finite("x", value) is value


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, True, "1", None, np.array(1.0)])
def test_finite_refuses_anything_else(value):
    _refused(lambda: checks.finite("x", value), f"x must be a finite number, got {value!r}")


def test_positive_and_its_unit():
    assert checks.positive("t", 0.1, unit="s") == 0.1
    assert checks.positive("t", math.inf, allow_inf=True) == math.inf
    _refused(lambda: checks.positive("t", 0.0, unit="s"), "t must be finite and > 0 s, got 0.0")
    _refused(lambda: checks.positive("t", math.inf), "t must be finite and > 0, got inf")
    _refused(lambda: checks.positive("t", -1.0, allow_inf=True), "t must be > 0, got -1.0")
    _refused(lambda: checks.positive("t", True), "t must be finite and > 0, got True")


def test_non_negative_and_positive_or_none():
    assert checks.non_negative("u", 0.0) == 0.0
    _refused(lambda: checks.non_negative("u", -1e-9, unit="rad"), "u must be finite and >= 0 rad, got -1e-09")
    _refused(lambda: checks.non_negative("u", math.nan), "u must be finite and >= 0, got nan")
    assert checks.positive_or_none("v", None) is None
    assert checks.positive_or_none("v", 2.0, unit="rad/s") == 2.0
    _refused(lambda: checks.positive_or_none("v", 0.0, unit="rad/s"),
             "v must be None or a finite number > 0 rad/s, got 0.0")


def test_within_formats_the_bounds_with_g_and_the_value_with_repr():
    assert checks.within("d", 0.005, 0.005, 10.0, unit="s") == 0.005
    _refused(lambda: checks.within("d", 10.5, 0.005, 10.0, unit="s"), "d must be within [0.005, 10] s, got 10.5")
    value = np.float64(-1.0)
    _refused(lambda: checks.within("n", value, 0, 255), f"n must be within [0, 255], got {value!r}")
    _refused(lambda: checks.within("n", False, 0, 1), "n must be within [0, 1], got False")


def test_fraction_and_the_array_checks():
    assert checks.fraction("p", 1.0) == 1.0
    _refused(lambda: checks.fraction("p", 1.5), "p must be in [0, 1] (fraction of the stroke), got 1.5")
    checks.all_non_negative("sweep", [0.0, 1.0], unit="rad")
    checks.fractions("peak", np.array([0.0, 0.5, 1.0]))
    _refused(lambda: checks.all_non_negative("sweep", [0.0, -1.0], unit="rad"), "sweep must be finite and >= 0 rad")
    _refused(lambda: checks.all_non_negative("sweep", [math.nan]), "sweep must be finite and >= 0")
    _refused(lambda: checks.fractions("peak", [0.5, 1.5]), "peak must be in [0, 1] (fraction of the stroke)")


@pytest.mark.parametrize("value", [3, 10**20, np.int64(3), np.uint8(200)])
def test_integer_returns_an_integer_at_least_the_minimum(value):
    assert checks.integer("n_steps", value, minimum=3) is value


@pytest.mark.parametrize("value, minimum", [(2, 3), (-1, 0), (3.0, 1), (True, 1), (np.bool_(True), 1), ("3", 1),
                                            (None, 1), (np.float64(4.0), 1)])
def test_integer_refuses_a_smaller_one_a_bool_and_a_non_integer(value, minimum):
    _refused(lambda: checks.integer("n_steps", value, minimum=minimum),
             f"n_steps must be an integer >= {minimum}, got {value!r}")


@pytest.mark.parametrize("value", [True, False])
def test_boolean_returns_a_bool(value):
    assert checks.boolean("widen", value) is value


@pytest.mark.parametrize("value", [0, 1, np.bool_(True), "true", None])
def test_boolean_refuses_anything_else(value):
    _refused(lambda: checks.boolean("widen", value), f"widen must be a bool, got {value!r}")
