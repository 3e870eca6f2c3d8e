"""Studio: register scans, inspect and accept the fits, and learn a shape space from them, in the browser.

Pick a scan that has landmarks; "Register" runs the registration stages
(:data:`goatlab.fit.stages.REGISTRATION_STAGES`, their iterations and weights editable in the panel)
in a background thread, the goat updating on the scan as it fits (:func:`goatlab.fit.register.register_scan`),
and plots the loss of every iteration when it is done (:func:`goatlab.fit.optimise.loss_curve`).
The finished fit shows each vertex's distance to the scan as a blue-to-red heat map with its colour
bar, its metrics and measurements; "Accept" writes its fit folder to ``FITS/<goat>/<frame>`` (a fit
accepted before is kept as ``*.prev.*``), its ``fit.json`` recording the stages as edited and their
losses. "Build" learns a shape space from the accepted fits (:mod:`goatlab.fit.shape_space`; two
goats at least), plots its explained variance, and lets
sliders walk each component over +-3 standard deviations; "Save model" writes it as a new model
file (a versioned name when the file exists; never the model in use). This file only wires widgets
to those library calls.

    goatlab ui studio sample_data/synth           # then open http://127.0.0.1:8080
    goatlab ui studio scans/ --fits scans_fits/
"""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
import tyro
import viser

from goatlab.eval.metrics import nearest_distances
from goatlab.fit.batch import ScanEntry, discover_scans
from goatlab.fit.fit_dir import POSED_PLY, FitSource, find_fit_dirs
from goatlab.fit.optimise import FitParams, loss_curve
from goatlab.fit.quality import REGISTRATION_BANDS
from goatlab.fit.register import GroundTruth, Registration, Scan, register_scan
from goatlab.io.landmark_formats import read_landmark_file
from goatlab.fit.shape_space import LearnedSpace, learn_shape_space, rest_shapes_from_fits
from goatlab.fit.stages import REGISTRATION_STAGES, Stage
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import LandmarkSet
from goatlab.io.meshes import load_mesh, load_scan
from goatlab.measure.goat import measure_model_mesh
from goatlab.measure.measurements import MEASUREMENT_KEYS, Measurements
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, save_model
from goatlab.model.model_file import model_output_path
from goatlab.ui.common import SCAN_COLOR, colored_mesh_glb, guarded, look_at_box, notify, serve_forever, start_server
from goatlab.ui.overlays import color_bar, color_bar_legend, error_colors, measurement_table, padded_box

FIT_COLOR = (60, 150, 230)
LANDMARK_COLOR = (220, 20, 110)
SHAPE_COLOR = (200, 190, 172)
SCAN_POINTS = 60_000  # scan points drawn at most
POINT_SIZE = 0.004  # metres
HEAT_TOP_MM = REGISTRATION_BANDS["chamfer"].failed  # red from the chamfer at which a registration fails
SD_LIMIT = 3.0
VIEWS = ("Scan and fit", "Shape space")


class _Stopped(Exception):
    """Raised from the registration's callback when Stop was pressed."""


@dataclasses.dataclass
class _StageInputs:
    max_iters: viser.GuiNumberHandle
    weights: dict[str, viser.GuiNumberHandle]


@dataclasses.dataclass
class _Gui:
    view: viser.GuiDropdownHandle
    messages: viser.GuiMarkdownHandle
    scan: viser.GuiDropdownHandle
    scan_path: viser.GuiTextHandle
    landmarks_path: viser.GuiTextHandle
    register: viser.GuiButtonHandle
    stop: viser.GuiButtonHandle
    progress: viser.GuiProgressBarHandle
    stage_status: viser.GuiMarkdownHandle
    stages: list[_StageInputs]
    result: viser.GuiMarkdownHandle
    show_scan: viser.GuiCheckboxHandle
    heat: viser.GuiCheckboxHandle
    heat_top: viser.GuiSliderHandle
    legend: viser.GuiMarkdownHandle
    accept: viser.GuiButtonHandle
    space_tab: viser.GuiTabHandle
    space_status: viser.GuiMarkdownHandle
    component: viser.GuiSliderHandle
    sd: viser.GuiSliderHandle
    shape_measures: viser.GuiMarkdownHandle
    save_path: viser.GuiTextHandle


