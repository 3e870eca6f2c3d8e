"""The error type for user mistakes (bad files, wrong units, unknown names).

The CLI prints its message as one line and exits non-zero, without a traceback; messages name the
file and the problem.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


class GoatlabInputError(ValueError):
    """Bad input from the user: the message is one line that names the file and the problem."""


@contextlib.contextmanager
def naming(*paths: str | os.PathLike) -> Iterator[None]:
    """Make a refusal raised inside name the files it is about: its message is prefixed with
    ``paths`` unless it names one of them already."""
    try:
        yield
    except GoatlabInputError as e:
        message = str(e)
        if any(Path(p).name in message for p in paths):
            raise
        first, *others = paths
        also = f" (with {', '.join(str(o) for o in others)})" if others else ""
        raise GoatlabInputError(f"{first}{also}: {message}") from None
