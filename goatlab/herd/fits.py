"""Herd records from what the fitting commands wrote: a fit folder (``register``, ``fit-rgbd``)."""

from __future__ import annotations

import os
from pathlib import Path

from goatlab.herd.records import HerdRecord
from goatlab.io.jsonfile import read_json_format
from goatlab.measure.measurements import MEASUREMENT_KEYS, MEASUREMENTS_FORMAT


def record_from_fit_dir(
    fit_dir: str | os.PathLike, goat_id: str, source: str, command: str, measured_at: str | None = None
) -> HerdRecord:
    """The record of a finished fit folder: the measures it reports with their sd, and its quality.

    The reported measures are those of ``measurements.json`` when the folder has one (a single-view
    fit's, with the posterior sd; a sequence's robust aggregate, with its standard errors), else those
    of ``fit.json`` (a registration's, without sd). The quality flag is ``fit.json``'s (for a
    sequence: the kept frame's).

    Raises:
        GoatlabInputError: not a finished, readable fit folder.
    """
    from goatlab.fit.fit_dir import read_fit_dir

    p = Path(fit_dir)
    fit = read_fit_dir(p)
    values = None if fit.measurements is None else fit.measurements.as_dict()
    std = None
    if (p / "measurements.json").is_file():
        reported = read_json_format(p / "measurements.json", MEASUREMENTS_FORMAT)
        values = {k: reported.get(k) for k in MEASUREMENT_KEYS}
        std = reported.get("std") if isinstance(reported.get("std"), dict) else None
    quality = {"flag": fit.quality.get("flag", "unchecked"), "reasons": fit.quality.get("reasons", [])}
    return HerdRecord.from_fit(goat_id, source, command, values or {}, std, quality, measured_at, str(p))
