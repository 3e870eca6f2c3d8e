"""Annotate: place the 32 body landmarks on goat scans, in the browser.

Opens the first unfinished scan of a dataset (or, after a restart, the one the annotator had open,
with its undo history), framed beside the panel, with the progress over the dataset. The landmark to
place next is named with its body region and a reference picture of the template goat; a click on
the scan places it on the surface seen under the cursor (a click into a hole of the scan snaps to
the surface round it, or is refused: :func:`goatlab.annotate.picking.pick_visible`) and the next one
comes up; after the last, the next unfinished scan is offered. The Landmarks table jumps to any
landmark; a shift-drag slides a marker along the surface (a plain drag turns the camera, never moves
a point). Hotkeys (:mod:`goatlab.ui.hotkeys`, changed with ``--hotkeys FILE``) for every step;
assisted proposals, named and accepted one at a time; 3D Slicer ``.mrk.json``, CSV and MeshLab ``.pp``
import and export; a reviewer's sign-off; another annotator's points in grey. Every
change is saved at once beside the scan, and a scan open in one browser is refused to the others
(``goatlab.annotate.AnnotationSession``: this file only wires widgets to it).

    goatlab ui annotate sample_data/synth          # then open http://127.0.0.1:8080

Each browser tab is its own annotator, with its own scan. A tab opened while the server's annotator
is annotating in another (``--own-sets``), or on a dataset others have worked on, first asks who is
annotating, offering the names known, and goes on with that annotator's scan and undo history; a
single annotator's tab opens at once.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
import torch
import viser

from goatlab.annotate.annotators import AnnotatorSet, annotator_sets
from goatlab.annotate.dataset import ScanStatus, check_annotator_name, list_scans
from goatlab.annotate.display import DISPLAY_FACES, DisplayMesh, display_mesh
from goatlab.annotate.lock import ScanLockedError, default_holder
from goatlab.annotate.picking import pick_visible
from goatlab.annotate.reference import landmark_label, landmark_region, reference_pictures
from goatlab.annotate.resume import known_annotators, read_resume, write_resume
from goatlab.annotate.scan import Scan, load_scan
from goatlab.annotate.session import AnnotationSession, Proposer
from goatlab.fit.assist import model_proposer
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import Landmark
from goatlab.io.slicer_markups import MRK_SUFFIX
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel
from goatlab.model.skeleton import LANDMARK_NAMES
from goatlab.ui.common import (  # fmt: skip
    SCAN_COLOR, check_port, colored_mesh_glb, guarded, load_png, look_at_box, notify, serve_forever, start_server,
)
from goatlab.ui.hotkeys import Hotkey, hotkey_table, load_hotkeys

if TYPE_CHECKING:
    from viser._gui_handles import GuiModalHandle  # not exported by viser

log = logging.getLogger(__name__)

STATUS_COLORS = {"placed": (30, 150, 60), "unsure": (245, 150, 0), "selected": (220, 20, 110)}
ROW_COLORS = {"placed": "green", "unsure": "orange", "occluded": "gray", "selected": "pink", "to do": None}
PROPOSAL_COLOR = (40, 120, 240)
OTHER_COLOR = (150, 150, 150)  # another annotator's points
NO_OTHER = "(none)"
MARKER_RADIUS = 0.007  # metres
LABEL_FACING = -0.3  # a name shows while cos(normal, toward the camera) is above this
LABEL_SHIFT = 1.8 * MARKER_RADIUS  # metres from a marker's centre to its name, across the view
LABEL_TURN = np.radians(25.0)
SIDE_ON = 0.5  # |cos| of the goat's left-right axis to the view's right above which the goat is seen from in front or behind  # the names move round their markers when the view turns farther than this
FILL_LIGHT = 2.2  # the hemisphere light's intensity: the scan about as bright as under viser's environment map
POINT_SIZE_MM = 4.0  # a point-cloud scan's points
DRAG_MODIFIER = "shift"  # held to drag a marker: a plain drag turns the camera
AIM_TRIES = 5  # camera reports awaited for the browser to take the camera the app set
DISPLAY_CACHE = 4  # scans whose drawn copy the app keeps
JUMP_ZOOM = 0.5  # a jump to a landmark brings the camera this much closer
# The control panel's width in pixels (viser's "medium" panel and its margin): the goat is framed in
# the part of the view left of it.
PANEL_PX = 340
# Where the camera looks from (model frame: +X toward the head, +Y the goat's left, +Z up). The
# first view is the goat's left side from in front and above: the head at the screen's left, away
# from the panel, and the nose (the first landmark) in sight.
OPEN_VIEW = (0.35, 1.0, 0.35)
VIEWS = {"Left": (0.0, 1.0, 0.12), "Right": (0.0, -1.0, 0.12), "Front": (1.0, 0.0, 0.12), "Top": (-0.15, 0.0, 1.0),
         "3/4": OPEN_VIEW}  # fmt: skip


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


@dataclasses.dataclass
class _Gui:
    progress: viser.GuiMarkdownHandle
    saved: viser.GuiMarkdownHandle
    current: viser.GuiMarkdownHandle
    picture: viser.GuiImageHandle
    rows: dict[str, viser.GuiButtonHandle]
    names: viser.GuiCheckboxHandle
    marker_size: viser.GuiSliderHandle
    point_size: viser.GuiSliderHandle
    opacity: viser.GuiSliderHandle
    proposals: viser.GuiCheckboxHandle
    others: viser.GuiDropdownHandle
    scans: viser.GuiDropdownHandle
    annotator: viser.GuiTextHandle
    landmark_file: viser.GuiTextHandle
    reviewer: viser.GuiTextHandle
    messages: viser.GuiMarkdownHandle


@dataclasses.dataclass
class _Question:
    """The "who is annotating?" window of a tab: its field for a name not offered, and a line for
    what was refused."""

    modal: GuiModalHandle
    typed: viser.GuiTextHandle
    note: viser.GuiMarkdownHandle


def _row_label(k: int, name: str, lm: Landmark | None) -> str:
    """``3. eye_l: placed (proposed-accepted)``: a table row, with where a landmark came from unless clicked."""
    if lm is None:
        return f"{k + 1}. {name}: to do"
    source = "" if lm.source == "clicked" else f" ({lm.source})"
    return f"{k + 1}. {name}: {lm.status}{source}"


class AnnotatorView:
    """One browser tab: its GUI, its scene, its :class:`AnnotationSession`.

    Each change redraws only what it changed: the markers, names and table rows of the landmarks
    it concerned (and of the current landmark before and after), never the whole scene or panel.
    """

    def __init__(self, app: AnnotateApp, client: viser.ClientHandle) -> None:
        self.app, self.client = app, client
        self.session: AnnotationSession | None = None
        self.statuses: list[ScanStatus] = []
        self._lock = threading.RLock()
        self._syncing = False
        self._camera_ready = threading.Event()
        self._framed = False
        # (position, look_at), metres, the camera was aimed at, until the browser reports it back; and
        # the camera's update time just after: a camera state of that time is the app's own, not a report.
        self._aim: tuple[np.ndarray, np.ndarray] | None = None
        self._aim_stamp = 0.0
        self._aim_direction, self._aim_tries = OPEN_VIEW, 0
        self._markers: dict[str, viser.IcosphereHandle] = {}
        self._labels: dict[str, tuple[viser.LabelHandle, np.ndarray]] = {}  # (label, the surface normal there)
        self._proposed: dict[str, tuple[viser.IcosphereHandle, viser.LabelHandle]] = {}
        self._highlighted: str | None = None  # the landmark drawn as current
        self._label_axis = np.array([0.0, 1.0, 0.0])  # the names stand this way (the view's right) of their markers
        self._dragging: str | None = None
        self._scan_node: viser.SceneNodeHandle | None = None
        self._others: dict[str, AnnotatorSet] = {}  # the other sets of the open scan, by annotator
        self._question: _Question | None = None  # "who is annotating?", while it is asked
        safe = guarded(self.error)
        self._safe = safe
        gui = client.gui
        tabs = gui.add_tab_group()
        with tabs.add_tab("Annotate", viser.Icon.POINTER):
            with gui.add_folder("Progress"):
                progress = gui.add_markdown("No scan open.")
                saved = gui.add_markdown("")
                next_scan = gui.add_button("Next unfinished scan", icon=viser.Icon.PLAYER_TRACK_NEXT)
            with gui.add_folder("Landmark"):
                current = gui.add_markdown("")
                picture = gui.add_image(np.full((8, 8, 3), 255, np.uint8), format="jpeg", jpeg_quality=85)  # light to send
                actions = gui.add_button_group("Actions", ("Occluded", "Unsure", "Undo", "Redo"))
            with gui.add_folder("Assist"):
                proposals = gui.add_checkbox("Proposals", False, hint="fit the goat model and propose the others (blue)")
                assist = gui.add_button_group("Proposal", ("Accept current", "Accept all", "Reject current"))
            messages = gui.add_markdown("")
        with tabs.add_tab("Landmarks", viser.Icon.LIST):
            gui.add_markdown("Click a row to place that landmark (again) and look at it. "
                             "Shift-drag a marker to slide it along the surface.")  # fmt: skip
            rows = {name: gui.add_button(_row_label(k, name, None)) for k, name in enumerate(LANDMARK_NAMES)}
        with tabs.add_tab("View", viser.Icon.EYE):
            views = gui.add_button_group("Look from", tuple(VIEWS))
            names = gui.add_checkbox("Names", True, hint="the landmarks' names beside their markers")
            marker_size = gui.add_slider("Marker size (mm)", 2.0, 30.0, 1.0, 1000 * MARKER_RADIUS,
                                         hint="the radius of the landmarks' spheres")  # fmt: skip
            point_size = gui.add_slider("Point size (mm)", 1.0, 15.0, 0.5, POINT_SIZE_MM,
                                        hint="a point cloud's points (sparse scans: larger)")  # fmt: skip
            opacity = gui.add_slider("Scan opacity", 0.1, 1.0, 0.05, 1.0, hint="see markers behind the surface")
            others = gui.add_dropdown("Other annotator", [NO_OTHER], hint="another annotator's set, in grey, to review")
            reload_others = gui.add_button("Reload the other sets", hint="sets saved since the scan was opened")
            gui.add_markdown("**Hotkeys** (also in the command palette, Ctrl+K)\n\n" + hotkey_table(app.hotkeys))
        with tabs.add_tab("Files", viser.Icon.FOLDER):
            scans = gui.add_dropdown("Scan", ["(none)"])
            open_buttons = gui.add_button_group("Scans", ("Open", "Previous", "Next unfinished"))
            annotator = gui.add_text("Annotator", initial_value=app.annotator,
                                     hint="the name in the lock; another name reopens the scan as that annotator")  # fmt: skip
            landmark_file = gui.add_text("Landmark file", initial_value="",
                                         hint="3D Slicer .mrk.json, .csv, MeshLab .pp or .landmarks.json; "
                                              "relative paths are beside the scan")  # fmt: skip
            file_buttons = gui.add_button_group("Landmarks", ("Import", "Export"))
            reviewer = gui.add_text("Reviewer", initial_value="", hint="who signs this scan's set off")
            sign_off = gui.add_button("Sign off", icon=viser.Icon.CHECK, hint="all 32 decided: record the review")
        self.gui = _Gui(progress, saved, current, picture, rows, names, marker_size, point_size, opacity, proposals, others, scans,
                        annotator, landmark_file, reviewer, messages)  # fmt: skip

        next_scan.on_click(safe(lambda _: self.next_scan()))
        actions.on_click(safe(lambda event: self.action(event.target.value)))
        assist.on_click(safe(lambda event: self.assist(event.target.value)))
        proposals.on_update(safe(lambda _: self._syncing or self.show_proposals(proposals.value)))
        for name, row in rows.items():
            row.on_click(safe(lambda _, name=name: self.jump(name)))
        views.on_click(safe(lambda event: self.frame(VIEWS[event.target.value])))
        names.on_update(safe(lambda _: self.face_labels()))
        marker_size.on_update(safe(lambda _: self._resize_markers()))
        reload_others.on_click(safe(lambda _: self._list_others()))
        point_size.on_update(safe(lambda _: self._style_scan()))
        opacity.on_update(safe(lambda _: self._style_scan()))
        open_buttons.on_click(safe(lambda event: self.scan_button(event.target.value)))
        annotator.on_update(safe(lambda _: self._syncing or self._reopen_as(annotator.value)))
        file_buttons.on_click(safe(lambda event: self.landmark_file(event.target.value)))
        sign_off.on_click(safe(lambda _: self.sign_off()))
        others.on_update(safe(lambda _: self._syncing or self.show_other()))
        for hotkey in app.hotkeys:
            command = gui.add_command(hotkey.description.capitalize(), hotkey=hotkey.key, modifier=hotkey.modifier,
                                      description=f"goatlab annotate: {hotkey.shown}")  # fmt: skip
            command.on_trigger(safe(lambda _, action=hotkey.action: self.hotkey(action)))
        client.scene.on_click()(safe(lambda event: self.click(event.ray_origin, event.ray_direction)))
        client.camera.on_update(safe(lambda _: self._camera_moved()))

    # ---- reporting ------------------------------------------------------------------------------

    def error(self, message: str) -> None:
        """Show an error: a red notification and the messages panel, and the window asking who is
        annotating while it is open (nothing was changed)."""
        self.gui.messages.content = f"**Error:** {message}"
        if self._question is not None:
            self._question.note.content = f"**{message}**"
        notify(self.client, "Not done", message, error=True)

    def info(self, message: str) -> None:
        self.gui.messages.content = message
        notify(self.client, "Done", message)

    # ---- scans ----------------------------------------------------------------------------------

    def start(self) -> None:
        """Open the annotator's scan at once (:meth:`resume`), unless who is annotating is in doubt:
        the server's annotator is annotating in another tab (own sets), or others have worked on the
        dataset. Then the tab asks first, offering the names known (:meth:`_ask_who`)."""
        default = self.app.annotator
        busy = self._busy_names()
        known = known_annotators(self.app.data)
        if self.app.own_sets and default in busy:
            reason = f"**{default}** is annotating in another tab."
        elif set(known) - {default}:
            reason = f"{len(set(known) | {default})} annotators have worked on this dataset."
        else:
            self.resume()
            return
        self._ask_who(reason, [name for name in dict.fromkeys([default, *known]) if name not in busy])

    def _busy_names(self) -> set[str]:
        """The annotators with a scan open in the other tabs."""
        return {v.annotator for v in list(self.app.views.values()) if v is not self and v.session is not None}

    def _ask_who(self, reason: str, names: list[str]) -> None:
        """A window over the view: a button per name offered (with the scan each had open), and a field
        for another name."""
        gui = self.client.gui
        self.gui.messages.content = "Who is annotating? Choose in the window over the view."
        with gui.add_modal("Who is annotating?") as modal:
            gui.add_markdown(f"{reason} Choose your name: you go on with your own scan and undo history.")
            for name in names:
                resumed = read_resume(self.app.data, name)
                was = f"had {resumed.parent.name}/{resumed.name} open" if resumed is not None else "no scan open yet"
                button = gui.add_button(name, icon=viser.Icon.USER, hint=was)
                button.on_click(self._safe(lambda _, name=name: self._chosen(name)))
            typed = gui.add_text("Another name", initial_value="")
            start = gui.add_button("Start as this name", icon=viser.Icon.PLAYER_PLAY)
            start.on_click(self._safe(lambda _: self._chosen(typed.value.strip())))
            note = gui.add_markdown("")
        self._question = _Question(modal, typed, note)

    def _chosen(self, name: str) -> None:
        """The annotator is ``name`` (from the window, or typed in the Files tab meanwhile): resume."""
        if not name:
            raise GoatlabInputError("type your name, or choose one of the names above")
        if self.app.own_sets:
            check_annotator_name(name)  # it names the annotator's own set
            if name in self._busy_names():
                raise GoatlabInputError(f"{name} is annotating in another tab: choose your own name")
        with self._lock:
            if self._question is None:
                return  # chosen twice: the first choice stands
            self._question.modal.close()
            self._question = None
            self._syncing = True
            self.gui.annotator.value = name
            self._syncing = False
            self.resume()

    def resume(self) -> None:
        """Open the scan this annotator had open (after a restart), else the first unfinished one
        not open elsewhere."""
        self.statuses = list_scans(self.app.data, self._owner)
        resumed = read_resume(self.app.data, self.annotator)
        candidates = ([resumed] if resumed is not None else []) + [s.scan for s in self.statuses if not s.done]
        for scan in candidates + [self.statuses[0].scan]:
            try:
                self.open(scan)
                return
            except ScanLockedError as e:
                self.gui.messages.content = str(e)
        self._show_scan_list()

    @property
    def annotator(self) -> str:
        return self.gui.annotator.value or self.app.annotator

    @property
    def _owner(self) -> str | None:
        """Whose set is annotated: the annotator's own (``--own-sets``), else the scan's main set (None)."""
        return self.annotator if self.app.own_sets else None

    def _show_scan_list(self) -> None:
        """The scan list (with each scan's progress), showing the open scan."""
        options = [s.summary() for s in self.statuses]
        index = self._open_index()
        self._syncing = True
        self.gui.scans.options = options
        self.gui.scans.value = options[index if index is not None else 0]
        self._syncing = False

    def _open_index(self) -> int | None:
        current = self.session.scan.path.resolve() if self.session else None
        return next((i for i, s in enumerate(self.statuses) if s.scan.resolve() == current), None)

    def scan_button(self, what: str) -> None:
        if what == "Open":
            self.open(self.statuses[self.gui.scans.options.index(self.gui.scans.value)].scan)
        elif what == "Previous":
            self.previous_scan()
        else:
            self.next_scan()

    def next_scan(self) -> None:
        """Open the next scan (after the open one, wrapping) that is not finished nor open elsewhere."""
        self.statuses = list_scans(self.app.data, self._owner)
        here = self._open_index() or 0
        for k in range(1, len(self.statuses) + 1):
            s = self.statuses[(here + k) % len(self.statuses)]
            if not s.done and s.locked_by is None and s.error is None:
                self.open(s.scan)
                return
        self.info(f"Every scan of {self.app.data} is annotated (or open in another browser).")

    def previous_scan(self) -> None:
        here = self._open_index() or 0
        self.open(self.statuses[(here - 1) % len(self.statuses)].scan)

    def open(self, scan: Path) -> None:
        """Open ``scan`` (closing the one open); a refusal leaves the open one as it was."""
        with self._lock:
            session = AnnotationSession(scan, units=self.app.units, holder=self.annotator, annotator=self._owner)
            if self.session is not None:
                self.session.close()
            self.session = session
            write_resume(self.app.data, self.annotator, scan)
            self.statuses = list_scans(self.app.data, self._owner)
            self._syncing = True
            self.gui.landmark_file.value = f"{scan.stem}{MRK_SUFFIX}"
            self.gui.proposals.value = False
            self._syncing = False
            self._list_others()
            self.show_scan()
            self._highlighted = None
            self.refresh(LANDMARK_NAMES)
            self._show_scan_list()
            self._framed = False
            self.frame()
            undo = f" (undo history: {len(session._undo)} steps)" if session.can_undo else ""
            self.gui.messages.content = f"Opened {scan}{undo}."

    def _reopen_as(self, annotator: str) -> None:
        if not annotator:
            return
        if self._question is not None:
            self._chosen(annotator)
        elif self.session is not None:
            self.open(self.session.scan.path)

    def close(self) -> None:
        with self._lock:
            if self.session is not None:
                self.session.close()
                self.session = None

    def show_scan(self) -> None:
        """Draw the open scan, and its landmarks afresh."""
        scene = self.client.scene
        for node in ("/landmarks", "/names", "/proposed"):
            scene.remove_by_name(node)
        self._markers, self._labels, self._proposed = {}, {}, {}
        scan = self.session.scan
        self.gui.point_size.disabled = scan.is_mesh
        self.gui.opacity.disabled = not scan.is_mesh
        self._style_scan(redraw=True)

    def _style_scan(self, redraw: bool = False) -> None:
        """The scan with the point size and opacity asked for (a mesh's opacity is one property; a
        coloured mesh is sent again)."""
        if self.session is None:
            return
        scan, scene = self.session.scan, self.client.scene
        opacity = float(self.gui.opacity.value)
        if not scan.is_mesh:
            size = float(self.gui.point_size.value) / 1000.0
            if redraw or self._scan_node is None:
                colors = scan.colors if scan.colors is not None else np.array(SCAN_COLOR, np.uint8)
                self._scan_node = scene.add_point_cloud("/scan", scan.vertices, colors, point_size=size)
            else:
                self._scan_node.point_size = size
            return
        drawn = self.app.display_mesh(scan)
        if drawn.colors is not None:
            alpha = None if opacity >= 1.0 else opacity
            self._scan_node = scene.add_glb("/scan", colored_mesh_glb(drawn.vertices, drawn.faces, drawn.colors, alpha),
                                            cast_shadow=False, receive_shadow=False)  # fmt: skip
        elif not redraw and isinstance(self._scan_node, viser.MeshHandle):
            self._scan_node.opacity = None if opacity >= 1.0 else opacity
        else:
            self._scan_node = scene.add_mesh_simple("/scan", drawn.vertices, drawn.faces, color=SCAN_COLOR,
                                                    opacity=None if opacity >= 1.0 else opacity, cast_shadow=False,
                                                    receive_shadow=False)  # fmt: skip

    # ---- camera ---------------------------------------------------------------------------------

    def _camera_moved(self) -> None:
        camera = self.client.camera
        if not self._camera_ready.is_set():
            self._camera_ready.set()
        with self._lock:
            if self.session is not None and not self._framed:
                self.frame()
            elif self._aim is not None and camera.update_timestamp != self._aim_stamp:
                # A report received since the app aimed (one received before, and read only now, holds
                # the app's own aim written over it: it tells nothing of the browser). A browser still
                # starting up may report its own camera after ours, and one that had not applied ours
                # yet reports its old one: aim again until it reports ours (a few times at most, so a
                # person moving it at once is not fought).
                position, look_at = self._aim
                aimed = (np.linalg.norm(np.asarray(camera.position) - position) < 1e-3
                         and np.linalg.norm(np.asarray(camera.look_at) - look_at) < 1e-3)  # fmt: skip
                self._aim_tries += 1
                if aimed or self._aim_tries > AIM_TRIES:
                    self._aim = None
                else:
                    self._aim_at(self._aim_direction)
        if self.session is not None:
            self._place_names()
        self.face_labels()

    def frame(self, direction: tuple[float, float, float] = OPEN_VIEW) -> None:
        """Aim the camera at the whole goat from ``direction``, beside the panel."""
        with self._lock:
            self._aim_tries = 0
            self._aim_at(direction)

    def _aim_at(self, direction: tuple[float, float, float]) -> None:
        """:meth:`frame`'s aim, sent (again) unless the camera is there already."""
        camera = self.client.camera
        if _camera_known(camera):  # it may have been reported before this view listened
            self._camera_ready.set()
        if self.session is None or not self._camera_ready.is_set():
            return
        v = self.session.scan.vertices
        stamp = camera.update_timestamp
        look_at_box(camera, v.min(0), v.max(0), direction, panel_px=PANEL_PX)
        self._aim_direction, self._framed = direction, True
        if camera.update_timestamp != stamp:  # sent: aimed once the browser reports it back
            self._aim = (np.array(camera.position, dtype=np.float64), np.array(camera.look_at, dtype=np.float64))
            self._aim_stamp = camera.update_timestamp
        elif self._aim is not None and stamp != self._aim_stamp:
            self._aim = None  # nothing to send: the browser's last report is this view already

    @property
    def aimed(self) -> bool:
        """Whether the browser shows the view the app last aimed the camera at: it has reported it
        back (or was moved by hand meanwhile). Until then a click's ray is the old view's."""
        return self._framed and self._aim is None

    def jump(self, name: str) -> None:
        """Make ``name`` the current landmark (a click places it again) and look at it if it is placed."""
        session = self._need_session()
        with self._lock:
            before = self._snapshot()
            session.select(name)
            self.refresh(self._changed(before))
        lm = session.get(name)
        if lm is not None and lm.position is not None:
            camera = self.client.camera
            with self._lock:
                self._aim = None  # this view replaces one still being aimed: not aimed again
                eye, target = np.asarray(camera.position), np.asarray(camera.look_at)
                camera.look_at = tuple(lm.position)
                camera.position = tuple(lm.position + (eye - target) * JUMP_ZOOM)

    # ---- annotation -----------------------------------------------------------------------------

    def _need_session(self) -> AnnotationSession:
        if self.session is None:
            raise GoatlabInputError("open a scan first")
        return self.session

    def _snapshot(self) -> tuple[dict[str, Landmark], dict[str, np.ndarray]]:
        session = self._need_session()
        return {lm.name: lm for lm in session.landmark_set()}, dict(session.proposals)

    def _changed(self, before: tuple[dict[str, Landmark], dict[str, np.ndarray]]) -> set[str]:
        """The landmarks whose state or proposal differ from ``before`` (a :meth:`_snapshot`)."""
        after = self._snapshot()
        changed = set()
        for old, new in zip(before, after):
            for name in old.keys() | new.keys():
                a, b = old.get(name), new.get(name)
                if a is None or b is None or not _same(a, b):
                    changed.add(name)
        return changed

    def click(self, origin: tuple[float, float, float], direction: tuple[float, float, float]) -> None:
        """A click in the 3D view: place the current landmark on the surface seen under the cursor."""
        with self._lock:
            session = self._need_session()
            if session.current is None:
                self.gui.messages.content = "All landmarks are annotated: click a row of the table to place one again."
                return
            before = self._snapshot()
            placement = session.place_at_ray(np.asarray(origin), np.asarray(direction))
            if placement.name is None:
                self.error(placement.pick.refused)
                return
            self.refresh(self._changed(before))
            snap = placement.pick.snap
            self.gui.messages.content = f"Placed {placement.name}" + (
                f", snapped {snap * 1000:.0f} mm onto the surface round a hole in the scan." if snap else "."
            )

    def _drag(self, event: viser.SceneNodeDragEvent, name: str) -> None:
        """Shift-drag of a marker: it slides along the surface under the cursor; saved at release."""
        with self._lock:
            session = self._need_session()
            if event.phase == "start":
                self._dragging = name
                return
            if self._dragging != name:
                return
            eye = np.asarray(self.client.camera.position, dtype=np.float64)
            picked = pick_visible(session.scan, eye, np.asarray(event.end_position) - eye)
            if event.phase == "update":
                if picked.point is not None:
                    self._markers[name].position = tuple(picked.point)
                return
            self._dragging = None
            if picked.point is None:
                self._show_landmark(name)
                self.error(f"{name} was not moved: {picked.refused}")
                return
            before = self._snapshot()
            session.move(name, picked.point)
            self.refresh(self._changed(before))
            self.gui.messages.content = f"Moved {name}."

    def action(self, what: str) -> None:
        with self._lock:
            session = self._need_session()
            before = self._snapshot()
            {"Occluded": session.mark_occluded, "Unsure": session.toggle_unsure,
             "Undo": session.undo, "Redo": session.redo}[what]()  # fmt: skip
            changed = self._changed(before)
            if what in ("Undo", "Redo") and not changed and session.current == self._highlighted:
                self.gui.messages.content = f"Nothing to {what.lower()}."
            self.refresh(changed)

    def hotkey(self, action: str) -> None:
        """What a hotkey (:data:`goatlab.ui.hotkeys.ACTIONS`) does."""
        if action in ("occluded", "unsure", "undo", "redo"):
            self.action(action.capitalize())
        elif action == "place":
            self.assist("Accept current")
        elif action in ("next_landmark", "previous_landmark"):
            session = self._need_session()
            step = 1 if action == "next_landmark" else -1
            here = LANDMARK_NAMES.index(session.current) if session.current else -step
            self.jump(LANDMARK_NAMES[(here + step) % len(LANDMARK_NAMES)])
        elif action == "next_scan":
            self.next_scan()
        elif action == "previous_scan":
            self.previous_scan()
        elif action == "proposals":
            self.show_proposals(not self.gui.proposals.value)
        elif action == "labels":
            self.gui.names.value = not self.gui.names.value
            self.face_labels()

    def landmark_file(self, what: str) -> None:
        """Import or export the landmark file named in the Files tab (its format by its name)."""
        with self._lock:
            session = self._need_session()
            path = session.scan.path.parent / Path(self.gui.landmark_file.value or f"{session.scan.path.stem}{MRK_SUFFIX}")
            if what == "Import":
                before = self._snapshot()
                count = session.import_file(path)
                self.refresh(self._changed(before))
                self.info(f"Imported {count} landmarks from {path}.")
            else:
                self.info(f"Exported {session.decided} landmarks to {session.export_file(path)}.")

    def sign_off(self) -> None:
        """The reviewer named signs the open scan's set off (all 32 must be decided)."""
        with self._lock:
            review = self._need_session().sign_off(self.gui.reviewer.value.strip())
            self._show_texts()
            self.info(f"Signed off by {review.by} at {review.at}.")

    def _list_others(self) -> None:
        """The other annotators' sets of the open scan, for the Other annotator list (none chosen)."""
        session = self._need_session()
        self._others = {(s.annotator or "main set"): s for s in annotator_sets(session.scan.path)
                        if s.path.resolve() != session.landmarks_path.resolve() and s.landmarks is not None}  # fmt: skip
        self._syncing = True
        self.gui.others.options = [NO_OTHER, *self._others]
        self.gui.others.value = NO_OTHER
        self._syncing = False
        self.client.scene.remove_by_name("/others")

    def _resize_markers(self) -> None:
        with self._lock:
            radius = float(self.gui.marker_size.value) / 1000.0
            for marker in self._markers.values():
                marker.radius = radius
            for marker, _ in self._proposed.values():
                marker.radius = 0.8 * radius
            if self.session is not None:
                self._place_names(force=True)

    def show_other(self) -> None:
        """Another annotator's set of the open scan, in grey (their placed and unsure points)."""
        scene = self.client.scene
        scene.remove_by_name("/others")
        chosen = self._others.get(self.gui.others.value)
        if chosen is None:
            return
        placed = chosen.landmarks.in_units("m").placed_positions()
        if placed:
            scene.add_point_cloud("/others/points", np.stack(list(placed.values())).astype(np.float32), OTHER_COLOR,
                                  point_size=2e-3 * float(self.gui.marker_size.value), point_shape="circle")  # fmt: skip
        self.gui.messages.content = f"In grey: the {len(placed)} points of {self.gui.others.value}."

    def show_proposals(self, on: bool) -> None:
        """Assisted mode on (propose the landmarks not annotated yet from a fit of the goat model) or off."""
        with self._lock:
            session = self._need_session()
            self._syncing = True
            self.gui.proposals.value = on
            self._syncing = False
            before = self._snapshot()
            if on and not session.proposals:
                self.gui.messages.content = "Fitting the goat model to the landmarks placed so far and the scan ..."
                offered = session.propose(self.app.proposer())
                self.gui.messages.content = (f"{len(offered)} landmarks proposed (blue, named with a ?): accept one "
                                             "(Enter) or all, place any by hand, or reject one.")  # fmt: skip
            for handle, label in self._proposed.values():
                handle.visible = label.visible = on
            self.refresh(self._changed(before))

    def assist(self, what: str) -> None:
        """Accept the current landmark's proposal or all of them, or reject the current one's (placing a
        landmark by hand replaces its proposal)."""
        with self._lock:
            session = self._need_session()
            before = self._snapshot()
            name = session.current
            if what == "Accept all":
                self.gui.messages.content = f"Accepted {len(session.accept_proposals())} proposals."
            elif name is None or name not in session.proposals:
                hint = "press P for proposals" if not session.proposals else "click it on the scan"
                raise GoatlabInputError(f"{name or 'no landmark'} has no proposal: {hint}, or mark it occluded")
            elif what == "Accept current":
                session.accept_proposals([name])
                session.current = session.next_unplaced(name)
                self.gui.messages.content = f"Accepted the proposal of {name}."
            else:
                session.reject_proposal()
                self.gui.messages.content = f"Rejected the proposal of {name}."
            self.refresh(self._changed(before))

    # ---- display --------------------------------------------------------------------------------

    def refresh(self, changed: Iterable[str]) -> None:
        """Redraw the landmarks in ``changed`` and the current one (before and after), then the texts."""
        session = self.session
        current = session.current
        for name in (set(changed) | {self._highlighted, current}) - {None}:
            self._show_landmark(name)
        self.client.flush()  # the markers go out at once; the texts and the next picture follow
        finished = self._highlighted is not None and current is None and session.decided == session.total
        self._highlighted = current
        self._show_texts()
        if finished:
            notify(self.client, "Scan done", "All 32 landmarks are annotated: Next unfinished scan opens the next one.")

    def _show_landmark(self, name: str) -> None:
        """One landmark's marker, name, proposal and table row."""
        session, scene = self.session, self.client.scene
        lm = session.get(name)
        key = "selected" if name == session.current else lm.status if lm is not None else None
        row = self.gui.rows[name]
        row.label = ("▶ " if name == session.current else "") + _row_label(LANDMARK_NAMES.index(name), name, lm)
        row.color = ROW_COLORS[key if lm is not None or key == "selected" else "to do"]
        if lm is None or lm.position is None:
            marker, shown = self._markers.pop(name, None), self._labels.pop(name, None)
            if marker is not None:
                marker.remove()
            if shown is not None:
                shown[0].remove()
        else:
            position = tuple(float(x) for x in lm.position)
            marker = self._markers.get(name)
            if marker is None:
                marker = scene.add_icosphere(f"/landmarks/{name}", radius=self._radius, color=STATUS_COLORS[key],
                                             position=position, cast_shadow=False)  # fmt: skip
                marker.on_drag("left", modifier=DRAG_MODIFIER)(self._safe(lambda event, n=name: self._drag(event, n)))
                self._markers[name] = marker
            else:
                marker.position, marker.color = position, STATUS_COLORS[key]
            normal = session.scan.normals_at(lm.position[None])[0]
            at = self._beside(name, lm.position)
            if name in self._labels:
                label = self._labels[name][0]
                label.position = at
            else:
                label = scene.add_label(f"/names/{name}", name, font_screen_scale=0.85, anchor=self._anchor(name),
                                        position=at)  # fmt: skip
            self._labels[name] = (label, normal)
            self._face(label, normal, np.asarray(self.client.camera.position, float) if self._camera_ready.is_set()
                       else None)  # fmt: skip
        self._show_proposal(name)

    def _show_proposal(self, name: str) -> None:
        session, scene = self.session, self.client.scene
        proposal = session.proposals.get(name)
        shown = self._proposed.pop(name, None)
        if shown is not None:
            for handle in shown:
                handle.remove()
        if proposal is None:
            return
        position = tuple(float(x) for x in proposal)
        marker = scene.add_icosphere(f"/proposed/{name}", radius=0.8 * self._radius, color=PROPOSAL_COLOR,
                                     position=position, cast_shadow=False, visible=self.gui.proposals.value)  # fmt: skip
        marker.on_click(self._safe(lambda _, n=name: self._accept_clicked(n)))
        label = scene.add_label(f"/proposed/{name}_name", f"{name}?", font_screen_scale=0.75,
                                anchor=self._anchor(name), position=self._beside(name, proposal),
                                visible=self.gui.proposals.value and self.gui.names.value)  # fmt: skip
        self._proposed[name] = (marker, label)

    def _accept_clicked(self, name: str) -> None:
        with self._lock:
            session = self._need_session()
            session.select(name)
        self.assist("Accept current")

    def _show_texts(self) -> None:
        """The progress over the dataset, the last save, and the current landmark."""
        session = self.session
        index = self._open_index()
        if index is not None:
            self.statuses[index] = dataclasses.replace(
                self.statuses[index], counts={s: sum(lm.status == s for lm in session.landmark_set())
                                              for s in ("placed", "unsure", "occluded")})  # fmt: skip
        done = sum(s.done for s in self.statuses)
        left = sum(s.total - s.decided for s in self.statuses)
        self.gui.progress.content = (
            f"**{self.statuses[index].label if index is not None else session.scan.path.name}**: "
            f"{session.decided}/{session.total} landmarks  \n"
            f"Dataset: {done}/{len(self.statuses)} scans done, {left} landmarks left"
        )
        saved = session.last_saved
        self.gui.saved.content = (
            f"Last saved {time.strftime('%H:%M:%S', time.localtime(saved))} to `{session.landmarks_path.name}`"
            if saved is not None else "Nothing saved yet: each change is saved at once."
        ) + (f"  \nSigned off by {session.review.by}" if session.review is not None else "")  # fmt: skip
        name = session.current
        if name is None:
            self.gui.current.content = ("### All 32 landmarks are done\nOpen the **next unfinished scan**, or click a "
                                        "row of the Landmarks table to place one again.")  # fmt: skip
            return
        lm = session.get(name)
        again = f" (now {lm.status}, {lm.source}: a click replaces it)" if lm is not None else ""
        proposal = " Its proposal is shown in blue: Enter accepts it." if name in session.proposals else ""
        self.gui.current.content = (
            f"### {landmark_label(name)}\n`{name}`, {landmark_region(name)}{again}  \n"
            f"Click it on the scan, or mark it occluded.{proposal}"
        )
        self.app.pictures.request(name, self._picture_ready)
        upcoming = session.next_unplaced(name)
        if upcoming is not None:
            self.app.pictures.request(upcoming)  # drawn in the background meanwhile

    @property
    def _radius(self) -> float:
        """The markers' radius, metres."""
        return float(self.gui.marker_size.value) / 1000.0

    def _camera_right(self) -> np.ndarray:
        """(3,) unit vector to the right of the view (+Y before the browser has reported its camera)."""
        if not self._camera_ready.is_set():
            return np.array([0.0, 1.0, 0.0])
        camera = self.client.camera
        right = np.cross(np.asarray(camera.look_at) - np.asarray(camera.position), [0.0, 0.0, 1.0])
        norm = float(np.linalg.norm(right))
        return right / norm if norm > 1e-9 else np.array([0.0, 1.0, 0.0])

    def _side(self, name: str) -> float:
        """+1 when ``name`` stands right of its marker in the view, -1 left. Seen from in front or
        behind, a side's names go outward, on the side of the screen where that side of the goat is;
        seen from a side, left-side names go left and the others right (neighbours such as the ear
        bases and the poll spread apart); midline names go right."""
        sign = {"_l": 1.0, "_r": -1.0}.get(name[-2:])
        if sign is None:
            return 1.0
        across = float(self._label_axis @ [0.0, 1.0, 0.0])  # how far the goat's left shows to the screen's right
        if abs(across) < SIDE_ON:
            return -1.0 if sign > 0 else 1.0
        return sign * np.sign(across)

    def _beside(self, name: str, position: np.ndarray) -> tuple[float, float, float]:
        """Where a name stands: beside its marker across the view (:meth:`_side`), so that it never
        covers the marker, however near the camera."""
        shift = LABEL_SHIFT * self._radius / MARKER_RADIUS
        return tuple(float(x) for x in np.asarray(position, float) + self._side(name) * shift * self._label_axis)

    def _anchor(self, name: str) -> str:
        """The label's end at its point: its left end for a name right of the marker, else its right end."""
        return "center-left" if self._side(name) > 0 else "center-right"

    def _place_names(self, force: bool = False) -> None:
        """After the view turned (or the markers' size changed): the names move round their markers to
        stay beside them."""
        right = self._camera_right()
        if not force and np.arccos(np.clip(float(right @ self._label_axis), -1.0, 1.0)) < LABEL_TURN:
            return
        self._label_axis = right
        session = self.session
        with self._lock:
            for name, (label, _) in self._labels.items():
                lm = session.get(name)
                if lm is not None and lm.position is not None:
                    label.position, label.anchor = self._beside(name, lm.position), self._anchor(name)
            for name, (_, label) in self._proposed.items():
                label.position, label.anchor = self._beside(name, session.proposals[name]), self._anchor(name)

    def _face(self, label: viser.LabelHandle, normal: np.ndarray, eye: np.ndarray | None) -> None:
        """Show a name while names are on and its point faces the camera (or is seen at a grazing angle)."""
        facing = True
        if eye is not None:
            at = np.asarray(label.position, dtype=np.float64)
            to_eye = (eye - at) / max(float(np.linalg.norm(eye - at)), 1e-9)
            facing = float(np.dot(normal, to_eye)) > LABEL_FACING
        visible = facing and bool(self.gui.names.value)
        if label.visible != visible:
            label.visible = visible

    def face_labels(self) -> None:
        """Show the names of the landmarks on the side of the scan facing the camera (and the proposals')."""
        eye = np.asarray(self.client.camera.position, dtype=np.float64) if self._camera_ready.is_set() else None
        with self._lock:
            for label, normal in self._labels.values():
                self._face(label, normal, eye)
            for _, label in self._proposed.values():
                visible = bool(self.gui.names.value and self.gui.proposals.value)
                if label.visible != visible:
                    label.visible = visible

    def _picture_ready(self, name: str, image: np.ndarray) -> None:
        if self.session is not None and self.session.current == name:
            self.gui.picture.image = image


def _same(a: Landmark | np.ndarray, b: Landmark | np.ndarray) -> bool:
    """Whether two landmarks (or two proposals) are equal, field by field."""
    if isinstance(a, np.ndarray):
        return bool(np.array_equal(a, b))
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if x is None or y is None or not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


def _camera_known(camera: viser.CameraHandle) -> bool:
    """Whether the browser has reported its camera (viser's camera properties assert that it has)."""
    try:
        return camera.image_height > 0
    except AssertionError:
        return False


class AnnotateApp:
    """The annotate app on a server: one :class:`AnnotatorView` per connected browser, which opens
    the annotator's scan as it connects. ``proposer``: assisted mode's (default: a fit of ``model``)."""

    def __init__(self, server: viser.ViserServer, data: Path, annotator: str, units: str | None,
                 model: Path, cache_dir: Path | None = None, hotkeys: list[Hotkey] | None = None,
                 own_sets: bool = False, proposer: Proposer | None = None,
                 full_resolution: bool = False) -> None:  # fmt: skip
        self.data, self.annotator, self.units, self.own_sets = data, annotator, units, own_sets
        self.hotkeys = hotkeys if hotkeys is not None else load_hotkeys()
        self.pictures = ReferencePictures(model, cache_dir)
        self.model_path = model
        self._proposer = proposer
        self.full_resolution = full_resolution
        self._display: dict[tuple[Path, int], DisplayMesh] = {}
        self._display_lock = threading.Lock()
        self.views: dict[int, AnnotatorView] = {}
        server.scene.set_up_direction("+z")
        # Lights a software renderer draws fast (each click waits for a frame or two: the marker's
        # time, benchmarks/bench_annotate.py): no shadow maps (about a third of every frame; a
        # scan's shadow on itself shows no landmark better than its shading), and a hemisphere light
        # for the fill instead of the environment map's image lighting (about half of the rest).
        server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        server.scene.configure_environment_map(None)
        server.scene.add_light_hemisphere("/fill", sky_color=(255, 255, 255), ground_color=(90, 90, 90),
                                          intensity=FILL_LIGHT)  # fmt: skip
        server.gui.configure_theme(control_width="medium")  # PANEL_PX is its width
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def display_mesh(self, scan: Scan) -> DisplayMesh:
        """What the browsers draw of a mesh scan (:func:`goatlab.annotate.display.display_mesh`; the
        whole mesh with ``full_resolution``), made once per scan file."""
        key = (scan.path.resolve(), scan.path.stat().st_mtime_ns)
        with self._display_lock:
            if key not in self._display:
                limit = len(scan.faces) if self.full_resolution else DISPLAY_FACES
                self._display = {key: display_mesh(scan.vertices, scan.faces, scan.colors, limit),
                                 **dict(list(self._display.items())[-DISPLAY_CACHE + 1:])}  # fmt: skip
            return self._display[key]

    def proposer(self) -> Proposer:
        """The assisted-mode proposer (the goat model, loaded on first use)."""
        if self._proposer is None:
            self._proposer = model_proposer(GoatModel.load(self.model_path))
        return self._proposer

    def _connect(self, client: viser.ClientHandle) -> None:
        view = AnnotatorView(self, client)
        self.views[client.client_id] = view
        guarded(view.error)(view.start)()

    def _disconnect(self, client: viser.ClientHandle) -> None:
        view = self.views.pop(client.client_id, None)
        if view is not None:
            view.close()


def main(
    data: Path,
    /,
    port: int = 8080,
    host: str = "127.0.0.1",
    annotator: str | None = None,
    units: Literal["m", "mm"] | None = None,
    model: Path = DEFAULT_MODEL_PATH,
    hotkeys: Path | None = None,
    own_sets: bool = False,
    full_resolution: bool = False,
) -> None:
    """Annotate the scans of a dataset in the browser.

    Args:
        data: a synthetic dataset (<goat>/<frame>/scan.ply), a folder of scans, or one scan file.
        port: the port to serve on (a port in use is refused, not moved).
        host: the address to serve on; 127.0.0.1 keeps it on this machine (another prints a warning).
        annotator: the name recorded in the scans' lock files (default: the login name).
        units: the scans' units (default: guessed from their size).
        model: the goat model whose template the reference pictures show.
        hotkeys: a JSON file changing the hotkeys ({"format": "goatlab.hotkeys/1", "occluded": "X", ...}).
        own_sets: each annotator annotates a set of their own (<scan stem>.annotators/<name>.landmarks.json),
            so that several can annotate one scan (goatlab agreement compares them); default: the scan's set.
        full_resolution: draw a mesh scan whole (a browser with a graphics card); by default one of more
            than 50,000 triangles is drawn decimated (clicks are always picked on the whole scan).
    """
    # Everything the browser would trip over is refused here, before serving.
    check_port(host, port)
    keys = load_hotkeys(hotkeys)
    holder = annotator or default_holder()
    statuses = list_scans(data, holder if own_sets else None)  # a folder without scans, a bad annotator name
    first = next((s for s in statuses if not s.done), statuses[0])
    load_scan(first.scan, units)  # a file that is not a scan
    torch.set_num_threads(1)  # assisted proposals on one core; the other draws and serves
    server = start_server(host, port, "goatlab annotate")
    AnnotateApp(server, Path(data), holder, units, Path(model), hotkeys=keys, own_sets=own_sets,
                full_resolution=full_resolution)
    serve_forever(server)


if __name__ == "__main__":
    import tyro

    tyro.cli(main)
