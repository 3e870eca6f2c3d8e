"""Helpers shared by the benchmark scripts: timing a call, and the line that names the machine.

The scripts run as ``.venv/bin/python benchmarks/bench_x.py`` and import this file by putting
``benchmarks/`` on ``sys.path`` first.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def median_time(fn: Callable[[], T], repeats: int) -> tuple[float, T]:
    """Time ``fn``: one warm-up call, then the median wall-clock seconds of ``repeats`` calls.

    Returns:
        ``(seconds, result)``: the median time, and what the warm-up call returned.
    """
    result = fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), result


def machine_line() -> str:
    """``machine: <processor>, <n> cores``, the first line of every benchmark's output."""
    return f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores"
