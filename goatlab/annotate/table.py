"""One table of a whole dataset's landmarks and measurements (CSV), and its reader.

One row per landmark set of each scan (the scan's own set and every annotator's,
:func:`goatlab.annotate.annotators.annotator_sets`). Columns::

    scan, goat, frame, annotator, main, reviewed_by, reviewed_at, placed, unsure, occluded,
    measured_from, quality, <measure>_mm x 6, true_<measure>_mm x 6,
    <landmark>_x_mm, <landmark>_y_mm, <landmark>_z_mm, <landmark>_status, <landmark>_source x 32

- ``scan`` is the scan's path below the dataset; ``goat`` / ``frame`` its goat and frame in the
  synthetic layout (``<goat>/<frame>/scan.ply``), else the scan's stem and "".
- Landmark coordinates are millimetres in the scan's own frame; a landmark not in the set has
  empty cells, an occluded one empty coordinates and its status.
- The six measures (mm) come from the scan's registration when a folder of fits is given
  (``register DATASET --out FITS`` writes ``FITS/<goat>/<frame>/`` or ``FITS/<stem>/``): they belong
  to the scan, so every set's row of the scan repeats them, with the fit folder in ``measured_from``
  and its quality flag. ``true_*`` are a synthetic frame's ground truth (``gt/measurements.json``).

:func:`read_table` reads the landmark sets back (the round trip of :func:`write_table`).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
from pathlib import Path

import numpy as np

from goatlab.annotate.annotators import annotator_sets
from goatlab.annotate.dataset import find_scans, scan_status
from goatlab.io.atomic import atomic_write_text
from goatlab.io.csvfile import read_csv_rows
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import read_json_format
from goatlab.io.landmarks import STATUSES, Landmark, LandmarkSet, Review
from goatlab.measure.measurements import MEASUREMENT_KEYS, MEASUREMENTS_FORMAT
from goatlab.model.skeleton import LANDMARK_NAMES

_SCAN_COLUMNS = ("scan", "goat", "frame", "annotator", "main", "reviewed_by", "reviewed_at", *STATUSES,
                 "measured_from", "quality")  # fmt: skip
_LANDMARK_FIELDS = ("x_mm", "y_mm", "z_mm", "status", "source")
TABLE_COLUMNS: tuple[str, ...] = (
    *_SCAN_COLUMNS, *(f"{k}_mm" for k in MEASUREMENT_KEYS), *(f"true_{k}_mm" for k in MEASUREMENT_KEYS),
    *(f"{n}_{f}" for n in LANDMARK_NAMES for f in _LANDMARK_FIELDS),
)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class TableRow:
    """One row: a landmark set of a scan, with the scan's measurements (mm; None where unknown)."""

    scan: str
    goat: str
    frame: str
    annotator: str
    main: bool
    landmarks: LandmarkSet
    measured_from: str = ""
    quality: str = ""
    measurements: dict[str, float | None] = dataclasses.field(default_factory=dict)
    truth: dict[str, float | None] = dataclasses.field(default_factory=dict)


def _fit_measurements(fits: Path | None, label: str, scan: Path) -> tuple[str, str, dict[str, float | None]]:
    from goatlab.fit.fit_dir import is_complete, read_fit_dir

    if fits is None:
        return "", "", {}
    for folder in (fits / label, fits / scan.stem):
        if is_complete(folder):
            fit = read_fit_dir(folder)
            m = fit.measurements
            return str(folder), str(fit.quality.get("flag", "")), (
                dict.fromkeys(MEASUREMENT_KEYS) if m is None else m.as_dict())
    return "", "", {}


def _truth(scan: Path) -> dict[str, float | None]:
    path = scan.parent / "gt" / "measurements.json"
    if not path.is_file():
        return {}
    data = read_json_format(path, MEASUREMENTS_FORMAT)
    return {k: data.get(k) for k in MEASUREMENT_KEYS}


