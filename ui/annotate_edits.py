"""What an annotate tab changes in its session: clicks, drags, the Actions buttons and the hotkeys
(:class:`Editing`); assisted proposals (:class:`Assist`); landmark files, the reviewer's sign-off
and the other annotators' sets (:class:`FilesAndReview`). Each change goes to the
:class:`goatlab.annotate.AnnotationSession`, then :meth:`AnnotatorView.refresh` redraws what it changed."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import viser

from goatlab.annotate.annotators import AnnotatorSet, annotator_sets
from goatlab.annotate.picking import pick_visible
from goatlab.io.errors import GoatlabInputError
from goatlab.io.slicer_markups import MRK_SUFFIX
from goatlab.model.skeleton import LANDMARK_NAMES
from goatlab.ui.annotate_panel import NO_OTHER
from goatlab.ui.common import notify

if TYPE_CHECKING:
    from goatlab.ui.annotate_view import AnnotatorView

OTHER_COLOR = (150, 150, 150)  # another annotator's points


class Editing:
    """Placing, moving, marking and undoing landmarks: a click, a shift-drag, a button, a hotkey."""

    def __init__(self, view: AnnotatorView) -> None:
        self.view = view
        self._dragging: str | None = None

    def jump(self, name: str) -> None:
        """Make ``name`` the current landmark (a click places it again) and look at it if it is placed."""
        view = self.view
        session = view.need_session()
        with view.lock:
            before = view.snapshot()
            session.select(name)
            view.refresh(view.changed(before))
        lm = session.get(name)
        if lm is not None and lm.position is not None:
            view.camera.look_closer(lm.position)

    def click(self, origin: tuple[float, float, float], direction: tuple[float, float, float]) -> None:
        """A click in the 3D view: place the current landmark on the surface seen under the cursor."""
        view = self.view
        with view.lock:
            session = view.need_session()
            if session.current is None:
                view.gui.messages.content = "All landmarks are annotated: click a row of the table to place one again."
                return
            before = view.snapshot()
            placement = session.place_at_ray(np.asarray(origin), np.asarray(direction))
            if placement.name is None:
                view.error(placement.pick.refused)
                return
            view.refresh(view.changed(before))
            snap = placement.pick.snap
            view.gui.messages.content = f"Placed {placement.name}" + (
                f", snapped {snap * 1000:.0f} mm onto the surface round a hole in the scan." if snap else "."
            )
            if snap:  # said where the annotator looks too, not only in the panel's last line
                notify(view.client, f"Snapped {snap * 1000:.0f} mm",
                       f"{placement.name}: the click fell into a hole of the scan; placed on the surface round it.")

    def drag(self, event: viser.SceneNodeDragEvent, name: str) -> None:
        """Shift-drag of a marker: it slides along the surface under the cursor; saved at release."""
        view = self.view
        with view.lock:
            session = view.need_session()
            if event.phase == "start":
                self._dragging = name
                return
            if self._dragging != name:
                return
            eye = np.asarray(view.client.camera.position, dtype=np.float64)
            picked = pick_visible(session.scan, eye, np.asarray(event.end_position) - eye)
            if event.phase == "update":
                if picked.point is not None:
                    view.markers.move(name, picked.point)
                return
            self._dragging = None
            if picked.point is None:
                view.markers.show(name)
                view.error(f"{name} was not moved: {picked.refused}")
                return
            before = view.snapshot()
            session.move(name, picked.point)
            view.refresh(view.changed(before))
            view.gui.messages.content = f"Moved {name}."

    def action(self, what: str) -> None:
        """An Actions button: Occluded, Unsure, Undo or Redo."""
        view = self.view
        with view.lock:
            session = view.need_session()
            before = view.snapshot()
            {"Occluded": session.mark_occluded, "Unsure": session.toggle_unsure,
             "Undo": session.undo, "Redo": session.redo}[what]()  # fmt: skip
            changed = view.changed(before)
            if what in ("Undo", "Redo") and not changed and session.current == view.highlighted:
                view.gui.messages.content = f"Nothing to {what.lower()}."
            view.refresh(changed)

    def hotkey(self, action: str) -> None:
        """What a hotkey (:data:`goatlab.ui.hotkeys.ACTIONS`) does."""
        view = self.view
        if action in ("occluded", "unsure", "undo", "redo"):
            self.action(action.capitalize())
        elif action == "place":
            view.assisted.assist("Accept current")
        elif action in ("next_landmark", "previous_landmark"):
            session = view.need_session()
            step = 1 if action == "next_landmark" else -1
            here = LANDMARK_NAMES.index(session.current) if session.current else -step
            self.jump(LANDMARK_NAMES[(here + step) % len(LANDMARK_NAMES)])
        elif action == "next_scan":
            view.scans.next_scan()
        elif action == "previous_scan":
            view.scans.previous_scan()
        elif action == "proposals":
            view.assisted.show_proposals(not view.gui.proposals.value)
        elif action == "labels":
            view.gui.names.value = not view.gui.names.value
            view.markers.face_labels()


class Assist:
    """Assisted mode: the goat model's proposals for the landmarks not annotated yet, accepted or rejected."""

    def __init__(self, view: AnnotatorView) -> None:
        self.view = view

    def show_proposals(self, on: bool) -> None:
        """Assisted mode on (propose the landmarks not annotated yet from a fit of the goat model) or off."""
        view = self.view
        with view.lock:
            session = view.need_session()
            view.syncing = True
            view.gui.proposals.value = on
            view.syncing = False
            before = view.snapshot()
            if on and not session.proposals:
                view.gui.messages.content = "Fitting the goat model to the landmarks placed so far and the scan ..."
                offered = session.propose(view.app.proposer())
                view.gui.messages.content = (f"{len(offered)} landmarks proposed (blue, named with a ?): accept one "
                                             "(Enter) or all, place any by hand, or reject one.")  # fmt: skip
            view.markers.show_proposals(on)
            view.refresh(view.changed(before))

    def assist(self, what: str) -> None:
        """Accept the current landmark's proposal or all of them, or reject the current one's (placing a
        landmark by hand replaces its proposal)."""
        view = self.view
        with view.lock:
            session = view.need_session()
            before = view.snapshot()
            name = session.current
            if what == "Accept all":
                view.gui.messages.content = f"Accepted {len(session.accept_proposals())} proposals."
            elif name is None or name not in session.proposals:
                hint = "press P for proposals" if not session.proposals else "click it on the scan"
                raise GoatlabInputError(f"{name or 'no landmark'} has no proposal: {hint}, or mark it occluded")
            elif what == "Accept current":
                session.accept_proposals([name])
                session.current = session.next_unplaced(name)
                view.gui.messages.content = f"Accepted the proposal of {name}."
            else:
                session.reject_proposal()
                view.gui.messages.content = f"Rejected the proposal of {name}."
            view.refresh(view.changed(before))

    def accept_clicked(self, name: str) -> None:
        """A click on a proposal's marker: accept it."""
        view = self.view
        with view.lock:
            session = view.need_session()
            session.select(name)
        self.assist("Accept current")


