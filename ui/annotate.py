"""Annotate: place the 32 body landmarks on goat scans, in the browser.

Lists the scans of a dataset with their progress and opens one at a time (with its colours when it
has them). The landmark to place next is named with its body region and a reference picture of the
template goat; a click on the scan places it and the next one comes up. Any landmark can be selected
to place it again; occluded / unsure / undo / redo buttons; MeshLab ``.pp`` import and export. Every
change is saved at once beside the scan, and a scan open in one browser is refused to the others
(``goatlab.annotate.AnnotationSession``: this file only wires widgets to it).

    goatlab ui annotate sample_data/synth          # then open http://127.0.0.1:8080

Each browser tab is its own annotator, with its own scan.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import viser

from goatlab.annotate.dataset import ScanStatus, list_scans, scan_status
from goatlab.annotate.lock import default_holder
from goatlab.annotate.reference import landmark_label, landmark_region, reference_pictures
from goatlab.annotate.session import AnnotationSession, Proposer
from goatlab.fit.assist import model_proposer
from goatlab.io.errors import GoatlabInputError
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel
from goatlab.model.skeleton import LANDMARK_NAMES
from goatlab.ui.common import (
    SCAN_COLOR, colored_mesh_glb, guarded, load_png, look_at_box, notify, serve_forever, start_server,
)

log = logging.getLogger(__name__)

STATUS_COLORS = {"placed": (30, 150, 60), "unsure": (245, 150, 0), "selected": (220, 20, 110)}
PROPOSAL_COLOR = (40, 120, 240)
MARKER_RADIUS = 0.007  # metres
LABEL_OFFSET = 0.03  # metres off the surface
LABEL_FACING = -0.3  # a name shows while cos(normal, toward the camera) is above this
# Names of neighbouring landmarks (ear bases and poll, the two teats) spread apart: left-side names
# stand up-left of their point, right-side ones up-right, midline ones straight up.
LABEL_ANCHORS = collections.defaultdict(lambda: "bottom-center", {"_l": "bottom-right", "_r": "bottom-left"})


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
    scans: viser.GuiDropdownHandle
    annotator: viser.GuiTextHandle
    status: viser.GuiMarkdownHandle
    current: viser.GuiMarkdownHandle
    picture: viser.GuiImageHandle
    landmark: viser.GuiDropdownHandle
    pp_file: viser.GuiTextHandle
    messages: viser.GuiMarkdownHandle


def _option(name: str, session: AnnotationSession | None) -> str:
    lm = session.get(name) if session is not None else None
    return f"{name} - {lm.status if lm else 'to do'}"


class AnnotatorView:
    """One browser tab: its GUI, its scene, its :class:`AnnotationSession`."""

    def __init__(self, app: AnnotateApp, client: viser.ClientHandle) -> None:
        self.app, self.client = app, client
        self.session: AnnotationSession | None = None
        self.statuses: list[ScanStatus] = []
        self._lock = threading.RLock()
        self._syncing = False
        self._labels: list[tuple[viser.LabelHandle, np.ndarray, np.ndarray]] = []  # (label, position, normal)
        safe = guarded(self.error)
        gui = client.gui
        with gui.add_folder("Scans"):
            scans = gui.add_dropdown("Scan", ["(none)"])
            open_button = gui.add_button("Open", icon=viser.Icon.FOLDER_OPEN)
            annotator = gui.add_text("Annotator", initial_value=app.annotator)
            status = gui.add_markdown("No scan open.")
        with gui.add_folder("Landmark"):
            current = gui.add_markdown("")
            picture = gui.add_image(np.full((8, 8, 3), 255, np.uint8), format="png")
            landmark = gui.add_dropdown("Select", [_option(n, None) for n in LANDMARK_NAMES],
                                        hint="pick a landmark to place it again")  # fmt: skip
            actions = gui.add_button_group("Actions", ("Occluded", "Unsure", "Undo", "Redo"))
        with gui.add_folder("Assist"):
            assist = gui.add_button_group("Proposals", ("Propose", "Accept all", "Reject current"))
        with gui.add_folder("MeshLab .pp", expand_by_default=False):
            pp_file = gui.add_text("File", initial_value="", hint="relative paths are beside the scan")
            pp_buttons = gui.add_button_group("PickPoints", ("Import", "Export"))
        messages = gui.add_markdown("")
        self.gui = _Gui(scans, annotator, status, current, picture, landmark, pp_file, messages)
        self.refresh_scan_list()

        open_button.on_click(safe(lambda _: self.open(self.selected_scan())))
        landmark.on_update(safe(lambda _: self.select(landmark.value.split(" ")[0])))
        actions.on_click(safe(lambda event: self.action(event.target.value)))
        pp_buttons.on_click(safe(lambda event: self.pp(event.target.value)))
        assist.on_click(safe(lambda event: self.assist(event.target.value)))
        client.scene.on_click()(safe(lambda event: self.click(event.ray_origin, event.ray_direction)))
        client.camera.on_update(safe(lambda _: self.face_labels()))

    # ---- reporting ------------------------------------------------------------------------------

    def error(self, message: str) -> None:
        """Show an error: a red notification and the messages panel (nothing was changed)."""
        self.gui.messages.content = f"**Error:** {message}"
        notify(self.client, "Not done", message, error=True)

    def info(self, message: str) -> None:
        self.gui.messages.content = message
        notify(self.client, "Done", message)

    # ---- scans ----------------------------------------------------------------------------------

    def refresh_scan_list(self, only_open: bool = False) -> None:
        """Re-read the scans' progress (every scan's, or the open one's) into the list, which shows
        the open scan (or, with none open, the first unfinished one)."""
        index = self._open_index()
        if only_open and index is not None:
            self.statuses[index] = scan_status(self.statuses[index].scan, self.app.data)
        else:
            self.statuses = list_scans(self.app.data)
            index = self._open_index()
        if index is None:
            index = next((i for i, s in enumerate(self.statuses) if not s.done), 0)
        options = [s.summary() for s in self.statuses]
        self.gui.scans.options = options
        self.gui.scans.value = options[index]

    def _open_index(self) -> int | None:
        current = self.session.scan.path if self.session else None
        for i, s in enumerate(self.statuses):
            if s.scan == current:
                return i
        return None

    def selected_scan(self) -> Path:
        return self.statuses[self.gui.scans.options.index(self.gui.scans.value)].scan

    def open(self, scan: Path) -> None:
        """Open ``scan`` (closing the one open); a refusal leaves the open one as it was."""
        with self._lock:
            session = AnnotationSession(scan, units=self.app.units, holder=self.gui.annotator.value or None)
            if self.session is not None:
                self.session.close()
            self.session = session
            self.gui.pp_file.value = f"{scan.stem}.pp"
            self.show_scan()
            self.refresh()
            self.refresh_scan_list()
            look_at_box(self.client.camera, session.scan.vertices.min(0), session.scan.vertices.max(0))
            self.gui.messages.content = f"Opened {scan}."

    def close(self) -> None:
        with self._lock:
            if self.session is not None:
                self.session.close()
                self.session = None

    def show_scan(self) -> None:
        scan = self.session.scan
        self.client.scene.remove_by_name("/landmarks")
        if not scan.is_mesh:
            colors = scan.colors if scan.colors is not None else np.array(SCAN_COLOR, np.uint8)
            self.client.scene.add_point_cloud("/scan", scan.vertices, colors, point_size=0.004)
        elif scan.colors is not None:
            self.client.scene.add_glb("/scan", colored_mesh_glb(scan.vertices, scan.faces, scan.colors))
        else:
            self.client.scene.add_mesh_simple("/scan", scan.vertices, scan.faces, color=SCAN_COLOR)

    # ---- annotation -----------------------------------------------------------------------------

    def _need_session(self) -> AnnotationSession:
        if self.session is None:
            raise GoatlabInputError("open a scan first")
        return self.session

    def click(self, origin: tuple[float, float, float], direction: tuple[float, float, float]) -> None:
        """A click in the 3D view: place the current landmark where the ray meets the scan."""
        with self._lock:
            session = self._need_session()
            if session.current is None:
                self.gui.messages.content = "All landmarks are annotated: select one to place it again."
                return
            if session.place_at_ray(np.asarray(origin), np.asarray(direction)) is None:
                self.gui.messages.content = "That click missed the scan."
                return
            self.refresh()

    def select(self, name: str) -> None:
        if self._syncing or self.session is None:
            return
        with self._lock:
            self.session.select(name)
            self.refresh()

    def action(self, what: str) -> None:
        with self._lock:
            session = self._need_session()
            {"Occluded": session.mark_occluded, "Unsure": session.toggle_unsure,
             "Undo": session.undo, "Redo": session.redo}[what]()  # fmt: skip
            self.refresh()

    def pp(self, what: str) -> None:
        with self._lock:
            session = self._need_session()
            path = session.scan.path.parent / Path(self.gui.pp_file.value or f"{session.scan.path.stem}.pp")
            if what == "Import":
                count = session.import_pp(path)
                self.refresh()
                self.info(f"Imported {count} landmarks from {path}.")
            else:
                self.info(f"Exported {session.decided} landmarks to {session.export_pp(path)}.")

    def assist(self, what: str) -> None:
        """Assisted mode: propose the landmarks not annotated yet from a fit of the model, accept them
        all, or reject the current one's (placing a landmark by hand replaces its proposal)."""
        with self._lock:
            session = self._need_session()
            if what == "Propose":
                self.info("Fitting the goat model to the landmarks placed so far and the scan ...")
                offered = session.propose(self.app.proposer())
                self.info(f"{len(offered)} landmarks proposed (blue). Accept all, place any by hand, or reject one.")
            elif what == "Accept all":
                self.info(f"Accepted {len(session.accept_proposals())} proposals.")
            elif not session.reject_proposal():
                self.info("The current landmark has no proposal.")
            self.refresh()

    # ---- display --------------------------------------------------------------------------------

    def refresh(self) -> None:
        """Show the session's state: markers, the current landmark, progress."""
        session = self.session
        scene = self.client.scene
        scene.remove_by_name("/landmarks")
        placed = [lm for lm in session.landmark_set() if lm.position is not None]
        labels = []
        if placed:
            positions = np.stack([lm.position for lm in placed])
            normals = session.scan.normals_at(positions)
        for k, lm in enumerate(placed):
            key = "selected" if lm.name == session.current else lm.status
            scene.add_icosphere(f"/landmarks/{lm.name}", radius=MARKER_RADIUS, color=STATUS_COLORS[key],
                                position=tuple(lm.position), cast_shadow=False)  # fmt: skip
            at = positions[k] + LABEL_OFFSET * normals[k]
            label = scene.add_label(f"/landmarks/{lm.name}_label", lm.name, font_screen_scale=0.85,
                                    anchor=LABEL_ANCHORS[lm.name[-2:]], position=tuple(at))  # fmt: skip
            labels.append((label, at, normals[k]))
        for name, p in session.proposals.items():
            scene.add_icosphere(f"/landmarks/proposed_{name}", radius=0.8 * MARKER_RADIUS, color=PROPOSAL_COLOR,
                                position=tuple(p), cast_shadow=False)  # fmt: skip
        self._labels = labels
        self.face_labels()
        counts = {s: sum(lm.status == s for lm in session.landmark_set()) for s in ("placed", "unsure", "occluded")}
        self.gui.status.content = (
            f"**{session.scan.path.name}** ({session.scan.path.parent})  \n{session.decided}/{session.total} done: "
            + ", ".join(f"{v} {k}" for k, v in counts.items())
        )
        self.refresh_scan_list(only_open=True)
        name = session.current
        self._syncing = True
        self.gui.landmark.options = [_option(n, session) for n in LANDMARK_NAMES]
        if name is not None:
            self.gui.landmark.value = _option(name, session)
        self._syncing = False
        if name is None:
            self.gui.current.content = "All 32 landmarks are annotated. Select one to place it again."
            return
        lm = session.get(name)
        again = f" (now {lm.status}: a click replaces it)" if lm is not None else ""
        self.gui.current.content = (
            f"### {landmark_label(name)}\n`{name}`, {landmark_region(name)}{again}  \n"
            "Click it on the scan, or mark it occluded."
        )
        self.app.pictures.request(name, self._picture_ready)
        upcoming = session.next_unplaced(name)
        if upcoming is not None:
            self.app.pictures.request(upcoming)  # drawn in the background meanwhile

    def face_labels(self) -> None:
        """Show the names of the landmarks on the side of the scan facing the camera, hiding those
        clearly turned away (a marker seen at a grazing angle keeps its name)."""
        eye = np.asarray(self.client.camera.position, dtype=np.float64)
        with self._lock:  # not while refresh() replaces the labels
            for label, at, normal in self._labels:
                to_eye = (eye - at) / max(float(np.linalg.norm(eye - at)), 1e-9)
                facing = float(np.dot(normal, to_eye)) > LABEL_FACING
                if label.visible != facing:
                    label.visible = facing

    def _picture_ready(self, name: str, image: np.ndarray) -> None:
        if self.session is not None and self.session.current == name:
            self.gui.picture.image = image


