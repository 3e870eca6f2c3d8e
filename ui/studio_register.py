"""The studio's registration: the stages as edited in the panel, run in a background thread
(:func:`goatlab.fit.register.register_scan`) with the goat drawn as it fits, stopped on request,
and the finished fit's quality, metrics, measurements and loss plot."""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
import viser

from goatlab.eval.metrics import nearest_distances
from goatlab.fit.batch import ScanEntry
from goatlab.fit.fit_dir import POSED_PLY
from goatlab.fit.optimise import FitParams, loss_curve
from goatlab.fit.register import GroundTruth, Registration, register_scan
from goatlab.fit.stages import Stage
from goatlab.io.errors import GoatlabInputError
from goatlab.io.meshes import load_mesh
from goatlab.ui.common import guarded
from goatlab.ui.overlays import measurement_table

if TYPE_CHECKING:
    from goatlab.ui.studio import StudioApp


class _Stopped(Exception):
    """Raised from the registration's callback when Stop was pressed."""


@dataclasses.dataclass(frozen=True)
class Fitted:
    """A finished registration and what it was made from."""

    registration: Registration
    scan_path: Path
    entry: ScanEntry | None  # the dataset's entry of the scan, if it is one
    errors_mm: np.ndarray  # (N,) each fitted vertex's distance to the scan


