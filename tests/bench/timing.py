"""How the benchmarks time a call: the median over batches of the CPU time per call."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

BATCHES = 7


def per_call_s(function: Callable[[], Any], calls: int) -> float:
    """CPU seconds per call: the median of BATCHES batches of `calls` calls."""
    means = []
    for _ in range(BATCHES):
        started = time.process_time()
        for _ in range(calls):
            function()
        means.append((time.process_time() - started) / calls)
    return statistics.median(means)
