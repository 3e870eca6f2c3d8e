"""Studio: register scans, inspect and accept the fits, and learn a shape space from them, in the browser.

Pick a scan that has landmarks; "Register" runs the registration stages
(:data:`goatlab.fit.stages.REGISTRATION_STAGES`, their iterations and weights editable in the panel)
in a background thread, the goat updating on the scan as it fits (:func:`goatlab.fit.register.register_scan`),
and plots the loss of every iteration when it is done (:func:`goatlab.fit.optimise.loss_curve`).
The finished fit shows each vertex's distance to the scan as a blue-to-red heat map with its colour
bar, its metrics and measurements. The figures go with the fit shown: "Stop" (the stages' line then
says where it stopped) and loading the scan again bring back its last finished fit, else the fit
accepted for it, each with its quality lines and measurement table. "Accept" writes its fit folder to ``FITS/<goat>/<frame>`` (a fit
accepted before is kept as ``*.prev.*``), its ``fit.json`` recording the stages as edited and their
losses. "Build" learns a shape space from the accepted fits (:mod:`goatlab.fit.shape_space`; two
goats at least), plots its explained variance, and lets
sliders walk each component over +-3 standard deviations; "Save model" writes it as a new model
file (a versioned name when the file exists; never the model in use). The app only wires widgets
to those library calls: this module holds the app's shared state (:class:`StudioApp`) and its command
line (:func:`main`); ``studio_panel`` the widgets, ``studio_register`` the registration thread,
``studio_fit`` the scan and fit drawn, ``studio_space`` the shape space.

    goatlab ui studio sample_data/synth           # then open http://127.0.0.1:8080
    goatlab ui studio scans/ --fits scans_fits/
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
import tyro
import viser

from goatlab.fit.batch import ScanEntry, discover_scans
from goatlab.fit.fit_dir import POSED_PLY, FitSource, find_fit_dirs, read_fit_dir
from goatlab.fit.register import Scan
from goatlab.fit.shape_space import LearnedSpace
from goatlab.fit.stages import REGISTRATION_STAGES, Stage
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmark_formats import read_landmark_file
from goatlab.io.landmarks import LandmarkSet
from goatlab.io.meshes import load_mesh, load_scan
from goatlab.io.paths import check_output_folder
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, load_model
from goatlab.ui.common import guarded, report, serve_forever, start_server
from goatlab.ui.studio_fit import VIEWS, FitDrawing, fit_report
from goatlab.ui.studio_panel import StudioPanel
from goatlab.ui.studio_register import Fitted, Registering
from goatlab.ui.studio_space import ShapeSpaceView


def annotated_scans(dataset: Path) -> list[ScanEntry]:
    """The dataset's scans that have landmarks (what the studio can register).

    Raises:
        GoatlabInputError: naming ``dataset``: not a folder of scans, or no scan with landmarks.
    """
    entries = [e for e in discover_scans(dataset) if e.landmarks is not None]
    if not entries:
        raise GoatlabInputError(f"{dataset}: no scan has a landmark file (<stem>.landmarks.json) beside it")
    return entries


class StudioApp:
    """The studio on a server (one shared state: every browser sees the same scan, fit and space):
    the dataset's scans and the accepted fits, wired to its parts (:class:`StudioPanel`,
    :class:`Registering`, :class:`FitDrawing`, :class:`ShapeSpaceView`).

    Attributes:
        stages: the registration stages as edited in the panel.
        scan: the scan loaded (None before one is).
        fitted: the finished registration shown (None while none is).
        finished: the last finished registration of each scan (by its resolved path): shown again
            when the scan is loaded again or a registration of it is stopped.
        space: the shape space last built from the accepted fits.
    """

    def __init__(self, server: viser.ViserServer, dataset: Path, model_path: Path, fits_dir: Path,
                 stages: tuple[Stage, ...] = REGISTRATION_STAGES) -> None:  # fmt: skip
        self.server, self.model_path, self.fits_dir = server, model_path, fits_dir
        self.entries = annotated_scans(dataset)
        self.model = GoatModel.load(model_path)
        self.stages = list(stages)
        self.scan: Scan | None = None
        self.fitted: Fitted | None = None
        self.finished: dict[Path, Fitted] = {}
        self.space: LearnedSpace | None = None
        self.syncing = False  # the app sets a widget: its callback does nothing
        self.safe = guarded(self.error)
        self.registering = Registering(self)
        self.drawing = FitDrawing(self)
        self.space_view = ShapeSpaceView(self)
        self.gui = StudioPanel(self)
        server.on_client_connect(self.drawing.aim_client)
        self.select(0)

    # ---- reporting ------------------------------------------------------------------------------

    def error(self, message: str) -> None:
        """Show an error in every browser: a red notification and the messages panel (nothing was written)."""
        report(self.server, self.gui.messages, message, error=True)

    def info(self, message: str) -> None:
        report(self.server, self.gui.messages, message)

    # ---- scans and accepted fits ----------------------------------------------------------------

    def accepted(self) -> list[Path]:
        """The fit folders under the fits folder."""
        try:
            return find_fit_dirs([self.fits_dir])
        except GoatlabInputError:  # no folder yet, or no fit in it
            return []

    def scan_options(self) -> list[str]:
        done = set(self.accepted())
        return [f"{e.job_id}{' (accepted)' if self.fits_dir / e.job_id in done else ''}" for e in self.entries]

    def entry_of(self, scan_path: Path) -> ScanEntry | None:
        """The dataset's entry of a scan file (None for a scan from elsewhere)."""
        return next((e for e in self.entries if e.scan.resolve() == scan_path.resolve()), None)

    def fit_dir(self, entry: ScanEntry | None, scan_path: Path) -> Path:
        """Where a scan's accepted fit goes: ``FITS/<goat>/<frame>`` (a scan from elsewhere: its stem)."""
        return self.fits_dir / (entry.job_id if entry is not None else scan_path.stem)

    def select(self, index: int) -> None:
        """Put the dataset's scan ``index`` and its landmarks in the file fields and load them."""
        if self.running:
            raise GoatlabInputError("a registration is running: wait for it or press Stop")
        entry = self.entries[index]
        self.gui.scan_path.value = str(entry.scan)
        self.gui.landmarks_path.value = str(entry.landmarks)
        self.load()

    def load(self) -> None:
        """Load and show the scan file and landmarks of the file fields (a bad file changes nothing),
        with the fit the scan has (:meth:`show_known`)."""
        if self.running:
            raise GoatlabInputError("a registration is running: wait for it or press Stop")
        scan, _ = self.load_files()
        self.show_known(Path(scan.source))

    def load_files(self) -> tuple[Scan, LandmarkSet]:
        """Read the file fields' scan and landmarks and show them (no goat, Accept off)."""
        path = Path(self.gui.scan_path.value)
        scan = Scan.from_geometry(load_scan(path), str(path))
        landmark_set = read_landmark_file(self.gui.landmarks_path.value)
        landmarks = landmark_set.in_units("m").placed_positions()
        self.scan, self.fitted = scan, None
        self.drawing.show_loaded(scan, landmarks)
        self.gui.accept.disabled = True
        self.gui.result.content = f"Loaded {path} ({len(scan.points)} points, {len(landmarks)} landmarks placed)."
        self.drawing.show_view(VIEWS[0])
        return scan, landmark_set

    def show_finished(self, fitted: Fitted) -> None:
        """Show a finished registration: its heat map (the scan's points hidden), its quality lines
        and measurement table; Accept on."""
        self.fitted = self.finished[fitted.scan_path.resolve()] = fitted
        reg = fitted.registration
        with self.server.atomic():
            self.gui.show_scan.value = False  # the heat map shows
            self.drawing.show_fit()
            self.gui.result.content = fit_report(reg.metrics, reg.quality, reg.measurements, fitted.errors_mm)
            self.gui.accept.disabled = False

    def show_known(self, scan_path: Path) -> str | None:
        """Show the fit the scan has: its last finished registration (:attr:`finished`), else the fit
        accepted for it (its posed mesh, quality lines and measurements read from its folder), else no
        goat. Returns which: "finished", "accepted" or None."""
        fitted = self.finished.get(scan_path.resolve())
        if fitted is not None:
            self.show_finished(fitted)
            return "finished"
        self.fitted = None
        self.gui.accept.disabled = True
        folder = self.fit_dir(self.entry_of(scan_path), scan_path)
        if not (folder / POSED_PLY).is_file():
            self.drawing.clear_goat()
            return None
        mesh = load_mesh(folder / POSED_PLY, "m")
        try:
            fit = read_fit_dir(folder)
            figures = fit_report(fit.metrics, fit.quality, fit.measurements)
        except GoatlabInputError as e:  # the mesh without its fit.json: shown, its figures unknown
            figures = f"its figures are unknown: {e}"
        with self.server.atomic():
            self.drawing.show_accepted(mesh.vertices, mesh.faces)
            self.gui.result.content = f"**Accepted** ({folder})  \n{figures}"
        return "accepted"

    def accept(self) -> Path:
        """Write the finished fit's folder under the fits folder (an earlier one kept as ``*.prev.*``)."""
        fitted = self.fitted
        if fitted is None:
            raise GoatlabInputError("no finished registration to accept")
        e = fitted.entry
        out = self.fit_dir(e, fitted.scan_path)
        replaced = (out / "fit.json").exists()
        fitted.registration.write(out, FitSource(str(fitted.scan_path), e.goat_id if e else None,
                                                 e.frame_id if e else None))  # fmt: skip
        self.gui.accept.disabled = True
        index = self.gui.scan.options.index(self.gui.scan.value)
        self.syncing = True
        self.gui.scan.options = self.scan_options()
        self.gui.scan.value = self.gui.scan.options[index]
        self.syncing = False
        self.gui.space_status.content = self.space_view.status_line()
        kept = " (the fit accepted before is kept as fit.prev.json, posed.prev.ply, rest.prev.ply)" if replaced else ""
        self.info(f"Accepted: wrote {out}{kept}")
        return out

    # ---- what the panel's buttons do, by name (scripts and tests) -------------------------------

    def set_stage(self, i: int, *, max_iters: int | None = None, **weights: float) -> None:
        """Change stage ``i`` as its panel inputs would (:meth:`Registering.set_stage`)."""
        self.registering.set_stage(i, max_iters=max_iters, **weights)

    def register(self) -> threading.Thread:
        """Register the file fields' scan in a background thread (:meth:`Registering.register`)."""
        return self.registering.register()

    @property
    def running(self) -> bool:
        """Whether a registration is running."""
        return self.registering.running

    def stop(self) -> None:
        """Stop the running registration at its next update."""
        self.registering.stop()

    def show_fit(self) -> None:
        self.drawing.show_fit()

    def show_view(self, which: str) -> None:
        self.drawing.show_view(which)

    def build_space(self) -> LearnedSpace:
        """Learn the shape space of the accepted fits and show it (:meth:`ShapeSpaceView.build`)."""
        return self.space_view.build()

    def shape(self, component: int, sd: float) -> np.ndarray:
        """(N, 3) metres: the learned mean moved ``sd`` standard deviations along ``component`` (from 1)."""
        return self.space_view.shape(component, sd)

    def show_component(self) -> None:
        self.space_view.show_component()

    def save_space(self, path: Path) -> Path:
        """Save the shape space as a new model file (:meth:`ShapeSpaceView.save`)."""
        return self.space_view.save(path)


