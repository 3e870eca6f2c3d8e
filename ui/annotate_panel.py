"""The annotate app's panel: its tabs and widgets, wired to the parts of an :class:`AnnotatorView`,
and the texts it shows (progress, last save, the landmark to place with its reference picture).

:class:`ReferencePictures` draws each landmark's picture of the template goat once, for every tab.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import viser

from goatlab.annotate.reference import landmark_label, landmark_region, reference_pictures
from goatlab.io.landmarks import Landmark
from goatlab.model.skeleton import LANDMARK_NAMES
from goatlab.ui.annotate_camera import VIEWS
from goatlab.ui.annotate_scene import MARKER_RADIUS, POINT_SIZE_MM
from goatlab.ui.common import load_png
from goatlab.ui.hotkeys import hotkey_table

if TYPE_CHECKING:
    from goatlab.ui.annotate_view import AnnotatorView

log = logging.getLogger(__name__)

ROW_COLORS = {"placed": "green", "unsure": "orange", "occluded": "gray", "selected": "pink", "to do": None}
NO_OTHER = "(none)"


class ReferencePictures:
    """The reference picture of each landmark, drawn in one background thread (VTK keeps to one
    thread) and kept; :meth:`request` calls back with the picture as soon as it is ready."""

    def __init__(self, model_path: Path, cache_dir: Path | None) -> None:
        self.model_path, self.cache_dir = model_path, cache_dir
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="reference-pictures")
        self._futures: dict[str, Future] = {}
        self._lock = threading.Lock()

    def _draw(self, name: str) -> np.ndarray:
        return load_png(reference_pictures(self.model_path, [name], self.cache_dir)[name])

    def request(self, name: str, ready: Callable[[str, np.ndarray], None] | None = None) -> None:
        """Draw ``name``'s picture unless drawn already; then call ``ready(name, pixels)`` if given."""
        with self._lock:
            if name not in self._futures:
                self._futures[name] = self._worker.submit(self._draw, name)
            future = self._futures[name]
        if ready is not None:
            future.add_done_callback(lambda f: self._deliver(f, name, ready))

    @staticmethod
    def _deliver(future: Future, name: str, ready: Callable[[str, np.ndarray], None]) -> None:
        if future.exception() is not None:
            log.warning("reference picture of %s: %s", name, future.exception())
            return
        ready(name, future.result())


def row_label(k: int, name: str, lm: Landmark | None) -> str:
    """``3. eye_l: placed (proposed-accepted)``: a table row, with where a landmark came from unless clicked."""
    if lm is None:
        return f"{k + 1}. {name}: to do"
    source = "" if lm.source == "clicked" else f" ({lm.source})"
    return f"{k + 1}. {name}: {lm.status}{source}"


