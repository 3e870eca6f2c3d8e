"""The studio's registration: the stages as edited in the panel, run in a background thread
(:func:`goatlab.fit.register.register_scan`) with the goat drawn as it fits, stopped on request,
and the finished fit's loss plot; Stop brings back the fit the scan had (:meth:`StudioApp.show_known`)."""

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
from goatlab.fit.optimise import FitParams, loss_curve
from goatlab.fit.register import GroundTruth, Registration, register_scan
from goatlab.fit.stages import Stage
from goatlab.io.errors import GoatlabInputError
from goatlab.ui.common import guarded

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
        self._at: tuple[str | None, int] = (None, 0)  # the stage and iteration last drawn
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

    def stage_line(self, current: str | None, iteration: int, stopped: bool = False) -> str:
        """Markdown of the stages: those done struck through, ``current`` with its ``iteration`` (bold
        while running; ``stopped``: where Stop ended it)."""
        stages = self.app.stages
        names = [s.name for s in stages]
        at = names.index(current) if current in names else -1
        parts = []
        for k, stage in enumerate(stages):
            if k < at:
                parts.append(f"~~{stage.name}~~")
            elif k == at and stopped:
                parts.append(f"{stage.name} stopped at {iteration}/{stage.max_iters}")
            elif k == at:
                parts.append(f"**{stage.name}** {iteration}/{stage.max_iters}")
            else:
                parts.append(stage.name)
        return ("**Stopped.** " if stopped else "") + "Stages: " + " → ".join(parts)

    # ---- running --------------------------------------------------------------------------------

    def register(self) -> threading.Thread:
        """Load the file fields' scan and landmarks and register them in a background thread (returned)."""
        app = self.app
        if not self._lock.acquire(blocking=False):
            raise GoatlabInputError("a registration is running: wait for it or press Stop")
        self._stop, self._at = False, (None, 0)
        app.gui.register.disabled, app.gui.stop.disabled, app.gui.accept.disabled = True, False, True
        app.gui.messages.content = "Registering..."
        thread = threading.Thread(target=self._register, args=(list(app.stages),), name="studio-register", daemon=True)
        thread.start()
        return thread

    @property
    def running(self) -> bool:
        """Whether a registration is running."""
        return self._lock.locked()

    def stop(self) -> None:
        """Stop the running registration at its next update (nothing is kept of it)."""
        self._stop = True

    def _register(self, stages: list[Stage]) -> None:
        try:
            guarded(self.app.error)(self._run)(stages)
        finally:
            self.app.gui.register.disabled, self.app.gui.stop.disabled = False, True
            self._lock.release()

    def _run(self, stages: list[Stage]) -> None:
        app = self.app
        gui = app.gui
        scan, landmarks = app.load_files()
        gui.result.content = "Registering: the goat drawn is the fit so far."
        scan_path = Path(scan.source)
        total = max(sum(s.max_iters for s in stages), 1)
        starts = dict(zip([s.name for s in stages], np.cumsum([0] + [s.max_iters for s in stages[:-1]])))

        def progress(stage: str, iteration: int, params: FitParams) -> None:
            if self._stop:
                raise _Stopped
            with torch.no_grad():
                vertices = params.forward(app.model).vertices[0].numpy().astype(np.float32)
            app.drawing.show_live(vertices)
            self._at = (stage, iteration)
            gui.stage_status.content = self.stage_line(stage, iteration)
            gui.progress.value = 100.0 * min((starts[stage] + iteration) / total, 1.0)

        try:
            reg = register_scan(scan, landmarks, app.model, stages, callback=progress,
                                ground_truth=GroundTruth.from_dir(scan_path.parent / "gt"))  # fmt: skip
        except _Stopped:
            gui.stage_status.content = self.stage_line(*self._at, stopped=True)
            shown = app.show_known(scan_path)
            gui.messages.content = {
                "finished": "Stopped: back to the last finished fit (nothing kept of the stopped one).",
                "accepted": "Stopped: showing the fit accepted before; nothing kept of the stopped one.",
                None: "Stopped: nothing kept of that registration (no fit of this scan was accepted).",
            }[shown]  # fmt: skip
            return
        errors = 1000.0 * nearest_distances(reg.posed_vertices, scan.surface)
        fitted = Fitted(reg, scan_path, app.entry_of(scan_path), errors)
        with app.server.atomic():  # the heat map, its figures and the stages' line in one message
            gui.progress.value = 100.0
            gui.stage_status.content = self.stage_line(None, 0) + f" (done in {reg.timings_s['total']:.1f} s)"
            app.show_finished(fitted)
        self._show_loss(reg)
        gui.messages.content = "Registered: look at the heat map, then Accept (or change the stages and retry)."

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