class FilesAndReview:
    """The Files tab's landmark import and export and the reviewer's sign-off; the View tab's other
    annotators' sets, one shown in grey."""

    def __init__(self, view: AnnotatorView) -> None:
        self.view = view
        self.others: dict[str, AnnotatorSet] = {}  # the other sets of the open scan, by annotator

    def landmark_file(self, what: str) -> None:
        """Import or export the landmark file named in the Files tab (its format by its name)."""
        view = self.view
        with view.lock:
            session = view.need_session()
            path = session.scan.path.parent / Path(view.gui.landmark_file.value or f"{session.scan.path.stem}{MRK_SUFFIX}")
            if what == "Import":
                before = view.snapshot()
                count = session.import_file(path)
                view.refresh(view.changed(before))
                view.info(f"Imported {count} landmarks from {path}.")
            else:
                view.info(f"Exported {session.decided} landmarks to {session.export_file(path)}.")

    def sign_off(self) -> None:
        """The reviewer named signs the open scan's set off (all 32 must be decided)."""
        view = self.view
        with view.lock:
            review = view.need_session().sign_off(view.gui.reviewer.value.strip())
            view.gui.show_texts()
            view.info(f"Signed off by {review.by} at {review.at}.")

    def list_others(self) -> None:
        """The other annotators' sets of the open scan, for the Other annotator list (none chosen)."""
        view = self.view
        session = view.need_session()
        self.others = {(s.annotator or "main set"): s for s in annotator_sets(session.scan.path)
                       if s.path.resolve() != session.landmarks_path.resolve() and s.landmarks is not None}  # fmt: skip
        view.syncing = True
        view.gui.others.options = [NO_OTHER, *self.others]
        view.gui.others.value = NO_OTHER
        view.syncing = False
        view.client.scene.remove_by_name("/others")

    def show_other(self) -> None:
        """Another annotator's set of the open scan, in grey (their placed and unsure points)."""
        view = self.view
        scene = view.client.scene
        scene.remove_by_name("/others")
        chosen = self.others.get(view.gui.others.value)
        if chosen is None:
            return
        placed = chosen.landmarks.in_units("m").placed_positions()
        if placed:
            scene.add_point_cloud("/others/points", np.stack(list(placed.values())).astype(np.float32), OTHER_COLOR,
                                  point_size=2e-3 * float(view.gui.marker_size.value), point_shape="circle")  # fmt: skip
        view.gui.messages.content = f"In grey: the {len(placed)} points of {view.gui.others.value}."
