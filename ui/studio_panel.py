"""The studio's panel: the Register and Shape space tabs, each widget wired to the part of the
:class:`goatlab.ui.studio.StudioApp` that does what it asks."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import viser

from goatlab.ui.overlays import color_bar, color_bar_legend
from goatlab.ui.studio_fit import HEAT_TOP_MM, VIEWS
from goatlab.ui.studio_space import SD_LIMIT

if TYPE_CHECKING:
    from goatlab.ui.studio import StudioApp


@dataclasses.dataclass
class StageInputs:
    """One registration stage's inputs: its iterations and the weight of each loss term."""

    max_iters: viser.GuiNumberHandle
    weights: dict[str, viser.GuiNumberHandle]


class StudioPanel:
    """The studio's widgets (shared by every browser), wired to the app's parts."""

    def __init__(self, app: StudioApp) -> None:
        gui, safe = app.server.gui, app.safe
        registering, drawing, space = app.registering, app.drawing, app.space_view
        self.view = gui.add_dropdown("Show", VIEWS)
        self.messages = gui.add_markdown("")
        tabs = gui.add_tab_group()
        fit_tab = tabs.add_tab("Register", viser.Icon.VECTOR_TRIANGLE)
        self.space_tab = tabs.add_tab("Shape space", viser.Icon.CHART_LINE)
        with fit_tab:
            with gui.add_folder("Scan"):
                self.scan = gui.add_dropdown("Scan", app.scan_options())
                with gui.add_folder("Files", expand_by_default=False):
                    self.scan_path = gui.add_text("Scan file", "", hint="any scan: Register fits the files named here")
                    self.landmarks_path = gui.add_text("Landmarks", "", hint="a .landmarks.json or MeshLab .pp file")
                    load = gui.add_button("Load", icon=viser.Icon.FOLDER_OPEN, hint="show the scan and its landmarks")
            with gui.add_folder("Registration") as self.registration:
                self.register = gui.add_button("Register", icon=viser.Icon.PLAYER_PLAY)
                self.stop = gui.add_button("Stop", icon=viser.Icon.PLAYER_STOP, disabled=True)
                self.progress = gui.add_progress_bar(0.0)
                self.stage_status = gui.add_markdown(registering.stage_line(None, 0))
                self.stages: list[StageInputs] = []
                with gui.add_folder("Stages", expand_by_default=False):
                    for i, stage in enumerate(app.stages):
                        with gui.add_folder(f"{i + 1}. {stage.name}", expand_by_default=False):
                            iters = gui.add_number("max iterations", stage.max_iters, min=0, step=1)
                            weights = {t: gui.add_number(t, float(w), min=0.0, step=0.01)
                                       for t, w in stage.weights.items()}  # fmt: skip
                        self.stages.append(StageInputs(iters, weights))
            with gui.add_folder("Fit"):
                self.show_scan = gui.add_checkbox("Scan points", True,
                                                  hint="hidden when a fit is done, to see its heat map")  # fmt: skip
                self.heat = gui.add_checkbox("Error heat map", True)
                self.heat_top = gui.add_slider("Red at (mm)", 2.0, 50.0, 1.0, HEAT_TOP_MM)
                gui.add_image(color_bar(), format="png")
                self.legend = gui.add_markdown(color_bar_legend(HEAT_TOP_MM))
                self.accept = gui.add_button("Accept", icon=viser.Icon.CHECK, disabled=True,
                                             hint=f"write the fit folder under {app.fits_dir}")  # fmt: skip
                self.result = gui.add_markdown("No fit yet.")
        with self.space_tab:
            self.space_status = gui.add_markdown(space.status_line())
            build = gui.add_button("Build from accepted fits", icon=viser.Icon.CHART_LINE)
            self.component = gui.add_slider("Component", 1, 2, 1, 1, disabled=True)
            self.sd = gui.add_slider("Standard deviations", -SD_LIMIT, SD_LIMIT, 0.1, 0.0, disabled=True)
            self.shape_measures = gui.add_markdown("")
            self.save_path = gui.add_text("Save as", str(app.fits_dir / "shape_space.npz"))
            save = gui.add_button("Save model", icon=viser.Icon.DEVICE_FLOPPY,
                                  hint="a new file; an existing one gets a versioned name beside it")  # fmt: skip

        self.view.on_update(safe(lambda _: drawing.show_view(self.view.value)))
        self.scan.on_update(safe(lambda _: app.syncing or app.select(self.scan.options.index(self.scan.value))))
        load.on_click(safe(lambda _: app.load()))
        self.register.on_click(safe(lambda _: registering.register()))
        self.stop.on_click(safe(lambda _: registering.stop()))
        for i, inputs in enumerate(self.stages):
            inputs.max_iters.on_update(safe(lambda _, i=i: registering.stage_from_gui(i)))
            for box in inputs.weights.values():
                box.on_update(safe(lambda _, i=i: registering.stage_from_gui(i)))
        self.show_scan.on_update(safe(lambda _: drawing.show_scan()))
        self.heat.on_update(safe(lambda _: drawing.show_fit()))
        self.heat_top.on_update(safe(lambda _: drawing.show_fit()))
        self.accept.on_click(safe(lambda _: app.accept()))
        build.on_click(safe(lambda _: space.build()))
        self.component.on_update(safe(lambda _: space.show_component()))
        self.sd.on_update(safe(lambda _: space.show_component()))
        save.on_click(safe(lambda _: space.save(Path(self.save_path.value))))
