"""Herd records: every measurement of every goat over a season, in one SQLite file per herd.

- :mod:`goatlab.herd.records`: the file, its records, transactional writes;
- :mod:`goatlab.herd.goat_ids`: which goat a source shows (typed, a file-name pattern, ear tags);
- :mod:`goatlab.herd.targets`: where a measuring command records (the file, the goat rule, the date);
- :mod:`goatlab.herd.fits`: the record of a fit folder;
- :mod:`goatlab.herd.goat_prior`: a goat's own shape prior from her good records;
- :mod:`goatlab.herd.reference`: the breed's reference range by age;
- :mod:`goatlab.herd.report`: growth charts; :mod:`goatlab.herd.export`: CSV.
"""

from goatlab.herd.goat_ids import EarTags, GoatIdRule, read_ear_tags
from goatlab.herd.records import HERD_FORMAT, QUALITY_FLAGS, GoatInfo, HerdDB, HerdRecord, now_utc, parse_when

__all__ = ["HERD_FORMAT", "QUALITY_FLAGS", "EarTags", "GoatIdRule", "GoatInfo", "HerdDB", "HerdRecord", "now_utc",
           "parse_when", "read_ear_tags"]  # fmt: skip
