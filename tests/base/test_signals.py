"""catch_stop: the first SIGINT/SIGTERM sets the flag with its name, every later one is ignored."""
from __future__ import annotations

import os
import signal

import pytest

from rollflap_ros.base.signals import StopRequest, catch_stop


@pytest.fixture
def restored_handlers():
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)


def test_the_first_signal_names_the_stop_and_the_later_ones_change_nothing(restored_handlers):
    stop = catch_stop(StopRequest())
    assert not stop.is_set() and stop.signal_name == ""
    os.kill(os.getpid(), signal.SIGTERM)  # delivered to this, the main, thread before kill returns to Python code
    assert stop.is_set() and stop.signal_name == "SIGTERM"
    os.kill(os.getpid(), signal.SIGINT)  # no KeyboardInterrupt: ignored now
    assert stop.signal_name == "SIGTERM"
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN and signal.getsignal(signal.SIGTERM) is signal.SIG_IGN


def test_a_stop_set_by_hand_keeps_its_first_reason():
    stop = StopRequest()
    stop.set("duration")
    stop.set("SIGINT")
    assert stop.signal_name == "duration" and stop.is_set()
