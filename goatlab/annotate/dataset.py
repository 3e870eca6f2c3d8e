"""The scans of a dataset and how far their annotation has come.

Two layouts are recognised: the synthetic dataset's (:mod:`goatlab.synth.dataset`),
``ROOT/<goat>/<frame>/scan.ply`` with ``scan.landmarks.json`` beside it, and a plain folder of scan
files, each with its landmarks as ``<scan stem>.landmarks.json`` beside it.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from goatlab.annotate.lock import is_stale, lock_path_for, read_lock
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import STATUSES, read_landmarks
from goatlab.io.meshes import POINT_SUFFIXES
from goatlab.model.skeleton import LANDMARK_NAMES


def landmarks_path_for(scan: str | os.PathLike) -> Path:
    """Where a scan's landmarks live: ``goat.ply`` -> ``goat.landmarks.json`` beside it."""
    p = Path(scan)
    return p.with_name(f"{p.stem}.landmarks.json")


def find_scans(root: str | os.PathLike) -> list[Path]:
    """The scans under ``root``, sorted: a scan file itself, the synthetic layout's
    ``<goat>/<frame>/scan.*``, or the scan files directly in a folder.

    Raises:
        GoatlabInputError: ``root`` does not exist or holds no scans.
    """
    p = Path(root)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise GoatlabInputError(f"{p}: no such scan file or folder")
    synthetic = sorted(s for s in p.glob("*/*/scan.*") if s.suffix.lower() in POINT_SUFFIXES and s.is_file())
    scans = synthetic or sorted(s for s in p.iterdir() if s.suffix.lower() in POINT_SUFFIXES and s.is_file())
    if not scans:
        raise GoatlabInputError(
            f"{p}: no scans found (expected <goat>/<frame>/scan.ply, or scan files {', '.join(POINT_SUFFIXES)})"
        )
    return scans


@dataclasses.dataclass(frozen=True)
class ScanStatus:
    """One scan's annotation state.

    Attributes:
        scan: the scan file.
        landmarks: its landmarks file (which may not exist yet).
        label: a short name for lists (``goat_000/standing_00`` or the file name).
        counts: landmarks per status (``placed``, ``unsure``, ``occluded``).
        locked_by: who is annotating it now (``"anna on barn-pc"``, from a live lock), or None.
        error: why the landmarks file cannot be used, or None.
    """

    scan: Path
    landmarks: Path
    label: str
    counts: dict[str, int]
    locked_by: str | None = None
    error: str | None = None

    @property
    def decided(self) -> int:
        """Landmarks placed, unsure or marked occluded."""
        return sum(self.counts.values())

    @property
    def total(self) -> int:
        return len(LANDMARK_NAMES)

    @property
    def done(self) -> bool:
        return self.decided == self.total

    def summary(self) -> str:
        """``"goat_000/standing_00  30/32 (2 occluded)"``, with a lock or an error when there is one."""
        extra = [f"{self.counts[s]} {s}" for s in ("occluded", "unsure") if self.counts.get(s)]
        text = f"{self.label}  {self.decided}/{self.total}" + (f" ({', '.join(extra)})" if extra else "")
        if self.error:
            return f"{text}  [cannot open: {self.error}]"
        return f"{text}  [open by {self.locked_by}]" if self.locked_by else text


def scan_status(scan: str | os.PathLike, root: str | os.PathLike | None = None) -> ScanStatus:
    """The annotation state of one scan (``root`` shortens its label)."""
    p = Path(scan)
    label = p.name
    if root is not None and Path(root).is_dir():
        rel = p.relative_to(root)
        label = str(rel.parent) if rel.name.startswith("scan.") and rel.parent != Path(".") else str(rel)
    lm_path = landmarks_path_for(p)
    counts = dict.fromkeys(STATUSES, 0)
    error = None
    if lm_path.exists():
        try:
            landmarks = read_landmarks(lm_path)
            if landmarks.scan and landmarks.scan != p.name:
                error = f"{lm_path.name} was written for {landmarks.scan}"
            else:
                for lm in landmarks:
                    counts[lm.status] += 1
        except GoatlabInputError as e:
            error = str(e)
    info = read_lock(lock_path_for(lm_path))
    locked_by = f"{info.get('holder')} on {info.get('host')}" if info is not None and not is_stale(info) else None
    return ScanStatus(p, lm_path, label, counts, locked_by, error)


def list_scans(root: str | os.PathLike) -> list[ScanStatus]:
    """:func:`scan_status` of every scan :func:`find_scans` finds under ``root``."""
    return [scan_status(s, root) for s in find_scans(root)]
