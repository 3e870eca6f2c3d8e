"""The landmarks of a set being annotated, the one to place next, and undoable changes.

:class:`UndoableLandmarks` keeps the state of each of the 32 landmarks (``LANDMARK_NAMES``; metres)
and the undo and redo stacks of :class:`~goatlab.annotate.history.Change` steps. Each change is
saved at once through the subclass (:class:`~goatlab.annotate.session.AnnotationSession`: the
landmarks file and its history); one that cannot be saved is taken back and raises.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Callable, Mapping

import numpy as np

from goatlab.annotate.history import Change, Steps
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import Landmark, Review
from goatlab.model.skeleton import LANDMARK_NAMES


class UndoableLandmarks(abc.ABC):
    """The landmarks annotated so far (name -> state), the current one, and the undo and redo stacks.

    Args:
        landmarks: the landmarks annotated (name -> state; metres), e.g. as read from a file.
        undo: the steps to take back, the newest last.
        redo: the steps taken back, to make again, the newest last.
        review: the set's sign-off, dropped by any change.
    """

    def __init__(self, landmarks: dict[str, Landmark], undo: Steps, redo: Steps, review: Review | None) -> None:
        self._landmarks = landmarks
        self._undo, self._redo = undo, redo
        self.review = review
        self.last_placed: str | None = None
        self.current: str | None = self.next_unplaced()

    @abc.abstractmethod
    def _save(self) -> None:
        """Write the landmarks (and the review) as they are now; raise when they cannot be."""

    @abc.abstractmethod
    def _write_history(self) -> None:
        """Write the undo and redo stacks as they are now."""

    @property
    def names(self) -> tuple[str, ...]:
        """The landmarks to annotate, in order."""
        return LANDMARK_NAMES

    def get(self, name: str) -> Landmark | None:
        """The landmark's state, or None when it is not annotated yet."""
        self._check_name(name)
        return self._landmarks.get(name)

    @property
    def decided(self) -> int:
        """How many landmarks are placed, unsure or occluded (of :attr:`total`)."""
        return len(self._landmarks)

    @property
    def total(self) -> int:
        return len(LANDMARK_NAMES)

    def next_unplaced(self, after: str | None = None) -> str | None:
        """The first landmark not annotated, in order after ``after`` (wrapping round), or None."""
        start = LANDMARK_NAMES.index(after) + 1 if after is not None else 0
        for k in range(len(LANDMARK_NAMES)):
            name = LANDMARK_NAMES[(start + k) % len(LANDMARK_NAMES)]
            if name not in self._landmarks:
                return name
        return None

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    # ---- editing -------------------------------------------------------------------------------

    def _check_name(self, name: str) -> None:
        if name not in LANDMARK_NAMES:
            raise GoatlabInputError(f"unknown landmark {name!r} (see goatlab.model.skeleton.LANDMARK_NAMES)")

    def select(self, name: str) -> None:
        """Make ``name`` the current landmark (the next click places it, replacing any old position)."""
        self._check_name(name)
        self.current = name

    def _target(self, name: str | None) -> str:
        if name is None:
            if self.current is None:
                raise GoatlabInputError("all landmarks are annotated; select one to change it")
            return self.current
        self._check_name(name)
        return name

    def move(self, name: str, point: np.ndarray) -> None:
        """Move a placed (or unsure) landmark to ``point`` (3,) metres, keeping its status (one undoable
        step; the current landmark stays); it counts as clicked from then on."""
        self._check_name(name)
        before = self._landmarks.get(name)
        if before is None or before.position is None:
            raise GoatlabInputError(f"{name} has no position to move: place it first")
        moved = dataclasses.replace(before, position=np.asarray(point, float), source="clicked")  # placed by hand now
        self._apply([Change(name, before, moved)])

    def mark_occluded(self, name: str | None = None) -> str:
        """Mark a landmark (default: the current one) hidden in this scan, and move on."""
        target = self._target(name)
        self._apply([Change(target, self._landmarks.get(target), Landmark(target, "occluded", source="clicked"))])
        self.current = self.next_unplaced(target)
        return target

    def toggle_unsure(self, name: str | None = None) -> str:
        """Flip a placed landmark between "placed" and "unsure".

        ``name`` defaults to the current landmark when it has a position, else to the one placed last
        (the click just made, which moved the current landmark on).

        Returns:
            The landmark changed.
        """
        if name is None:
            held = self.current is not None and self.current in self._landmarks
            name = self.current if held else self.last_placed
        if name is None:
            raise GoatlabInputError("place a landmark first: only a placed landmark can be unsure")
        self._check_name(name)
        before = self._landmarks.get(name)
        if before is None or before.position is None:
            raise GoatlabInputError(f"{name} has no position: place it first (only a placed landmark can be unsure)")
        status = "placed" if before.status == "unsure" else "unsure"
        self._apply([Change(name, before, Landmark(name, status, before.position, before.source))])
        return name

    def undo(self) -> str | None:
        """Take back the last change; returns the landmark it concerned (now current), or None."""
        changes = self._move_step(self._undo, self._redo, lambda c: c.before)
        if changes is None:
            return None
        self.current = changes[0].name
        return changes[0].name

    def redo(self) -> str | None:
        """Make the last undone change again; returns the landmark it concerned, or None."""
        changes = self._move_step(self._redo, self._undo, lambda c: c.after)
        if changes is None:
            return None
        self.current = self.next_unplaced(changes[-1].name)
        return changes[0].name

    def _move_step(
        self, source: Steps, target: Steps, state: Callable[[Change], Landmark | None]
    ) -> list[Change] | None:
        """Set the landmarks of the newest step of ``source`` to their ``state`` (before or after it)
        and save, then move the step onto ``target``; None when ``source`` is empty."""
        if not source:
            return None
        changes = source[-1]
        self._write_state({c.name: state(c) for c in changes})
        target.append(source.pop())
        self._write_history()
        return changes

    def _apply(self, changes: list[Change]) -> None:
        self._write_state({c.name: c.after for c in changes})
        self._undo.append(changes)
        self._redo.clear()
        self._write_history()

    def _write_state(self, new: Mapping[str, Landmark | None]) -> None:
        """Set landmarks and save (a change drops the review: what was signed off is gone); on a
        failed save, restore them and raise."""
        old, old_review = dict(self._landmarks), self.review
        for name, lm in new.items():
            if lm is None:
                self._landmarks.pop(name, None)
            else:
                self._landmarks[name] = lm
        self.review = None
        try:
            self._save()
        except BaseException:
            self._landmarks, self.review = old, old_review
            raise