def main(
    dataset: Annotated[Path, tyro.conf.arg(metavar="DATASET")],
    /,
    model: Path = DEFAULT_MODEL_PATH,
    fits: Annotated[Path | None, tyro.conf.arg(metavar="DIR")] = None,
    port: int = 8080,
    host: str = "127.0.0.1",
) -> None:
    """Register scans, accept fits and learn a shape space in the browser.

    Args:
        dataset: a synthetic dataset (index.json, <goat>/<frame>/scan.ply) or a folder of scans, each with
            <stem>.landmarks.json beside it.
        model: the goat model to fit (never overwritten).
        fits: where accepted fits go, <goat>/<frame> below it (default: a "fits" folder beside the dataset).
        port: the port to serve on.
        host: the address to serve on; 127.0.0.1 keeps it on this machine (another prints a warning).
    """
    torch.set_num_threads(1)  # the registration on one core; the other draws and serves
    data = Path(dataset)
    fits_dir = Path(fits) if fits is not None else data.resolve().parent / "fits"
    # Every path the app would trip over is refused here, in one line, before serving.
    annotated_scans(data)  # not a folder, no scans, none with landmarks
    load_model(model)  # not a model file
    check_output_folder(fits_dir)  # a file, or a folder that cannot be made or written
    server = start_server(host, port, "goatlab studio")
    try:
        StudioApp(server, data, Path(model), fits_dir)
    except GoatlabInputError:
        server.stop()
        raise
    serve_forever(server)


if __name__ == "__main__":
    tyro.cli(main)
