"""One annotator's session on one scan: place the 32 landmarks, undo, redo, autosave.

The session keeps the memory and the landmarks file equal at every step: each change (place, move,
mark occluded or unsure, undo, redo, import) is written at once, atomically, to ``<scan stem>.landmarks.json``
beside the scan (the version it replaces kept as ``<stem>.landmarks.prev.json``); a change that
cannot be saved is taken back and raises. The undo and redo history follows it, atomically, to
``<stem>.landmarks.history.json`` (:mod:`goatlab.annotate.history`), so a session reopened after a
crash (kill -9) undoes what the last one did. Two sessions never silently overwrite each other: a
lock file, and a hash check before every save (:mod:`goatlab.annotate.saved_set`).

Positions are metres in memory (as every goatlab reader returns them) and written in the scan
file's own unit, so a landmark's numbers match the scan's in any tool.

Each landmark records where it came from: ``clicked`` (placed, marked occluded or unsure by hand),
``proposed-accepted`` (an assisted-mode proposal accepted) or ``imported`` (from a file). A session
opened with an ``annotator`` works on that annotator's own set
(``<scan stem>.annotators/<annotator>.landmarks.json``), apart from everyone else's; a reviewer's
sign-off (:meth:`AnnotationSession.sign_off`) is saved in the set and dropped by any later change.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import numpy as np

from goatlab.annotate.dataset import check_annotator_name, landmarks_path_for
from goatlab.annotate.edits import UndoableLandmarks
from goatlab.annotate.history import Change, history_path_for, read_history, write_history
from goatlab.annotate.lock import DEFAULT_MAX_AGE_H
from goatlab.annotate.picking import SNAP_RINGS, Pick, pick_visible
from goatlab.annotate.review import check_complete
from goatlab.annotate.saved_set import SavedSet
from goatlab.annotate.scan import Scan, check_on_scan, check_scan_name, load_scan
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmark_formats import landmark_format_of, read_landmarks_any, write_landmarks_any
from goatlab.io.landmarks import Landmark, LandmarkSet, Review, read_pp
from goatlab.model.skeleton import LANDMARK_NAMES

Proposer = Callable[[Scan, LandmarkSet], Mapping[str, np.ndarray]]
"""Assisted mode's hook: given the scan and the landmarks placed so far (metres), propose positions
(name -> (3,) metres) for the others, e.g. by fitting the goat model to the scan."""


@dataclasses.dataclass(frozen=True)
class Placement:
    """What a click did: the landmark placed (None: nothing was) and the :class:`Pick` behind it."""

    name: str | None
    pick: Pick


class AnnotationSession(UndoableLandmarks):
    """Annotate one scan: its landmarks and their undoable changes
    (:class:`~goatlab.annotate.edits.UndoableLandmarks`), each saved at once.

    Args:
        scan_path: the scan (mesh or point cloud).
        landmarks_path: its landmarks file (default: ``annotator``'s own set, or without an
            annotator ``<scan stem>.landmarks.json`` beside the scan); an existing file is resumed.
        units: the scan's units (``"m"``, ``"mm"``; None: guessed from its size).
        holder: the name for the lock (default: ``annotator``, else the login name).
        annotator: whose set this is (recorded in a new file; an existing file keeps its own).
        lock: take the scan's lock file (turn off only for read-only tools and tests).
        max_lock_age_h: hours after which another session's lock counts as stale.

    Raises:
        GoatlabInputError: not a scan; a landmarks file written for another scan or unreadable;
            the scan is locked by a live session (:class:`~goatlab.annotate.lock.ScanLockedError`).
            Nothing is written then.
    """

    def __init__(
        self,
        scan_path: str | os.PathLike,
        landmarks_path: str | os.PathLike | None = None,
        *,
        units: str | None = None,
        holder: str | None = None,
        lock: bool = True,
        max_lock_age_h: float = DEFAULT_MAX_AGE_H,
        annotator: str | None = None,
    ) -> None:
        if annotator is not None:
            check_annotator_name(annotator)
        self.scan = load_scan(scan_path, units)
        self.landmarks_path = (
            Path(landmarks_path) if landmarks_path is not None else landmarks_path_for(self.scan.path, annotator)
        )
        if self.landmarks_path.resolve() == self.scan.path.resolve():
            raise GoatlabInputError(f"{self.landmarks_path}: the landmarks file cannot be the scan itself")
        self._file = SavedSet(self.landmarks_path, holder or annotator, max_lock_age_h, lock)
        try:
            existing = self._file.read()
            if existing is not None:
                check_scan_name(self.scan, existing.scan, self.landmarks_path)
        except BaseException:
            self.close()
            raise
        existing = LandmarkSet() if existing is None else existing
        self.annotator = existing.annotator or annotator or ""  # whose set: a resumed file's own annotator wins
        self.history_path = history_path_for(self.landmarks_path)
        undo, redo = read_history(self.history_path, self.landmarks_path, self._file.sha256)
        super().__init__({lm.name: lm for lm in existing}, undo, redo, existing.review)
        self.proposals: dict[str, np.ndarray] = {}

    # ---- saving --------------------------------------------------------------------------------

    def _write_history(self) -> None:
        write_history(self.history_path, self.scan.path.name, self._file.sha256, self._undo, self._redo)

    @property
    def last_saved(self) -> float | None:
        """When the landmarks file was last written (seconds since the epoch), None: not yet."""
        return self._file.last_saved

    def landmark_set(self) -> LandmarkSet:
        """The annotated landmarks (metres), in ``LANDMARK_NAMES`` order, with the set's annotator and
        review."""
        ordered = [self._landmarks[n] for n in LANDMARK_NAMES if n in self._landmarks]
        return LandmarkSet(ordered, "m", self.scan.path.name, self.annotator, self.review)

    # ---- editing -------------------------------------------------------------------------------

    def place(self, point: np.ndarray, status: str = "placed", name: str | None = None) -> str:
        """Place a landmark (default: the current one) at ``point`` and move on to the next unplaced.

        Args:
            point: (3,) float, metres, on the scan.
            status: ``"placed"`` or ``"unsure"``.
            name: the landmark (default :attr:`current`).

        Returns:
            The name of the landmark placed.
        """
        if status not in ("placed", "unsure"):
            raise GoatlabInputError(f"a placed landmark is 'placed' or 'unsure', not {status!r}")
        target = self._target(name)
        placed = Landmark(target, status, np.asarray(point, float), "clicked")
        self._apply([Change(target, self._landmarks.get(target), placed)])
        self.proposals.pop(target, None)  # placed by hand: the proposal was moved
        self.last_placed = target
        self.current = self.next_unplaced(target)
        return target

    def place_at_ray(self, origin: np.ndarray, direction: np.ndarray, tolerance: float = SNAP_RINGS[0]) -> Placement:
        """Place the current landmark on the surface seen under a click (a ray: origin, direction;
        metres), never behind it (:func:`~goatlab.annotate.picking.pick_visible`: a click into a
        hole is snapped to the surface round it, or refused).

        Returns:
            The :class:`Placement`; its name is None when the click was refused (nothing changes).
        """
        picked = pick_visible(self.scan, origin, direction, tolerance)
        return Placement(None if picked.point is None else self.place(picked.point), picked)

    def _save(self) -> None:
        self._file.save(self.landmark_set().in_units(self.scan.units))

    # ---- other landmark files (MeshLab .pp, 3D Slicer .mrk.json, CSV, another .landmarks.json) ----

    def import_file(self, path: str | os.PathLike) -> int:
        """Replace the annotation by a landmark file's, of any format by its name (one undoable step;
        :func:`goatlab.io.landmark_formats.read_landmarks_any`). Each landmark counts as imported.

        A ``.pp`` file's coordinates are read in the scan's units (the format has none); the others
        say theirs. Landmarks the file lacks become unannotated.

        Returns:
            The number of landmarks read.

        Raises:
            GoatlabInputError: unreadable file, unknown names, a file picked on another scan, or
                points off the scan (other units?); nothing changes then.
        """
        p = Path(path)
        pp = landmark_format_of(p) == "pp"
        imported = (read_pp(p, units=self.scan.units) if pp else read_landmarks_any(p)).in_units("m")
        check_on_scan(self.scan, imported, p)
        changes = [
            Change(n, self._landmarks.get(n), dataclasses.replace(imported[n], source="imported") if n in imported else None)
            for n in LANDMARK_NAMES
            if (n in imported) or (n in self._landmarks)
        ]
        if changes:
            self._apply(changes)
        self.current = self.next_unplaced()
        return len(imported)

    def export_file(self, path: str | os.PathLike) -> Path:
        """Write the annotation to a landmark file of the format its name says (``.pp`` and ``.csv`` in
        the scan's units, ``.mrk.json`` in mm, LPS); an existing file is kept as its ``.prev`` version."""
        p = Path(path)
        if p.resolve() in (self.scan.path.resolve(), self.landmarks_path.resolve()):
            raise GoatlabInputError(f"{p}: that is the scan or its own landmarks file; export to another name")
        return write_landmarks_any(p, self.landmark_set(), units=self.scan.units)

    def import_pp(self, path: str | os.PathLike) -> int:
        """:meth:`import_file` of a MeshLab ``.pp`` file."""
        if landmark_format_of(path) != "pp":
            raise GoatlabInputError(f"{path}: a PickPoints file ends in .pp")
        return self.import_file(path)

    def export_pp(self, path: str | os.PathLike) -> Path:
        """:meth:`export_file` to a MeshLab ``.pp`` file."""
        if Path(path).suffix.lower() != ".pp":  # nor, then, the scan or its landmarks file
            raise GoatlabInputError(f"{path}: a PickPoints file ends in .pp")
        return self.export_file(path)

    # ---- assisted mode --------------------------------------------------------------------------

    def propose(self, proposer: Proposer) -> dict[str, np.ndarray]:
        """Ask ``proposer`` for the landmarks not annotated yet, snapped onto the scan.

        The proposals are kept in :attr:`proposals` (name -> (3,) metres) until accepted with
        :meth:`accept_proposals`; annotated landmarks are never proposed over.
        """
        offered = proposer(self.scan, self.landmark_set())
        names = [n for n in LANDMARK_NAMES if n in offered and n not in self._landmarks]
        if not names:
            self.proposals = {}
            return {}
        snapped, _ = self.scan.closest_points(np.stack([np.asarray(offered[n], float) for n in names]))
        self.proposals = dict(zip(names, snapped))
        return dict(self.proposals)

    def reject_proposal(self, name: str | None = None) -> bool:
        """Drop the proposal of ``name`` (default: the current landmark); whether there was one."""
        return self.proposals.pop(self._target(name), None) is not None

    def accept_proposals(self, names: Iterable[str] | None = None) -> list[str]:
        """Place proposed landmarks (default: all of them) as one undoable step; returns their names."""
        chosen = [n for n in (self.proposals if names is None else names) if n in self.proposals]
        changes = [Change(n, self._landmarks.get(n), Landmark(n, "placed", self.proposals[n], "proposed-accepted"))
                   for n in chosen]  # fmt: skip
        if changes:
            self._apply(changes)
        for n in chosen:
            del self.proposals[n]
        if chosen:
            self.last_placed = chosen[-1]
        self.current = self.next_unplaced()
        return chosen

    # ---- review --------------------------------------------------------------------------------

    def sign_off(self, reviewer: str) -> Review:
        """Record ``reviewer``'s sign-off of this set (who, now) and save it. Not an undoable change;
        any later change to a landmark drops the sign-off.

        Raises:
            GoatlabInputError: landmarks still to annotate, or no reviewer name; nothing is saved then.
        """
        review = Review.now(reviewer)
        check_complete(self.landmark_set(), self.landmarks_path)
        old = self.review
        self.review = review
        try:
            self._save()
        except BaseException:
            self.review = old
            raise
        return review

    # ---- closing -------------------------------------------------------------------------------

    def close(self) -> None:
        """Release the scan's lock (the landmarks are saved already)."""
        self._file.close()

    def __enter__(self) -> AnnotationSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