class Registering:
    """One registration at a time, of the scan and landmarks in the panel's file fields, with the
    app's stages (:attr:`StudioApp.stages`)."""

    def __init__(self, app: StudioApp) -> None:
        self.app = app
        self._lock = threading.Lock()  # one registration at a time
        self._stop = False
        self._loss_plot: viser.GuiUplotHandle | None = None

    # ---- the stages -----------------------------------------------------------------------------

    def stage_from_gui(self, i: int) -> None:
        app = self.app
        inputs = app.gui.stages[i]
        weights = {t: float(box.value) for t, box in inputs.weights.items()}
        app.stages[i] = dataclasses.replace(app.stages[i], max_iters=int(inputs.max_iters.value), weights=weights)

    def set_stage(self, i: int, *, max_iters: int | None = None, **weights: float) -> None:
        """Change stage ``i`` as its panel inputs would (``max_iters``, weights by term name)."""
        inputs = self.app.gui.stages[i]
        if max_iters is not None:
            inputs.max_iters.value = max_iters
        for term, w in weights.items():
            inputs.weights[term].value = w

    def stage_line(self, current: str | None, iteration: int) -> str:
        stages = self.app.stages
        names = [s.name for s in stages]
        at = names.index(current) if current in names else -1
        parts = []
        for k, stage in enumerate(stages):
            if k < at:
                parts.append(f"~~{stage.name}~~")
            elif k == at:
                parts.append(f"**{stage.name}** {iteration}/{stage.max_iters}")
            else:
                parts.append(stage.name)
        return "Stages: " + " → ".join(parts)

    # ---- running --------------------------------------------------------------------------------

    def register(self) -> threading.Thread:
        """Load the file fields' scan and landmarks and register them in a background thread (returned)."""
        app = self.app
        if not self._lock.acquire(blocking=False):
            raise GoatlabInputError("a registration is running: wait for it or press Stop")
        self._stop = False
        app.gui.register.disabled, app.gui.stop.disabled, app.gui.accept.disabled = True, False, True
        app.gui.messages.content = "Registering..."
        thread = threading.Thread(target=self._register, args=(list(app.stages), app.fitted), name="studio-register",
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

    def _register(self, stages: list[Stage], previous: Fitted | None) -> None:
        try:
            guarded(self.app.error)(self._run)(stages, previous)
        finally:
            self.app.gui.register.disabled, self.app.gui.stop.disabled = False, True
            self._lock.release()

    def _run(self, stages: list[Stage], previous: Fitted | None) -> None:
        app = self.app
        gui = app.gui
        scan, landmarks = app.load_files()
        scan_path = Path(scan.source)
        total = max(sum(s.max_iters for s in stages), 1)
        starts = dict(zip([s.name for s in stages], np.cumsum([0] + [s.max_iters for s in stages[:-1]])))

        def progress(stage: str, iteration: int, params: FitParams) -> None:
            if self._stop:
                raise _Stopped
            with torch.no_grad():
                vertices = params.forward(app.model).vertices[0].numpy().astype(np.float32)
            app.drawing.show_live(vertices)
            gui.stage_status.content = self.stage_line(stage, iteration)
            gui.progress.value = 100.0 * min((starts[stage] + iteration) / total, 1.0)

        try:
            reg = register_scan(scan, landmarks, app.model, stages, callback=progress,
                                ground_truth=GroundTruth.from_dir(scan_path.parent / "gt"))  # fmt: skip
        except _Stopped:
            self._restore(previous, scan_path)
            return
        errors = 1000.0 * nearest_distances(reg.posed_vertices, scan.surface)
        app.fitted = Fitted(reg, scan_path, app.entry_of(scan_path), errors)
        with app.server.atomic():  # the scan's points hidden and the heat map drawn in one message
            gui.progress.value = 100.0
            gui.show_scan.value = False  # the heat map shows
            gui.stage_status.content = self.stage_line(None, 0) + f" (done in {reg.timings_s['total']:.1f} s)"
            app.drawing.show_fit()
        self._show_loss(reg)
        m, q = reg.metrics, reg.quality
        reasons = "; ".join(q["reasons"])
        truth = f", against the truth {m['gt_chamfer']:.2f} mm" if "gt_chamfer" in m else ""
        gui.result.content = (
            f"**Quality: {q['flag']}**" + (f" ({reasons})" if reasons else "") + "  \n"
            f"chamfer {m['chamfer']:.2f} mm (scan to fit {m['scan_to_mesh']:.2f}, fit to scan "
            f"{m['mesh_to_scan']:.2f}), landmarks {m['landmark_rms']:.1f} mm RMS{truth}  \n"
            f"vertex error: median {np.median(errors):.1f} mm, 95 % under {np.percentile(errors, 95):.1f} mm\n\n"
            + measurement_table({"rest pose": reg.measurements.as_dict()})
        )
        gui.accept.disabled = False
        gui.messages.content = "Registered: look at the heat map, then Accept (or change the stages and retry)."

    def _restore(self, previous: Fitted | None, scan_path: Path) -> None:
        """After Stop: the last finished fit of this scan again, else the fit accepted for it, else none."""
        app = self.app
        if previous is not None and previous.scan_path.resolve() == scan_path.resolve():
            with app.server.atomic():  # the half-fitted goat replaced by the finished fit in one message
                app.drawing.clear_goat()
                app.fitted = previous
                app.drawing.show_fit()
                app.gui.show_scan.value = False
            app.gui.accept.disabled = False
            app.gui.messages.content = "Stopped: back to the last finished fit (nothing kept of the stopped one)."
            return
        app.drawing.clear_goat()
        posed = app.fit_dir(app.entry_of(scan_path), scan_path) / POSED_PLY
        if posed.is_file():
            mesh = load_mesh(posed, "m")
            app.drawing.show_accepted(mesh.vertices, mesh.faces)
            app.gui.messages.content = f"Stopped: showing the fit accepted before ({posed}); nothing kept of the stopped one."
            return
        app.gui.messages.content = "Stopped: nothing kept of that registration (no fit of this scan was accepted)."

    def _show_loss(self, reg: Registration) -> None:
        """Plot the loss of every iteration of a finished registration (log scale), under the stages' line."""
        app = self.app
        x, loss, starts = loss_curve(reg.stages)
        if self._loss_plot is not None:
            self._loss_plot.remove()
            self._loss_plot = None
        if len(x) < 2:
            return
        where = ", ".join(f"{name} {first}" for name, first in starts.items())
        with app.gui.registration:
            self._loss_plot = app.server.gui.add_uplot(
                (x, loss),
                ({"label": "iteration"}, {"label": "loss", "stroke": "#3060c0", "width": 1.5}),
                title=f"loss per iteration; stages start at {where}", aspect=1.6,
                order=app.gui.stage_status.order + 0.5,
                scales={"x": {"time": False}, "y": {"distr": 3}},
            )  # fmt: skip
