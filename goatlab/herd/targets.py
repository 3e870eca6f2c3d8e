"""Where a measuring command records its measurements (``--herd DB`` on measure, register, fit-rgbd):
the herd file, the rule naming each source's goat, the date, checked before any work."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from goatlab.herd.fits import record_from_fit_dir
from goatlab.herd.goat_ids import GoatIdRule, read_ear_tags
from goatlab.herd.records import HERD_SUFFIXES, GoatInfo, HerdDB, HerdRecord, parse_when
from goatlab.io.errors import GoatlabInputError, naming
from goatlab.io.paths import check_output_file
from goatlab.measure.measurements import Measurements


@dataclasses.dataclass
class HerdTarget:
    """Where and how a measuring command records: the herd file, the goat rule, the date, the goats found."""

    path: Path
    rule: GoatIdRule
    when: str | None  # ISO 8601 (parse_when), None: the time of recording
    goats: dict[str, GoatInfo]  # source -> its goat

    @classmethod
    def open(
        cls, herd: str | os.PathLike, goat: str | None, goat_pattern: str | None, ear_tags: str | None,
        date: str | None, sources: Sequence[str] = (), batch: bool = False,
    ) -> HerdTarget:  # fmt: skip
        """The herd file ``herd`` (made on the first record), the goat rule (an ID, a path pattern and
        / or an ear-tag list) and the date, with the goat of each of ``sources`` resolved.

        Raises:
            GoatlabInputError: a file that is not a herd, an unreadable ear-tag list, a bad rule, a
                source naming no goat, or one ID for the many goats of a dataset (``batch``).
        """
        path = check_output_file(herd, HERD_SUFFIXES)
        if path.exists() and path.stat().st_size:
            HerdDB(path, create=False).close()  # a file that is not a herd is refused before any work
        tags = read_ear_tags(ear_tags) if ear_tags else None
        with naming(path):
            rule = GoatIdRule(goat, goat_pattern, tags)
        if batch and not rule.per_source:
            raise GoatlabInputError(f"{path}: a dataset holds many goats: name each by --goat-pattern or --ear-tags, "
                                    "not one --goat")  # fmt: skip
        goats = {str(s): rule.info_for(s) for s in sources}
        return cls(path, rule, parse_when(date) if date else None, goats)

    def has_record_of(self, fit_dir: str) -> bool:
        """Whether the herd file holds a record of the fit folder ``fit_dir`` already."""
        if not self.path.exists() or not self.path.stat().st_size:
            return False
        with HerdDB(self.path, create=False) as db:
            return db.has_result(fit_dir)

    def record(
        self, source: str, command: str, fit_dir: str | None = None, measurements: Measurements | None = None,
        quality: Mapping | None = None,
    ) -> tuple[HerdRecord, int]:  # fmt: skip
        """Add one measurement to the herd file (its own transaction): a fit folder's, or
        ``measurements`` (mm) of a mesh, with the
        fit's ``quality`` when the mesh is a fit's.

        Returns:
            The record and its number in the file.
        """
        info = self.goats.get(str(source)) or self.rule.info_for(source)
        if fit_dir is not None:
            record = record_from_fit_dir(fit_dir, info.goat_id, str(source), command, self.when)
        else:
            record = HerdRecord.from_fit(info.goat_id, str(source), command, measurements, None, quality, self.when)
        with HerdDB(self.path) as db:
            if info.ear_tag is not None:
                db.set_goat(info)
            number = db.add(record)
        return record, number
