"""Timing a piece of work as the benchmarks report it: the median of runs, never the best."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_seconds(work: Callable[[], object], runs: int, *, warm_up: bool = True) -> float:
    """The median wall time (s) of ``runs`` runs of ``work``, after one run not timed when
    ``warm_up`` (compiled kernels, the page cache)."""
    if warm_up:
        work()
    seconds = []
    for _ in range(runs):
        started = time.perf_counter()
        work()
        seconds.append(time.perf_counter() - started)
    return statistics.median(seconds)
