"""Atomic file writing that keeps the previous version.

Annotation and model files must never be lost to a crash or a mistaken save: the new content is
written to a temporary file beside the target, flushed to disk, and renamed over it; an existing
target is first kept as ``<stem>.prev<suffix>`` (``goat.landmarks.json`` -> ``goat.landmarks.prev.json``).
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO


def previous_version_path(path: str | os.PathLike) -> Path:
    """Where :func:`atomic_write` keeps the version it replaced."""
    p = Path(path)
    return p.with_name(f"{p.stem}.prev{p.suffix}")


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], None], keep_previous: bool = True) -> Path:
    """Write a file atomically.

    Args:
        path: target file.
        write: called with a binary file object open for writing; writes the whole content.
        keep_previous: keep an existing target as :func:`previous_version_path`.

    Returns:
        The target path.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes the file private (0600); give it the mode an ordinary new file would get.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_name, 0o666 & ~umask)
        if keep_previous and target.exists():
            _keep_previous(target)
        os.replace(tmp_name, target)
    except BaseException:
        if os.path.exists(tmp_name):
            os.unlink(tmp_name)
        raise
    return target


def _keep_previous(target: Path) -> None:
    """Copy ``target`` to its previous-version path atomically, leaving ``target`` in place (a hard
    link where the file system allows it), so readers never find the file missing."""
    prev = previous_version_path(target)
    fd, tmp_prev = tempfile.mkstemp(prefix=f".{prev.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    os.unlink(tmp_prev)
    try:
        os.link(target, tmp_prev)
    except OSError:
        shutil.copy2(target, tmp_prev)
    os.replace(tmp_prev, prev)


def atomic_write_bytes(path: str | os.PathLike, data: bytes, keep_previous: bool = True) -> Path:
    """Atomically write ``data`` to ``path`` (see :func:`atomic_write`)."""
    return atomic_write(path, lambda f: f.write(data), keep_previous)


def atomic_write_text(path: str | os.PathLike, text: str, keep_previous: bool = True) -> Path:
    """Atomically write UTF-8 ``text`` to ``path`` (see :func:`atomic_write`)."""
    return atomic_write_bytes(path, text.encode("utf-8"), keep_previous)


_VERSION = re.compile(r"^(?P<base>.*?)(?:\.v(?P<n>\d+))?$")


def next_version_path(path: str | os.PathLike) -> Path:
    """The first free versioned name beside a model file: ``goat_model.npz`` -> ``goat_model.v2.npz``,
    ``goat_model.v2.npz`` -> ``goat_model.v3.npz`` (skipping names that exist)."""
    p = Path(path)
    m = _VERSION.match(p.stem)
    base, n = m["base"], int(m["n"] or 1)
    while True:
        n += 1
        candidate = p.with_name(f"{base}.v{n}{p.suffix}")
        if not candidate.exists():
            return candidate
