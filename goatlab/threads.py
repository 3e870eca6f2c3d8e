"""Thread counts, set only where a process or a job begins (the CLI, batch jobs, the apps), or for a
block that restores them after (the contexts here).

Library functions never change a thread count outright: a setting made inside one would leak into
whatever the process runs next.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator

import torch
from threadpoolctl import ThreadpoolController


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads, then restore the previous count."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@functools.lru_cache(maxsize=1)
def _blas_libraries() -> ThreadpoolController:
    """The BLAS libraries loaded in this process (found once: the search takes milliseconds)."""
    return ThreadpoolController()


@contextlib.contextmanager
def blas_threads(n: int) -> Iterator[None]:
    """Run the block with numpy's (and scipy's) BLAS on ``n`` threads, then restore their counts."""
    with _blas_libraries().limit(limits=n, user_api="blas"):
        yield
