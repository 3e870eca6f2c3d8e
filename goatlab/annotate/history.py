"""An annotation session's undo and redo history, kept on disk beside its landmarks file.

``<stem>.landmarks.history.json`` holds both stacks (the newest :data:`HISTORY_STEPS` steps, positions in
metres) and the hash of the landmarks file they were written for, so a session reopened after a crash
(kill -9) undoes what the last one did, and a history written for another state of the file is ignored::

    {"format": "goatlab.annotate-history/1", "scan": "<file name>", "landmarks_sha256": "<hex>",
     "units": "m", "undo": [[{"name": ..., "before": <landmark> | null, "after": <landmark> | null}, ...], ...],
     "redo": [...]}
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from pathlib import Path

import numpy as np

from goatlab.io.atomic import atomic_write_text
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import check_format, read_json
from goatlab.io.landmarks import Landmark

log = logging.getLogger(__name__)

HISTORY_FORMAT = "goatlab.annotate-history/1"
HISTORY_STEPS = 500  # undo steps kept on disk (the oldest are dropped beyond)


@dataclasses.dataclass(frozen=True)
class Change:
    """One landmark's change: its state before and after (None: not annotated)."""

    name: str
    before: Landmark | None
    after: Landmark | None


Steps = list[list[Change]]
"""A stack of undoable steps, the newest last; each step the changes it made together."""


def history_path_for(landmarks_path: str | os.PathLike) -> Path:
    """Where a landmarks file's undo history lives: ``scan.landmarks.json`` -> ``scan.landmarks.history.json``."""
    p = Path(landmarks_path)
    return p.with_name(p.name.removesuffix(".json") + ".history.json")


def _landmark_json(lm: Landmark | None) -> dict | None:
    """A landmark (metres) as JSON: each of its fields, the position as a list."""
    if lm is None:
        return None
    out = {f.name: getattr(lm, f.name) for f in dataclasses.fields(lm)}
    out["position"] = None if lm.position is None else [float(x) for x in lm.position]
    return out


def _landmark_from(entry: dict | None) -> Landmark | None:
    if entry is None:
        return None
    fields = dict(entry)
    fields["position"] = None if fields.get("position") is None else np.asarray(fields["position"], float)
    return Landmark(**fields)


def read_history(path: Path, landmarks_path: Path, landmarks_sha256: str | None) -> tuple[Steps, Steps]:
    """The undo and redo stacks saved for the landmarks file as it is now (its SHA-256, None: no file);
    empty ones, with a warning, for a history of another version of it or an unreadable one."""
    if landmarks_sha256 is None or not path.exists():
        return [], []
    try:
        data = check_format(read_json(path), HISTORY_FORMAT, path)
        if data.get("landmarks_sha256") != landmarks_sha256:
            log.warning("%s: written for another version of %s; the undo history starts afresh",
                        path, landmarks_path.name)  # fmt: skip
            return [], []
        stacks = tuple(
            [[Change(c["name"], _landmark_from(c["before"]), _landmark_from(c["after"])) for c in step]
             for step in data[key]]
            for key in ("undo", "redo")
        )  # fmt: skip
    except (GoatlabInputError, KeyError, TypeError, ValueError) as e:
        log.warning("%s: unreadable (%s); the undo history starts afresh", path, e)
        return [], []
    return stacks[0], stacks[1]


def write_history(path: Path, scan_name: str, landmarks_sha256: str | None, undo: Steps, redo: Steps) -> None:
    """Save both stacks (the newest :data:`HISTORY_STEPS` steps of each), atomically, for the landmarks
    file of SHA-256 ``landmarks_sha256``."""

    def steps(stack: Steps) -> list:
        return [[{"name": c.name, "before": _landmark_json(c.before), "after": _landmark_json(c.after)}
                 for c in step] for step in stack[-HISTORY_STEPS:]]  # fmt: skip

    data = {"format": HISTORY_FORMAT, "scan": scan_name, "landmarks_sha256": landmarks_sha256,
            "units": "m", "undo": steps(undo), "redo": steps(redo)}  # fmt: skip
    atomic_write_text(path, json.dumps(data), keep_previous=False)