def dataset_rows(root: str | os.PathLike, fits: str | os.PathLike | None = None) -> tuple[list[TableRow], list[str]]:
    """The table's rows for every scan under ``root`` (and the sets that could not be read).

    Raises:
        GoatlabInputError: no scans under ``root``; a fit folder or truth file that cannot be read.
    """
    fits_dir = None if fits is None else Path(fits)
    if fits_dir is not None and not fits_dir.is_dir():
        raise GoatlabInputError(f"{fits_dir}: no such folder of fits")
    rows, skipped = [], []
    root_path = Path(root)
    for scan in find_scans(root):
        label = scan_status(scan, root).label
        goat, _, frame = label.partition("/") if "/" in label else (scan.stem, "", "")
        where = str(scan.relative_to(root_path)) if root_path.is_dir() else scan.name
        measured_from, quality, measured = _fit_measurements(fits_dir, label, scan)
        truth = _truth(scan)
        for s in annotator_sets(scan):
            if s.landmarks is None:
                skipped.append(s.error)
                continue
            rows.append(TableRow(where, goat, frame, s.annotator, s.main, s.landmarks, measured_from, quality,
                                 measured, truth))  # fmt: skip
    return rows, skipped


def _cell(v: object) -> str:
    if v is None:
        return ""
    return repr(float(v)) if isinstance(v, (float, np.floating)) else str(v)


def write_table(path: str | os.PathLike, rows: list[TableRow]) -> Path:
    """Write the rows as CSV (columns in the module's docstring), atomically."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(TABLE_COLUMNS)
    for r in rows:
        lms = r.landmarks.in_units("mm")
        review = lms.review
        counts = [sum(lm.status == s for lm in lms) for s in STATUSES]
        cells = [r.scan, r.goat, r.frame, r.annotator, "yes" if r.main else "no",
                 review.by if review else "", review.at if review else "", *counts, r.measured_from, r.quality,
                 *(_cell(r.measurements.get(k)) for k in MEASUREMENT_KEYS),
                 *(_cell(r.truth.get(k)) for k in MEASUREMENT_KEYS)]  # fmt: skip
        for n in LANDMARK_NAMES:
            if n not in lms:
                cells += [""] * len(_LANDMARK_FIELDS)
                continue
            lm = lms[n]
            xyz = ["", "", ""] if lm.position is None else [_cell(v) for v in lm.position]
            cells += [*xyz, lm.status, lm.source]
        writer.writerow(cells)
    return atomic_write_text(path, out.getvalue())


def _number(text: str, what: str) -> float | None:
    if text == "":
        return None
    try:
        return float(text)
    except ValueError:
        raise GoatlabInputError(f"{what}: {text!r} is not a number") from None


def read_table(path: str | os.PathLike) -> list[TableRow]:
    """Read a table :func:`write_table` wrote (landmarks in metres).

    Raises:
        GoatlabInputError: naming the file and line: missing columns, bad numbers or statuses.
    """
    p = Path(path)
    table = read_csv_rows(p, "goatlab dataset table", TABLE_COLUMNS, "the table `goatlab table` writes")
    rows = []
    for line, row in enumerate(table, start=2):
        try:
            landmarks = []
            for n in LANDMARK_NAMES:
                status = row[f"{n}_status"]
                if not status:
                    continue
                xyz = [_number(row[f"{n}_{a}_mm"], f"{n}_{a}_mm") for a in "xyz"]
                position = None if any(v is None for v in xyz) else np.array(xyz)
                landmarks.append(Landmark(n, status, position, row[f"{n}_source"]))
            review = Review(row["reviewed_by"], row["reviewed_at"]) if row["reviewed_by"] else None
            scan_name = Path(row["scan"]).name
            lms = LandmarkSet(landmarks, "mm", scan_name, row["annotator"], review).in_units("m")
            measured = {k: _number(row[f"{k}_mm"], f"{k}_mm") for k in MEASUREMENT_KEYS}
            truth = {k: _number(row[f"true_{k}_mm"], f"true_{k}_mm") for k in MEASUREMENT_KEYS}
        except GoatlabInputError as e:
            raise GoatlabInputError(f"{p}: line {line}: {e}") from None
        rows.append(TableRow(row["scan"], row["goat"], row["frame"], row["annotator"], row["main"] == "yes", lms,
                             row["measured_from"], row["quality"], measured, truth))  # fmt: skip
    return rows