class AnnotateApp:
    """The annotate app on a server: one :class:`AnnotatorView` per connected browser."""

    def __init__(self, server: viser.ViserServer, data: Path, annotator: str, units: str | None,
                 model: Path, cache_dir: Path | None = None) -> None:  # fmt: skip
        self.data, self.annotator, self.units = data, annotator, units
        self.pictures = ReferencePictures(model, cache_dir)
        self.model_path = model
        self._proposer: Proposer | None = None
        self.views: dict[int, AnnotatorView] = {}
        server.scene.set_up_direction("+z")
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def proposer(self) -> Proposer:
        """The assisted-mode proposer (the goat model, loaded on first use)."""
        if self._proposer is None:
            self._proposer = model_proposer(GoatModel.load(self.model_path))
        return self._proposer

    def _connect(self, client: viser.ClientHandle) -> None:
        self.views[client.client_id] = AnnotatorView(self, client)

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
) -> None:
    """Annotate the scans of a dataset in the browser.

    Args:
        data: a synthetic dataset (<goat>/<frame>/scan.ply), a folder of scans, or one scan file.
        port: the port to serve on.
        host: the address to serve on; 127.0.0.1 keeps it on this machine (another prints a warning).
        annotator: the name recorded in the scans' lock files (default: the login name).
        units: the scans' units (default: guessed from their size).
        model: the goat model whose template the reference pictures show.
    """
    list_scans(data)  # a folder without scans is refused here, not in the browser
    torch.set_num_threads(1)  # assisted proposals on one core; the other draws and serves
    server = start_server(host, port, "goatlab annotate")
    AnnotateApp(server, Path(data), annotator or default_holder(), units, Path(model))
    serve_forever(server)


if __name__ == "__main__":
    import tyro

    tyro.cli(main)
