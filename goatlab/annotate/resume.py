"""Where an annotator was: the scan each annotator last had open in a dataset, so the annotate app
reopens it after a restart (``<dataset>/.goatlab/annotate.<annotator>.json``)::

    {"format": "goatlab.annotate-resume/1", "annotator": "anna", "scan": "<absolute path>"}
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from goatlab.io.atomic import atomic_write_text
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import check_format, read_json

RESUME_FORMAT = "goatlab.annotate-resume/1"


def resume_path(data: str | os.PathLike, annotator: str) -> Path:
    """Where the annotate app keeps the scan an annotator has open in a dataset (a scan file's
    folder for a single scan): ``<dataset>/.goatlab/annotate.<annotator>.json``."""
    root = Path(data)
    root = root.parent if root.is_file() else root
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", annotator) or "_"
    return root / ".goatlab" / f"annotate.{safe}.json"


def write_resume(data: str | os.PathLike, annotator: str, scan: str | os.PathLike) -> Path:
    """Record, atomically, that ``annotator`` has ``scan`` open (for :func:`read_resume` after a restart)."""
    path = resume_path(data, annotator)
    entry = {"format": RESUME_FORMAT, "annotator": annotator, "scan": str(Path(scan).resolve())}
    return atomic_write_text(path, json.dumps(entry), keep_previous=False)


def read_resume(data: str | os.PathLike, annotator: str) -> Path | None:
    """The scan ``annotator`` had open in a dataset, if one is recorded and still there."""
    path = resume_path(data, annotator)
    try:
        scan = Path(check_format(read_json(path), RESUME_FORMAT, path)["scan"])
    except (GoatlabInputError, KeyError, TypeError):
        return None
    return scan if scan.is_file() else None


def known_annotators(data: str | os.PathLike) -> list[str]:
    """The annotators with a scan recorded as open in a dataset (:func:`write_resume`), the one who
    opened a scan last first (the names as written, whatever their files are called)."""
    folder = resume_path(data, "_").parent
    entries = []
    for path in folder.glob("annotate.*.json"):
        try:
            name = check_format(read_json(path), RESUME_FORMAT, path)["annotator"]
            entries.append((path.stat().st_mtime_ns, str(name)))
        except (GoatlabInputError, KeyError, TypeError, OSError):
            continue  # half-written, foreign or removed meanwhile: no one to offer
    return list(dict.fromkeys(name for _, name in sorted(entries, reverse=True)))
