"""ClockMap: the offset of a remote clock from its frames' arrivals (minimum delay, slew-limited), uint32 wrap."""
from __future__ import annotations

import math
import random

import pytest

from rollflap_ros.hardware.clock_map import ClockMap


def test_the_offset_is_the_latency_floor_and_survives_the_wrap():
    clock = ClockMap(window=1.0)
    rng = random.Random(3)
    start_us = 2**32 - 100_000  # the uint32 stamp wraps 0.1 s in
    floor = 0.0007  # one-way delay floor; the device clock is 50 s ahead of the host's
    hosts = []
    for k in range(300):
        host = 0.002 * k
        hosts.append(clock.observe(stamp_us=(start_us + 2000 * k) & 0xFFFFFFFF,
                                   arrival=50.0 + host + floor + (0.0 if k in (0, 50) else rng.uniform(0.0002, 0.006))))
    assert [b - a for a, b in zip(hosts, hosts[1:])] == pytest.approx([0.002] * 299)  # no 4295 s jump at the wrap
    # hosts[0] is the unwrapped first stamp (4294.867296 s): device time = host time + 50 s + the floor.
    assert clock.estimate + hosts[0] == pytest.approx(50.0 + floor)  # the fastest frame, not the mean delay
    assert clock.offset + hosts[0] == pytest.approx(50.0 + floor, abs=1e-5)  # the slewed offset has caught up
    # The floor leaves the window: the estimate rises to the next-fastest frame, the offset follows at the slew rate.
    before = clock.offset
    clock.observe(stamp_us=(start_us + 2000 * 1000) & 0xFFFFFFFF, arrival=50.0 + 2.0 + floor + 0.005)
    assert clock.estimate - before == pytest.approx(0.005)
    assert 0.0 < clock.offset - before <= clock.slew * 1.41 < 0.005
    # The emulator gave up 12 ms of real time (an overrun): its clock now reads 12 ms less for the same host time.
    estimate, offset = clock.estimate, clock.offset
    clock.shift(seconds=-0.012)
    assert (clock.estimate, clock.offset) == pytest.approx((estimate - 0.012, offset - 0.012))


def test_bad_settings():
    for kwargs in ({"window": 0.0}, {"slew": 0.0}, {"window": math.inf}):
        with pytest.raises(ValueError, match="ClockMap"):
            ClockMap(**kwargs)
