"""Output paths checked before any work: a command that cannot write its result says so at once,
in one line, and leaves nothing behind (no folder made, no partial file)."""

from __future__ import annotations

import os
from pathlib import Path

from goatlab.io.errors import GoatlabInputError


def _nearest_existing(p: Path) -> Path:
    """``p`` or its nearest ancestor that exists (the folder a new path would be made in)."""
    p = p.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_creatable(p: Path) -> None:
    """A path that does not exist yet can be made: its nearest existing ancestor is a writable folder."""
    anc = _nearest_existing(p)
    if not anc.is_dir():
        raise GoatlabInputError(f"{p}: cannot be written: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise GoatlabInputError(f"{p}: cannot be written: no permission to write in {anc}")


def check_output_file(path: str | os.PathLike, suffixes: tuple[str, ...] = ()) -> Path:
    """Check that a file can be written (made, or replaced) at ``path``.

    Args:
        path: the output file.
        suffixes: accepted suffixes (lower case, with the dot); empty accepts any.

    Raises:
        GoatlabInputError: a folder at ``path``, a wrong suffix, a parent that is a file, or no
            permission to write.
    """
    p = Path(path)
    if p.is_dir():
        raise GoatlabInputError(f"{p}: is a folder; give a file name")
    if suffixes and p.suffix.lower() not in suffixes:
        raise GoatlabInputError(f"{p}: the output file must end in {' or '.join(suffixes)}")
    if p.exists():
        if not os.access(p, os.W_OK) or not os.access(p.parent, os.W_OK | os.X_OK):
            raise GoatlabInputError(f"{p}: no permission to replace this file")
    else:
        _check_creatable(p)
    return p


def check_output_folder(path: str | os.PathLike, empty: bool = False) -> Path:
    """Check that a folder can be written (made, or added to) at ``path``.

    Args:
        path: the output folder.
        empty: the folder must be new or empty (so nothing of the user's is overwritten).

    Raises:
        GoatlabInputError: a file at ``path`` or above it, a non-empty folder when ``empty``, or no
            permission to write.
    """
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise GoatlabInputError(f"{p}: exists and is not a folder")
        if empty and any(p.iterdir()):
            raise GoatlabInputError(f"{p}: output folder exists and is not empty (choose a new one)")
        if not os.access(p, os.W_OK | os.X_OK):
            raise GoatlabInputError(f"{p}: no permission to write in this folder")
    else:
        _check_creatable(p)
    return p


def remove_empty_folders(root: str | os.PathLike) -> None:
    """Remove ``root`` and the folders under it that hold no file (after work that wrote nothing)."""
    r = Path(root)
    if not r.is_dir():
        return
    for folder in sorted((p for p in r.rglob("*") if p.is_dir()), key=lambda p: len(p.parts), reverse=True):
        if not any(folder.iterdir()):
            folder.rmdir()
    if not any(r.iterdir()):
        r.rmdir()
