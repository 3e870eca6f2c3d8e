"""What the studio draws of a scan and its fit: the scan's points and landmarks, the goat as the
registration has it, the finished fit's error heat map; and which of the two views (scan and fit,
shape space) shows, the browsers' cameras aimed at it."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from goatlab.fit.quality import REGISTRATION_BANDS
from goatlab.fit.register import Scan
from goatlab.measure.measurements import Measurements
from goatlab.ui.common import SCAN_COLOR, colored_mesh_glb, look_at_box
from goatlab.ui.overlays import color_bar_legend, error_colors, measurement_table, padded_box

if TYPE_CHECKING:
    from goatlab.ui.studio import StudioApp

FIT_COLOR = (60, 150, 230)
LANDMARK_COLOR = (220, 20, 110)
SCAN_POINTS = 60_000  # scan points drawn at most
POINT_SIZE = 0.004  # metres
HEAT_TOP_MM = REGISTRATION_BANDS["chamfer"].failed  # red from the chamfer at which a registration fails
VIEWS = ("Scan and fit", "Shape space")


def fit_report(metrics: Mapping[str, float], quality: Mapping[str, Any], measurements: Measurements | None,
               errors_mm: np.ndarray | None = None) -> str:  # fmt: skip
    """Markdown of a fit shown: its quality flag and reasons, its metrics (mm), each vertex's error
    (``errors_mm`` (N,), when known) and its measurements (cm)."""
    reasons = "; ".join(quality.get("reasons", ()))
    m = metrics
    truth = f", against the truth {m['gt_chamfer']:.2f} mm" if "gt_chamfer" in m else ""
    text = (
        f"**Quality: {quality.get('flag', 'not graded')}**" + (f" ({reasons})" if reasons else "") + "  \n"
        f"chamfer {m['chamfer']:.2f} mm (scan to fit {m['scan_to_mesh']:.2f}, fit to scan "
        f"{m['mesh_to_scan']:.2f}), landmarks {m['landmark_rms']:.1f} mm RMS{truth}"
    )
    if errors_mm is not None:
        text += f"  \nvertex error: median {np.median(errors_mm):.1f} mm, 95 % under {np.percentile(errors_mm, 95):.1f} mm"
    return text + ("" if measurements is None else "\n\n" + measurement_table({"rest pose": measurements.as_dict()}))


class FitDrawing:
    """The scene's ``/fitting`` group (the scan, its landmarks, the goat) and ``/space`` group, one shown at a time."""

    def __init__(self, app: StudioApp) -> None:
        self.app = app
        self._fit_mesh: viser.MeshHandle | None = None
        self._scan_points: viser.PointCloudHandle | None = None
        scene = app.server.scene
        scene.set_up_direction("+z")
        self.groups = {name: scene.add_frame(f"/{name}", show_axes=False) for name in ("fitting", "space")}

    def show_loaded(self, scan: Scan, landmarks: dict[str, np.ndarray]) -> None:
        """A scan just loaded: its points (a sample), its landmarks, and no goat."""
        app = self.app
        scene = app.server.scene
        pick = np.random.default_rng(0).permutation(len(scan.points))[:SCAN_POINTS]
        app.gui.show_scan.value = True
        with app.server.atomic():
            self._scan_points = scene.add_point_cloud("/fitting/scan", scan.points[pick].astype(np.float32), SCAN_COLOR,
                                                      point_size=POINT_SIZE, point_shape="circle")  # fmt: skip
            if landmarks:
                scene.add_point_cloud("/fitting/landmarks", np.stack(list(landmarks.values())).astype(np.float32),
                                      LANDMARK_COLOR, point_size=0.015, point_shape="circle")  # fmt: skip
            self.clear_goat()

    def clear_goat(self) -> None:
        """No goat on the scan."""
        self.app.server.scene.remove_by_name("/fitting/goat")
        self._fit_mesh = None

    def show_live(self, vertices: np.ndarray) -> None:
        """The goat as the registration has it now (one mesh, its vertices replaced)."""
        if self._fit_mesh is None:
            self._fit_mesh = self.app.server.scene.add_mesh_simple("/fitting/goat", vertices, self.app.model.data.f,
                                                                   color=FIT_COLOR, opacity=0.8)  # fmt: skip
        else:
            self._fit_mesh.vertices = vertices

    def show_accepted(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        """A fit accepted before (its posed mesh read from its folder), see-through on the scan."""
        self._fit_mesh = None
        self.app.server.scene.add_mesh_simple("/fitting/goat", np.asarray(vertices, np.float32), faces,
                                              color=FIT_COLOR, opacity=0.8)  # fmt: skip

    def show_scan(self) -> None:
        if self._scan_points is not None:
            self._scan_points.visible = self.app.gui.show_scan.value

    def show_fit(self) -> None:
        """The finished fit: the error heat map (or plain), and the colour bar's legend."""
        app = self.app
        top = float(app.gui.heat_top.value)
        app.gui.legend.content = color_bar_legend(top)
        if app.fitted is None:
            return
        v, f = app.fitted.registration.posed_vertices, app.fitted.registration.faces
        self._fit_mesh = None
        scene = app.server.scene
        if app.gui.heat.value:
            scene.add_glb("/fitting/goat", colored_mesh_glb(v, f, error_colors(app.fitted.errors_mm, top)))
        else:
            self._fit_mesh = scene.add_mesh_simple("/fitting/goat", v.astype(np.float32), f, color=FIT_COLOR)

    # ---- which view, and the cameras ------------------------------------------------------------

    def show_view(self, which: str) -> None:
        """Show the scan and its fit, or the shape space's goat."""
        gui = self.app.gui
        if gui.view.value != which:
            gui.view.value = which  # calls back here
            return
        self.groups["fitting"].visible = which == VIEWS[0]
        self.groups["space"].visible = which == VIEWS[1]
        self.aim()

    def _view_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        app = self.app
        if app.gui.view.value == VIEWS[1] and app.space is not None:
            return padded_box(app.space.model.v_template)
        return None if app.scan is None else padded_box(app.scan.points)

    def aim_client(self, client: viser.ClientHandle) -> None:
        """Aim one browser's camera at what the view shows."""
        box = self._view_box()
        if box is not None:
            look_at_box(client.camera, *box)

    def aim(self) -> None:
        for client in self.app.server.get_clients().values():
            self.aim_client(client)
