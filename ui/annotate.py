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
(``goatlab.annotate.AnnotationSession``: the app only wires widgets to it).

    goatlab ui annotate sample_data/synth          # then open http://127.0.0.1:8080

Each browser tab is its own annotator, with its own scan. A tab opened while the server's annotator
is annotating in another (``--own-sets``), or on a dataset others have worked on, first asks who is
annotating, offering the names known, and goes on with that annotator's scan and undo history; a
single annotator's tab opens at once.

This module is the app on its server (:class:`AnnotateApp`, one :class:`AnnotatorView` per tab) and
its command line (:func:`main`); a tab's parts, one job each: ``annotate_view`` (the tab and its
session), ``annotate_panel`` (the widgets and their texts, the reference pictures),
``annotate_camera`` (aiming the camera), ``annotate_scene`` (the scan, the markers and their names),
``annotate_scans`` (who is annotating, which scan is open), ``annotate_edits`` (clicks, drags,
hotkeys, proposals, files and review).
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Literal

import torch
import viser

from goatlab.annotate.dataset import list_scans
from goatlab.annotate.display import DISPLAY_FACES, DisplayMesh, display_mesh
from goatlab.annotate.lock import default_holder
from goatlab.annotate.scan import Scan, load_scan
from goatlab.annotate.session import Proposer
from goatlab.fit.assist import model_proposer
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, load_model
from goatlab.ui.annotate_panel import ReferencePictures
from goatlab.ui.annotate_view import AnnotatorView
from goatlab.ui.common import check_port, guarded, serve_forever, start_server
from goatlab.ui.hotkeys import Hotkey, load_hotkeys


FILL_LIGHT = 2.2  # the hemisphere light's intensity: the scan about as bright as under viser's environment map
DISPLAY_CACHE = 4  # scans whose drawn copy the app keeps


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
    load_model(model)  # not a model file (the reference pictures and proposals come from it)
    torch.set_num_threads(1)  # assisted proposals on one core; the other draws and serves
    server = start_server(host, port, "goatlab annotate")
    AnnotateApp(server, Path(data), holder, units, Path(model), hotkeys=keys, own_sets=own_sets,
                full_resolution=full_resolution)
    serve_forever(server)


if __name__ == "__main__":
    import tyro

    tyro.cli(main)
