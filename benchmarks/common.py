"""Helpers shared by the benchmark scripts: timing a call, the line that names the machine, and a
script's numeric options.

The scripts run as ``.venv/bin/python benchmarks/bench_x.py`` and import this file by putting
``benchmarks/`` on ``sys.path`` first.
"""

from __future__ import annotations

import argparse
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


def run_with_options(main: Callable[..., object], doc: str, **defaults: int | float) -> None:
    """Run ``main`` with numeric options read from the command line: ``--board-poses N`` for the
    default ``board_poses=48``, of the default's type.

    Args:
        main: the benchmark, called with one keyword argument per option.
        doc: the script's docstring (its first line is the command's description).
        defaults: each option's default value.
    """
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    for name, default in defaults.items():
        ap.add_argument("--" + name.replace("_", "-"), type=type(default), default=default)
    main(**vars(ap.parse_args()))
