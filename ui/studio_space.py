"""The studio's Shape space tab: a shape space learned from the accepted fits
(:mod:`goatlab.fit.shape_space`), its explained variance plotted, a goat walked along a component
by the sliders, and the space saved as a new model file."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import viser

from goatlab.fit.shape_space import LearnedSpace, learn_shape_space, rest_shapes_from_fits
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.goat import measure_model_mesh
from goatlab.model import save_model
from goatlab.model.model_file import model_output_path
from goatlab.ui.overlays import measurement_table
from goatlab.ui.studio_fit import VIEWS

if TYPE_CHECKING:
    from goatlab.ui.studio import StudioApp

SHAPE_COLOR = (200, 190, 172)
SD_LIMIT = 3.0


class ShapeSpaceView:
    """Builds, shows and saves the app's shape space (:attr:`StudioApp.space`)."""

    def __init__(self, app: StudioApp) -> None:
        self.app = app
        self._space_mean: dict[str, float] = {}  # the learned mean's measurements, mm
        self._plot: viser.GuiUplotHandle | None = None

    def status_line(self) -> str:
        return f"{len(self.app.accepted())} accepted fits in {self.app.fits_dir}."

    def build(self) -> LearnedSpace:
        """Learn the shape space of the accepted fits (two goats at least) and show it."""
        app = self.app
        accepted = app.accepted()
        if not accepted:
            raise GoatlabInputError(f"no accepted fits in {app.fits_dir} yet: accept fits of two goats at least")
        rest, goat_ids, dirs = rest_shapes_from_fits(accepted, app.model.data)
        space = learn_shape_space(rest, goat_ids, app.model.data)
        app.space = space
        self._space_mean = measure_model_mesh(space.model, space.model.v_template).as_dict()
        k = space.num_components
        var = 100.0 * space.explained_variance
        x = np.arange(1, k + 1, dtype=np.float64)
        if self._plot is not None:
            self._plot.remove()
        gui = app.gui
        with gui.space_tab:
            self._plot = app.server.gui.add_uplot(
                (x, var, np.cumsum(var)),
                ({"label": "component"},
                 {"label": "explained %", "stroke": "#3060c0", "width": 2, "points": {"show": True, "size": 7}},
                 {"label": "cumulative %", "stroke": "#c04030", "width": 2, "dash": (5.0, 4.0)}),
                title="explained variance", aspect=1.6, order=gui.space_status.order + 0.5,
                scales={"x": {"time": False, "range": (0.5, k + 0.5)}, "y": {"range": (0.0, 110.0)}},
            )  # fmt: skip
        gui.component.max = max(k, 2)
        gui.component.disabled = k < 2
        gui.sd.disabled = False
        gui.component.value, gui.sd.value = 1, 0.0
        gui.space_status.content = (
            f"{len(space.goat_ids)} goats ({len(dirs)} fits): **{k} component{'s' * (k != 1)}**, "
            f"the first explains {var[0]:.1f} %"
        )
        app.drawing.show_view(VIEWS[1])
        self.show_component()
        return space

    def shape(self, component: int, sd: float) -> np.ndarray:
        """(N, 3) metres: the learned mean moved ``sd`` standard deviations along ``component`` (from 1;
        the space must be built)."""
        d = self.app.space.model
        return d.v_template + d.shapedirs[:, :, component - 1] * sd

    def show_component(self) -> None:
        """The goat of the component and standard deviations the sliders say, and its measurements."""
        app = self.app
        space = app.space
        if space is None:
            return
        k = min(int(app.gui.component.value), space.num_components)
        sd = float(app.gui.sd.value)
        v = self.shape(k, sd)
        app.server.scene.add_mesh_simple("/space/goat", v.astype(np.float32), space.model.f, color=SHAPE_COLOR)
        here = measure_model_mesh(space.model, v).as_dict()
        app.gui.shape_measures.content = measurement_table({"mean": self._space_mean,
                                                            f"{sd:+.1f} SD, comp. {k}": here})  # fmt: skip

    def save(self, path: Path) -> Path:
        """Save the shape space as a model file at ``path`` (a versioned name beside it if it exists)."""
        app = self.app
        if app.space is None:
            raise GoatlabInputError("build the shape space first")
        target = model_output_path(path, app.model_path, versioned=True)
        save_model(app.space.model, target)
        app.info(f"Saved the shape space ({app.space.num_components} components) to {target}")
        return target
