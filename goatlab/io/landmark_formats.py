"""Landmark files of every kind goatlab reads and writes, chosen by the file name.

| format | file | module |
|---|---|---|
| ``json`` | ``*.landmarks.json`` (any ``.json`` but ``.mrk.json``) | :mod:`goatlab.io.landmarks` |
| ``pp`` | MeshLab PickPoints ``*.pp`` (metres) | :mod:`goatlab.io.landmarks` |
| ``mrk`` | 3D Slicer Markups ``*.mrk.json`` | :mod:`goatlab.io.slicer_markups` |
| ``csv`` | ``*.csv`` (name, x, y, z, status, units, frame, source) | :mod:`goatlab.io.landmark_csv` |

Each reader returns metres in the scan's frame; each writer round-trips through its reader (names,
statuses, sources, positions to float precision; CSV and .pp do not keep the annotator and review).
"""

from __future__ import annotations

import os
from pathlib import Path

from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmark_csv import read_landmarks_csv, write_landmarks_csv
from goatlab.io.landmarks import LandmarkSet, read_landmarks, read_pp, write_landmarks, write_pp
from goatlab.io.slicer_markups import MRK_SUFFIX, read_mrk, write_mrk

LANDMARK_FORMATS: tuple[str, ...] = ("json", "pp", "mrk", "csv")
FORMAT_SUFFIXES = {"json": ".landmarks.json", "pp": ".pp", "mrk": MRK_SUFFIX, "csv": ".csv"}


def landmark_format_of(path: str | os.PathLike) -> str:
    """The format a file name stands for (see the table above).

    Raises:
        GoatlabInputError: a name none of them ends in.
    """
    name = Path(path).name.lower()
    if name.endswith(MRK_SUFFIX):
        return "mrk"
    for fmt, suffix in (("json", ".json"), ("pp", ".pp"), ("csv", ".csv")):
        if name.endswith(suffix):
            return fmt
    raise GoatlabInputError(f"{path}: not a landmark file name (expected .landmarks.json, .pp, .mrk.json or .csv)")


def read_landmarks_any(path: str | os.PathLike, allow_extra: bool = False) -> LandmarkSet:
    """Read a landmark file of any of the formats, by its name; metres.

    Raises:
        GoatlabInputError: as the format's reader, or a name of no known format.
    """
    fmt = landmark_format_of(path)
    readers = {"json": read_landmarks, "pp": read_pp, "mrk": read_mrk, "csv": read_landmarks_csv}
    return readers[fmt](path, allow_extra=allow_extra)


def write_landmarks_any(
    path: str | os.PathLike, landmarks: LandmarkSet, fmt: str | None = None, *, units: str = "mm",
    coordinate_system: str = "LPS",
) -> Path:  # fmt: skip
    """Write ``landmarks`` in ``fmt`` (default: by the file name), atomically.

    Args:
        units: for ``json``, ``pp`` and ``csv`` (``"mm"`` or ``"m"``); ``mrk`` is always mm.
        coordinate_system: for ``mrk``: ``"LPS"`` or ``"RAS"``.
    """
    fmt = fmt or landmark_format_of(path)
    if fmt not in LANDMARK_FORMATS:
        raise GoatlabInputError(f"unknown landmark format {fmt!r} (expected one of {', '.join(LANDMARK_FORMATS)})")
    if fmt == "mrk":
        return write_mrk(path, landmarks, coordinate_system)
    if fmt == "csv":
        return write_landmarks_csv(path, landmarks, units)
    return (write_pp if fmt == "pp" else write_landmarks)(path, landmarks.in_units(units))


def read_landmark_file(path: str | os.PathLike) -> LandmarkSet:
    """A landmark file of any kind goatlab reads: goatlab ``*.landmarks.json``, MeshLab ``.pp``
    (metres), 3D Slicer ``.mrk.json`` or CSV (the formats above); a name of none of
    these reads as goatlab JSON.

    Raises:
        GoatlabInputError: as the format's reader.
    """
    p = Path(path)
    try:
        landmark_format_of(p)
    except GoatlabInputError:
        return read_landmarks(p)
    return read_landmarks_any(p)
