"""The ``with`` block of objects that hold a file, a device or a thread and release it in ``close()``."""

from __future__ import annotations

import abc
from typing import TypeVar

_Self = TypeVar("_Self", bound="Closing")


class Closing(abc.ABC):
    """A base for objects with ``close()``: ``with obj as o`` gives ``obj`` itself and closes it when the
    block ends, however it ends (exceptions pass on)."""

    @abc.abstractmethod
    def close(self) -> object:
        """Release what the object holds."""

    def __enter__(self: _Self) -> _Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