class AnnotatePanel:
    """One tab's panel: the Annotate, Landmarks, View and Files tabs, each widget wired to the part
    of ``view`` that does what it asks; :meth:`show_texts` and :meth:`show_row` keep it up to date."""

    def __init__(self, view: AnnotatorView) -> None:
        self.view = view
        app, safe, gui = view.app, view.safe, view.client.gui
        tabs = gui.add_tab_group()
        with tabs.add_tab("Annotate", viser.Icon.POINTER):
            with gui.add_folder("Progress"):
                self.progress = gui.add_markdown("No scan open.")
                self.saved = gui.add_markdown("")
                next_scan = gui.add_button("Next unfinished scan", icon=viser.Icon.PLAYER_TRACK_NEXT)
            with gui.add_folder("Landmark"):
                self.current = gui.add_markdown("")
                self.picture = gui.add_image(np.full((8, 8, 3), 255, np.uint8), format="jpeg",
                                             jpeg_quality=85)  # light to send  # fmt: skip
                actions = gui.add_button_group("Actions", ("Occluded", "Unsure", "Undo", "Redo"))
            with gui.add_folder("Assist"):
                self.proposals = gui.add_checkbox("Proposals", False,
                                                  hint="fit the goat model and propose the others (blue)")  # fmt: skip
                assist = gui.add_button_group("Proposal", ("Accept current", "Accept all", "Reject current"))
            self.messages = gui.add_markdown("")
        with tabs.add_tab("Landmarks", viser.Icon.LIST):
            gui.add_markdown("Click a row to place that landmark (again) and look at it. "
                             "Shift-drag a marker to slide it along the surface.")  # fmt: skip
            self.rows = {name: gui.add_button(row_label(k, name, None)) for k, name in enumerate(LANDMARK_NAMES)}
        with tabs.add_tab("View", viser.Icon.EYE):
            views = gui.add_button_group("Look from", tuple(VIEWS))
            self.names = gui.add_checkbox("Names", True, hint="the landmarks' names beside their markers")
            self.marker_size = gui.add_slider("Marker size (mm)", 2.0, 30.0, 1.0, 1000 * MARKER_RADIUS,
                                              hint="the radius of the landmarks' spheres")  # fmt: skip
            self.point_size = gui.add_slider("Point size (mm)", 1.0, 15.0, 0.5, POINT_SIZE_MM,
                                             hint="a point cloud's points (sparse scans: larger)")  # fmt: skip
            self.opacity = gui.add_slider("Scan opacity", 0.1, 1.0, 0.05, 1.0, hint="see markers behind the surface")
            self.others = gui.add_dropdown("Other annotator", [NO_OTHER],
                                           hint="another annotator's set, in grey, to review")  # fmt: skip
            reload_others = gui.add_button("Reload the other sets", hint="sets saved since the scan was opened")
            gui.add_markdown("**Hotkeys** (also in the command palette, Ctrl+K)\n\n" + hotkey_table(app.hotkeys))
        with tabs.add_tab("Files", viser.Icon.FOLDER):
            self.scans = gui.add_dropdown("Scan", ["(none)"])
            open_buttons = gui.add_button_group("Scans", ("Open", "Previous", "Next unfinished"))
            self.annotator = gui.add_text("Annotator", initial_value=app.annotator,
                                          hint="the name in the lock; another name reopens the scan as that annotator")  # fmt: skip
            self.landmark_file = gui.add_text("Landmark file", initial_value="",
                                              hint="3D Slicer .mrk.json, .csv, MeshLab .pp or .landmarks.json; "
                                                   "relative paths are beside the scan")  # fmt: skip
            file_buttons = gui.add_button_group("Landmarks", ("Import", "Export"))
            self.reviewer = gui.add_text("Reviewer", initial_value="", hint="who signs this scan's set off")
            sign_off = gui.add_button("Sign off", icon=viser.Icon.CHECK, hint="all 32 decided: record the review")

        edits, assisted, scans, files, drawing = view.edits, view.assisted, view.scans, view.files, view.drawing
        next_scan.on_click(safe(lambda _: scans.next_scan()))
        actions.on_click(safe(lambda event: edits.action(event.target.value)))
        assist.on_click(safe(lambda event: assisted.assist(event.target.value)))
        self.proposals.on_update(safe(lambda _: view.syncing or assisted.show_proposals(self.proposals.value)))
        for name, row in self.rows.items():
            row.on_click(safe(lambda _, name=name: edits.jump(name)))
        views.on_click(safe(lambda event: view.camera.frame(VIEWS[event.target.value])))
        self.names.on_update(safe(lambda _: view.markers.face_labels()))
        self.marker_size.on_update(safe(lambda _: view.markers.resize()))
        reload_others.on_click(safe(lambda _: files.list_others()))
        self.point_size.on_update(safe(lambda _: drawing.style()))
        self.opacity.on_update(safe(lambda _: drawing.style()))
        open_buttons.on_click(safe(lambda event: scans.button(event.target.value)))
        self.annotator.on_update(safe(lambda _: view.syncing or view.who.reopen_as(self.annotator.value)))
        file_buttons.on_click(safe(lambda event: files.landmark_file(event.target.value)))
        sign_off.on_click(safe(lambda _: files.sign_off()))
        self.others.on_update(safe(lambda _: view.syncing or files.show_other()))
        for hotkey in app.hotkeys:
            command = gui.add_command(hotkey.description.capitalize(), hotkey=hotkey.key, modifier=hotkey.modifier,
                                      description=f"goatlab annotate: {hotkey.shown}")  # fmt: skip
            command.on_trigger(safe(lambda _, action=hotkey.action: edits.hotkey(action)))

    def show_row(self, name: str) -> None:
        """``name``'s row of the Landmarks table: its state, marked when it is the current one."""
        session = self.view.session
        lm = session.get(name)
        key = "selected" if name == session.current else lm.status if lm is not None else None
        row = self.rows[name]
        row.label = ("▶ " if name == session.current else "") + row_label(LANDMARK_NAMES.index(name), name, lm)
        row.color = ROW_COLORS[key if lm is not None or key == "selected" else "to do"]

    def show_texts(self) -> None:
        """The progress over the dataset, the last save, and the current landmark."""
        view = self.view
        session, statuses = view.session, view.statuses
        index = view.scans.open_index()
        if index is not None:
            statuses[index] = dataclasses.replace(
                statuses[index], counts={s: sum(lm.status == s for lm in session.landmark_set())
                                         for s in ("placed", "unsure", "occluded")})  # fmt: skip
        done = sum(s.done for s in statuses)
        left = sum(s.total - s.decided for s in statuses)
        self.progress.content = (
            f"**{statuses[index].label if index is not None else session.scan.path.name}**: "
            f"{session.decided}/{session.total} landmarks  \n"
            f"Dataset: {done}/{len(statuses)} scans done, {left} landmarks left"
        )
        saved = session.last_saved
        self.saved.content = (
            f"Last saved {time.strftime('%H:%M:%S', time.localtime(saved))} to `{session.landmarks_path.name}`"
            if saved is not None else "Nothing saved yet: each change is saved at once."
        ) + (f"  \nSigned off by {session.review.by}" if session.review is not None else "")  # fmt: skip
        name = session.current
        if name is None:
            self.current.content = ("### All 32 landmarks are done\nOpen the **next unfinished scan**, or click a "
                                    "row of the Landmarks table to place one again.")  # fmt: skip
            return
        lm = session.get(name)
        again = f" (now {lm.status}, {lm.source}: a click replaces it)" if lm is not None else ""
        proposal = " Its proposal is shown in blue: Enter accepts it." if name in session.proposals else ""
        self.current.content = (
            f"### {landmark_label(name)}\n`{name}`, {landmark_region(name)}{again}  \n"
            f"Click it on the scan, or mark it occluded.{proposal}"
        )
        view.app.pictures.request(name, self._picture_ready)
        upcoming = session.next_unplaced(name)
        if upcoming is not None:
            view.app.pictures.request(upcoming)  # drawn in the background meanwhile

    def _picture_ready(self, name: str, image: np.ndarray) -> None:
        session = self.view.session
        if session is not None and session.current == name:
            self.picture.image = image
