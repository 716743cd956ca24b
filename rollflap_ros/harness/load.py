"""CPU-bound load beside a run: what a busy lab PC does to the host's timing, for the tests and the benchmarks.

``with cpu_load(processes=2, seconds=120.0): ...`` starts that many processes that spin (``while`` loops at the
caller's own priority, as another program on the lab PC would), each ending by itself after ``seconds`` at the latest
(so a test killed hard leaves nothing behind for long), and stops them when the block ends.
"""
from __future__ import annotations

import contextlib
import multiprocessing
import time
from typing import Iterator

from rollflap_ros.base import checks

__all__ = ["cpu_load"]


def _spin(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


@contextlib.contextmanager
def cpu_load(*, processes: int, seconds: float) -> Iterator[list[multiprocessing.Process]]:
    """Spin ``processes`` CPU-bound processes while the block runs, each for at most ``seconds`` [s].

    Parameters
    ----------
    processes
        How many (>= 0; 0 runs the block without load).
    seconds
        Longest life of each, s (> 0): the bound if the block outlives it or the caller dies.
    """
    checks.integer("cpu_load: processes", processes, minimum=0)
    checks.positive("cpu_load: seconds", seconds, unit="s")
    context = multiprocessing.get_context("spawn")
    loaders = [context.Process(target=_spin, args=(seconds,), daemon=True, name=f"cpu-load-{k}")
               for k in range(processes)]
    try:
        for loader in loaders:
            loader.start()
        yield loaders
    finally:
        for loader in loaders:
            if loader.is_alive():
                loader.terminate()
        for loader in loaders:
            loader.join(5.0)