@dataclasses.dataclass(frozen=True)
class _Fitted:
    """A finished registration and what it was made from."""

    registration: Registration
    scan_path: Path
    entry: ScanEntry | None  # the dataset's entry of the scan, if it is one
    errors_mm: np.ndarray  # (N,) each fitted vertex's distance to the scan


class StudioApp:
    """The studio on a server (one shared state: every browser sees the same scan, fit and space).

    Attributes:
        stages: the registration stages as edited in the panel.
        scan: the scan loaded (None before one is).
        fitted: the last finished registration (None while none is).
        space: the shape space last built from the accepted fits.
    """

    def __init__(self, server: viser.ViserServer, dataset: Path, model_path: Path, fits_dir: Path,
                 stages: tuple[Stage, ...] = REGISTRATION_STAGES) -> None:  # fmt: skip
        self.server, self.model_path, self.fits_dir = server, model_path, fits_dir
        self.entries = [e for e in discover_scans(dataset) if e.landmarks is not None]
        if not self.entries:
            raise GoatlabInputError(f"{dataset}: no scan has a landmark file (<stem>.landmarks.json) beside it")
        self.model = GoatModel.load(model_path)
        self.stages = list(stages)
        self.scan: Scan | None = None
        self.fitted: _Fitted | None = None
        self.space: LearnedSpace | None = None
        self._space_mean: dict[str, float] = {}  # the learned mean's measurements, mm
        self._lock = threading.Lock()  # one registration at a time
        self._stop = False
        self._syncing = False
        self._fit_mesh: viser.MeshHandle | None = None
        self._scan_points: viser.PointCloudHandle | None = None
        safe = guarded(self.error)

        gui = server.gui
        view = gui.add_dropdown("Show", VIEWS)
        messages = gui.add_markdown("")
        tabs = gui.add_tab_group()
        fit_tab = tabs.add_tab("Register", viser.Icon.VECTOR_TRIANGLE)
        space_tab = tabs.add_tab("Shape space", viser.Icon.CHART_LINE)
        with fit_tab:
            with gui.add_folder("Scan"):
                scan = gui.add_dropdown("Scan", self._scan_options())
                with gui.add_folder("Files", expand_by_default=False):
                    scan_path = gui.add_text("Scan file", "", hint="any scan: Register fits the files named here")
                    landmarks_path = gui.add_text("Landmarks", "", hint="a .landmarks.json or MeshLab .pp file")
                    load = gui.add_button("Load", icon=viser.Icon.FOLDER_OPEN, hint="show the scan and its landmarks")
            with gui.add_folder("Registration") as registration:
                register = gui.add_button("Register", icon=viser.Icon.PLAYER_PLAY)
                stop = gui.add_button("Stop", icon=viser.Icon.PLAYER_STOP, disabled=True)
                progress = gui.add_progress_bar(0.0)
                stage_status = gui.add_markdown(self._stage_line(None, 0))
                stage_inputs = []
                with gui.add_folder("Stages", expand_by_default=False):
                    for i, stage in enumerate(self.stages):
                        with gui.add_folder(f"{i + 1}. {stage.name}", expand_by_default=False):
                            iters = gui.add_number("max iterations", stage.max_iters, min=0, step=1)
                            weights = {t: gui.add_number(t, float(w), min=0.0, step=0.01)
                                       for t, w in stage.weights.items()}  # fmt: skip
                        stage_inputs.append(_StageInputs(iters, weights))
            with gui.add_folder("Fit"):
                show_scan = gui.add_checkbox("Scan points", True, hint="hidden when a fit is done, to see its heat map")
                heat = gui.add_checkbox("Error heat map", True)
                heat_top = gui.add_slider("Red at (mm)", 2.0, 50.0, 1.0, HEAT_TOP_MM)
                gui.add_image(color_bar(), format="png")
                legend = gui.add_markdown(color_bar_legend(HEAT_TOP_MM))
                accept = gui.add_button("Accept", icon=viser.Icon.CHECK, disabled=True,
                                        hint=f"write the fit folder under {fits_dir}")  # fmt: skip
                result = gui.add_markdown("No fit yet.")
        with space_tab:
            space_status = gui.add_markdown(self._space_line())
            build = gui.add_button("Build from accepted fits", icon=viser.Icon.CHART_LINE)
            component = gui.add_slider("Component", 1, 2, 1, 1, disabled=True)
            sd = gui.add_slider("Standard deviations", -SD_LIMIT, SD_LIMIT, 0.1, 0.0, disabled=True)
            shape_measures = gui.add_markdown("")
            save_path = gui.add_text("Save as", str(fits_dir / "shape_space.npz"))
            save = gui.add_button("Save model", icon=viser.Icon.DEVICE_FLOPPY,
                                  hint="a new file; an existing one gets a versioned name beside it")  # fmt: skip
        self.gui = _Gui(view, messages, scan, scan_path, landmarks_path, register, stop, progress, stage_status,
                        stage_inputs, result, show_scan, heat, heat_top, legend, accept, space_tab, space_status,
                        component, sd, shape_measures, save_path)  # fmt: skip
        self._plot: viser.GuiUplotHandle | None = None
        self._registration_folder = registration
        self._loss_plot: viser.GuiUplotHandle | None = None

        view.on_update(safe(lambda _: self.show_view(view.value)))
        scan.on_update(safe(lambda _: self._syncing or self.select(scan.options.index(scan.value))))
        load.on_click(safe(lambda _: self.load()))
        register.on_click(safe(lambda _: self.register()))
        stop.on_click(safe(lambda _: self.stop()))
        for i, inputs in enumerate(stage_inputs):
            inputs.max_iters.on_update(safe(lambda _, i=i: self._stage_from_gui(i)))
            for box in inputs.weights.values():
                box.on_update(safe(lambda _, i=i: self._stage_from_gui(i)))
        show_scan.on_update(safe(lambda _: self._show_scan()))
        heat.on_update(safe(lambda _: self.show_fit()))
        heat_top.on_update(safe(lambda _: self.show_fit()))
        accept.on_click(safe(lambda _: self.accept()))
        build.on_click(safe(lambda _: self.build_space()))
        component.on_update(safe(lambda _: self.show_component()))
        sd.on_update(safe(lambda _: self.show_component()))
        save.on_click(safe(lambda _: self.save_space(Path(save_path.value))))

        server.scene.set_up_direction("+z")
        self.groups = {name: server.scene.add_frame(f"/{name}", show_axes=False) for name in ("fitting", "space")}
        server.on_client_connect(self._connect)
        self.select(0)

    # ---- reporting ------------------------------------------------------------------------------

    def error(self, message: str) -> None:
        """Show an error in every browser: a red notification and the messages panel (nothing was written)."""
        self.gui.messages.content = f"**Error:** {message}"
        notify(self.server, "Not done", message, error=True)

    def info(self, message: str) -> None:
        self.gui.messages.content = message
        notify(self.server, "Done", message)

    def _connect(self, client: viser.ClientHandle) -> None:
        box = self._view_box()
        if box is not None:
            look_at_box(client.camera, *box)

    def _view_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        if self.gui.view.value == VIEWS[1] and self.space is not None:
            return padded_box(self.space.model.v_template)
        return None if self.scan is None else padded_box(self.scan.points)

    def _aim(self) -> None:
        for client in self.server.get_clients().values():
            self._connect(client)

    # ---- scans ----------------------------------------------------------------------------------

    def _accepted(self) -> list[Path]:
        """The fit folders under the fits folder."""
        try:
            return find_fit_dirs([self.fits_dir])
        except GoatlabInputError:  # no folder yet, or no fit in it
            return []

    def _scan_options(self) -> list[str]:
        done = set(self._accepted())
        return [f"{e.job_id}{' (accepted)' if self.fits_dir / e.job_id in done else ''}" for e in self.entries]

    def select(self, index: int) -> None:
        """Put the dataset's scan ``index`` and its landmarks in the file fields and load them."""
        if self.running:
            raise GoatlabInputError("a registration is running: wait for it or press Stop")
        entry = self.entries[index]
        self.gui.scan_path.value = str(entry.scan)
        self.gui.landmarks_path.value = str(entry.landmarks)
        self.load()

    def load(self) -> None:
        """Load and show the scan file and landmarks of the file fields (a bad file changes nothing)."""
        if self.running:
            raise GoatlabInputError("a registration is running: wait for it or press Stop")
        self._load()

    def _load(self) -> tuple[Scan, LandmarkSet]:
        path = Path(self.gui.scan_path.value)
        scan = Scan.from_geometry(load_scan(path), str(path))
        landmark_set = read_landmark_file(self.gui.landmarks_path.value)
        landmarks = landmark_set.in_units("m").placed_positions()
        self.scan, self.fitted = scan, None
        scene = self.server.scene
        pick = np.random.default_rng(0).permutation(len(scan.points))[:SCAN_POINTS]
        self.gui.show_scan.value = True
        self._scan_points = scene.add_point_cloud("/fitting/scan", scan.points[pick].astype(np.float32), SCAN_COLOR,
                                                  point_size=POINT_SIZE, point_shape="circle")  # fmt: skip
        if landmarks:
            scene.add_point_cloud("/fitting/landmarks", np.stack(list(landmarks.values())).astype(np.float32),
                                  LANDMARK_COLOR, point_size=0.015, point_shape="circle")  # fmt: skip
        scene.remove_by_name("/fitting/goat")
        self._fit_mesh = None
        self.gui.accept.disabled = True
        self.gui.result.content = f"Loaded {path} ({len(scan.points)} points, {len(landmarks)} landmarks placed)."
        self.show_view(VIEWS[0])
        return scan, landmark_set

    # ---- registration ---------------------------------------------------------------------------

    def _stage_from_gui(self, i: int) -> None:
        inputs = self.gui.stages[i]
        weights = {t: float(box.value) for t, box in inputs.weights.items()}
        self.stages[i] = dataclasses.replace(self.stages[i], max_iters=int(inputs.max_iters.value), weights=weights)

    def set_stage(self, i: int, *, max_iters: int | None = None, **weights: float) -> None:
        """Change stage ``i`` as its panel inputs would (``max_iters``, weights by term name)."""
        inputs = self.gui.stages[i]
        if max_iters is not None:
            inputs.max_iters.value = max_iters
        for term, w in weights.items():
            inputs.weights[term].value = w

    def _stage_line(self, current: str | None, iteration: int) -> str:
        names = [s.name for s in self.stages]
        at = names.index(current) if current in names else -1
        parts = []
        for k, stage in enumerate(self.stages):
            if k < at:
                parts.append(f"~~{stage.name}~~")
            elif k == at:
                parts.append(f"**{stage.name}** {iteration}/{stage.max_iters}")
            else:
                parts.append(stage.name)
        return "Stages: " + " → ".join(parts)

    def register(self) -> threading.Thread:
        """Load the file fields' scan and landmarks and register them in a background thread (returned)."""
        if not self._lock.acquire(blocking=False):
            raise GoatlabInputError("a registration is running: wait for it or press Stop")
        self._stop = False
        self.gui.register.disabled, self.gui.stop.disabled, self.gui.accept.disabled = True, False, True
        self.gui.messages.content = "Registering..."
        thread = threading.Thread(target=self._register, args=(list(self.stages), self.fitted), name="studio-register",
                                  daemon=True)  # fmt: skip
        thread.start()
        return thread

    @property
    def running(self) -> bool:
        """Whether a registration is running."""
        return self._lock.locked()

    def stop(self) -> None:
        """Stop the running registration at its next update (nothing is kept of it)."""
        self._stop = True

    def _register(self, stages: list[Stage], previous: _Fitted | None) -> None:
        try:
            guarded(self.error)(self._run_registration)(stages, previous)
        finally:
            self.gui.register.disabled, self.gui.stop.disabled = False, True
            self._lock.release()

    def _run_registration(self, stages: list[Stage], previous: _Fitted | None) -> None:
        scan, landmarks = self._load()
        scan_path = Path(scan.source)
        total = max(sum(s.max_iters for s in stages), 1)
        starts = dict(zip([s.name for s in stages], np.cumsum([0] + [s.max_iters for s in stages[:-1]])))

        def progress(stage: str, iteration: int, params: FitParams) -> None:
            if self._stop:
                raise _Stopped
            with torch.no_grad():
                vertices = params.forward(self.model).vertices[0].numpy().astype(np.float32)
            self._show_live(vertices)
            self.gui.stage_status.content = self._stage_line(stage, iteration)
            self.gui.progress.value = 100.0 * min((starts[stage] + iteration) / total, 1.0)

        try:
            reg = register_scan(scan, landmarks, self.model, stages, callback=progress,
                                ground_truth=GroundTruth.from_dir(scan_path.parent / "gt"))  # fmt: skip
        except _Stopped:
            self._restore(previous, scan_path)
            return
        errors = 1000.0 * nearest_distances(reg.posed_vertices, scan.surface)
        entry = next((e for e in self.entries if e.scan.resolve() == scan_path.resolve()), None)
        self.fitted = _Fitted(reg, scan_path, entry, errors)
        self.gui.progress.value = 100.0
        self.gui.show_scan.value = False  # the heat map shows
        self.gui.stage_status.content = self._stage_line(None, 0) + f" (done in {reg.timings_s['total']:.1f} s)"
        self.show_fit()
        self._show_loss(reg)
        m, q = reg.metrics, reg.quality
        reasons = "; ".join(q["reasons"])
        truth = f", against the truth {m['gt_chamfer']:.2f} mm" if "gt_chamfer" in m else ""
        self.gui.result.content = (
            f"**Quality: {q['flag']}**" + (f" ({reasons})" if reasons else "") + "  \n"
            f"chamfer {m['chamfer']:.2f} mm (scan to fit {m['scan_to_mesh']:.2f}, fit to scan "
            f"{m['mesh_to_scan']:.2f}), landmarks {m['landmark_rms']:.1f} mm RMS{truth}  \n"
            f"vertex error: median {np.median(errors):.1f} mm, 95 % under {np.percentile(errors, 95):.1f} mm\n\n"
            + measurement_table({"rest pose": reg.measurements.as_dict()})
        )
        self.gui.accept.disabled = False
        self.gui.messages.content = "Registered: look at the heat map, then Accept (or change the stages and retry)."

    def _restore(self, previous: _Fitted | None, scan_path: Path) -> None:
        """After Stop: the last finished fit of this scan again, else the fit accepted for it, else none."""
        self._fit_mesh = None
        self.server.scene.remove_by_name("/fitting/goat")
        if previous is not None and previous.scan_path.resolve() == scan_path.resolve():
            self.fitted = previous
            self.show_fit()
            self.gui.show_scan.value = False
            self.gui.accept.disabled = False
            self.gui.messages.content = "Stopped: back to the last finished fit (nothing kept of the stopped one)."
            return
        entry = next((e for e in self.entries if e.scan.resolve() == scan_path.resolve()), None)
        posed = self.fits_dir / (entry.job_id if entry is not None else scan_path.stem) / POSED_PLY
        if posed.is_file():
            mesh = load_mesh(posed, "m")
            self.server.scene.add_mesh_simple("/fitting/goat", np.asarray(mesh.vertices, np.float32), mesh.faces,
                                              color=FIT_COLOR, opacity=0.8)  # fmt: skip
            self.gui.messages.content = f"Stopped: showing the fit accepted before ({posed}); nothing kept of the stopped one."
            return
        self.gui.messages.content = "Stopped: nothing kept of that registration (no fit of this scan was accepted)."

    def _show_loss(self, reg: Registration) -> None:
        """Plot the loss of every iteration of a finished registration (log scale), under the stages' line."""
        x, loss, starts = loss_curve(reg.stages)
        if self._loss_plot is not None:
            self._loss_plot.remove()
            self._loss_plot = None
        if len(x) < 2:
            return
        where = ", ".join(f"{name} {first}" for name, first in starts.items())
        with self._registration_folder:
            self._loss_plot = self.server.gui.add_uplot(
                (x, loss),
                ({"label": "iteration"}, {"label": "loss", "stroke": "#3060c0", "width": 1.5}),
                title=f"loss per iteration; stages start at {where}", aspect=1.6,
                order=self.gui.stage_status.order + 0.5,
                scales={"x": {"time": False}, "y": {"distr": 3}},
            )  # fmt: skip

    def _show_live(self, vertices: np.ndarray) -> None:
        """The goat as the registration has it now (one mesh, its vertices replaced)."""
        if self._fit_mesh is None:
            self._fit_mesh = self.server.scene.add_mesh_simple("/fitting/goat", vertices, self.model.data.f,
                                                               color=FIT_COLOR, opacity=0.8)  # fmt: skip
        else:
            self._fit_mesh.vertices = vertices

    def _show_scan(self) -> None:
        if self._scan_points is not None:
            self._scan_points.visible = self.gui.show_scan.value

    def show_fit(self) -> None:
        """The finished fit: the error heat map (or plain), and the colour bar's legend."""
        top = float(self.gui.heat_top.value)
        self.gui.legend.content = color_bar_legend(top)
        if self.fitted is None:
            return
        v, f = self.fitted.registration.posed_vertices, self.fitted.registration.faces
        self._fit_mesh = None
        scene = self.server.scene
        if self.gui.heat.value:
            scene.add_glb("/fitting/goat", colored_mesh_glb(v, f, error_colors(self.fitted.errors_mm, top)))
        else:
            self._fit_mesh = scene.add_mesh_simple("/fitting/goat", v.astype(np.float32), f, color=FIT_COLOR)

    def accept(self) -> Path:
        """Write the finished fit's folder under the fits folder (an earlier one kept as ``*.prev.*``)."""
        fitted = self.fitted
        if fitted is None:
            raise GoatlabInputError("no finished registration to accept")
        e = fitted.entry
        out = self.fits_dir / (e.job_id if e is not None else fitted.scan_path.stem)
        replaced = (out / "fit.json").exists()
        fitted.registration.write(out, FitSource(str(fitted.scan_path), e.goat_id if e else None,
                                                 e.frame_id if e else None))  # fmt: skip
        self.gui.accept.disabled = True
        index = self.gui.scan.options.index(self.gui.scan.value)
        self._syncing = True
        self.gui.scan.options = self._scan_options()
        self.gui.scan.value = self.gui.scan.options[index]
        self._syncing = False
        self.gui.space_status.content = self._space_line()
        kept = " (the fit accepted before is kept as fit.prev.json, posed.prev.ply, rest.prev.ply)" if replaced else ""
        self.info(f"Accepted: wrote {out}{kept}")
        return out

    # ---- shape space ----------------------------------------------------------------------------

    def _space_line(self) -> str:
        return f"{len(self._accepted())} accepted fits in {self.fits_dir}."

    def build_space(self) -> LearnedSpace:
        """Learn the shape space of the accepted fits (two goats at least) and show it."""
        accepted = self._accepted()
        if not accepted:
            raise GoatlabInputError(f"no accepted fits in {self.fits_dir} yet: accept fits of two goats at least")
        rest, goat_ids, dirs = rest_shapes_from_fits(accepted, self.model.data)
        space = learn_shape_space(rest, goat_ids, self.model.data)
        self.space = space
        self._space_mean = measure_model_mesh(space.model, space.model.v_template).as_dict()
        k = space.num_components
        var = 100.0 * space.explained_variance
        x = np.arange(1, k + 1, dtype=np.float64)
        if self._plot is not None:
            self._plot.remove()
        with self.gui.space_tab:
            self._plot = self.server.gui.add_uplot(
                (x, var, np.cumsum(var)),
                ({"label": "component"},
                 {"label": "explained %", "stroke": "#3060c0", "width": 2, "points": {"show": True, "size": 7}},
                 {"label": "cumulative %", "stroke": "#c04030", "width": 2, "dash": (5.0, 4.0)}),
                title="explained variance", aspect=1.6, order=self.gui.space_status.order + 0.5,
                scales={"x": {"time": False, "range": (0.5, k + 0.5)}, "y": {"range": (0.0, 110.0)}},
            )  # fmt: skip
        self.gui.component.max = max(k, 2)
        self.gui.component.disabled = k < 2
        self.gui.sd.disabled = False
        self.gui.component.value, self.gui.sd.value = 1, 0.0
        self.gui.space_status.content = (
            f"{len(space.goat_ids)} goats ({len(dirs)} fits): **{k} component{'s' * (k != 1)}**, "
            f"the first explains {var[0]:.1f} %"
        )
        self.show_view(VIEWS[1])
        self.show_component()
        return space

    def shape(self, component: int, sd: float) -> np.ndarray:
        """(N, 3) metres: the learned mean moved ``sd`` standard deviations along ``component`` (from 1;
        the space must be built)."""
        d = self.space.model
        return d.v_template + d.shapedirs[:, :, component - 1] * sd

    def show_component(self) -> None:
        """The goat of the component and standard deviations the sliders say, and its measurements."""
        if self.space is None:
            return
        k = min(int(self.gui.component.value), self.space.num_components)
        sd = float(self.gui.sd.value)
        v = self.shape(k, sd)
        self.server.scene.add_mesh_simple("/space/goat", v.astype(np.float32), self.space.model.f, color=SHAPE_COLOR)
        here = measure_model_mesh(self.space.model, v).as_dict()
        self.gui.shape_measures.content = measurement_table({"mean": self._space_mean,
                                                             f"{sd:+.1f} SD, comp. {k}": here})  # fmt: skip

    def save_space(self, path: Path) -> Path:
        """Save the shape space as a model file at ``path`` (a versioned name beside it if it exists)."""
        if self.space is None:
            raise GoatlabInputError("build the shape space first")
        target = model_output_path(path, self.model_path, versioned=True)
        save_model(self.space.model, target)
        self.info(f"Saved the shape space ({self.space.num_components} components) to {target}")
        return target

    # ---- display --------------------------------------------------------------------------------

    def show_view(self, which: str) -> None:
        """Show the scan and its fit, or the shape space's goat."""
        if self.gui.view.value != which:
            self.gui.view.value = which  # calls back here
            return
        self.groups["fitting"].visible = which == VIEWS[0]
        self.groups["space"].visible = which == VIEWS[1]
        self._aim()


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
    discover_scans(data)  # a folder without scans is refused here, not in the browser
    server = start_server(host, port, "goatlab studio")
    try:
        StudioApp(server, data, Path(model), fits_dir)
    except GoatlabInputError:
        server.stop()
        raise
    serve_forever(server)


if __name__ == "__main__":
    tyro.cli(main)
