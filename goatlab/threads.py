"""Thread counts, set only where a process or a job begins (the CLI, batch jobs, the apps).

Library functions never change torch's thread count: a setting made inside one would leak into
whatever the process runs next.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads, then restore the previous count."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
