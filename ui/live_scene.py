"""What the live app draws: the frame's points (cropped round the last fit), the fitted goat coloured
by its quality with its six measurements, on the floor the fit found (the scene turned from the
camera's axes to +Z up), and the browsers' cameras aimed at the first goat."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import viser
import viser.transforms as vtf

from goatlab.capture.frames import RGBDFrame
from goatlab.fit.result import RGBDFit
from goatlab.measure.overlay import measurement_segments
from goatlab.ui.common import look_at_box
from goatlab.ui.overlays import draw_measurements, padded_box, remove_measurements

if TYPE_CHECKING:
    from goatlab.ui.live import LiveApp

POINT_STRIDE = 3  # every third pixel of every third row: about 40,000 points of a 640x576 frame
POINT_SIZE = 0.005  # metres
CROP_MARGIN = 0.15  # metres: "around the goat" keeps the points this close to the last fit's box
MESH_OPACITY = 0.45
QUALITY_COLORS = {"good": (60, 150, 230), "poor": (245, 150, 0), "failed": (220, 40, 40)}
VIEW_DIRECTION = (-1.0, 0.4, 0.6)  # floor frame: from the camera's side, left of it and above
# The camera's axes (x right, y down, z forward) turned to +Z up, +X forward: the view before the
# first fit has found the floor.
_UPRIGHT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def frame_points(frame: RGBDFrame, stride: int = POINT_STRIDE) -> tuple[np.ndarray, np.ndarray]:
    """The frame's points with depth, camera frame: (P, 3) float32 metres and (P, 3) uint8 RGB."""
    k = frame.intrinsics  # every stride-th pixel is a pixel of the image's intrinsics scaled by 1 / stride
    depth = frame.depth_m[::stride, ::stride]
    sparse = dataclasses.replace(k, width=depth.shape[1], height=depth.shape[0], fx=k.fx / stride, fy=k.fy / stride,
                                 cx=k.cx / stride, cy=k.cy / stride)  # fmt: skip
    xyz = sparse.unproject(depth).reshape(-1, 3)
    rgb = frame.color[::stride, ::stride].reshape(-1, 3)
    ok = np.isfinite(xyz).all(axis=1)
    return xyz[ok].astype(np.float32), rgb[ok]


class LiveScene:
    """The server's scene (shared by every browser): ``/camera`` turned onto the floor, with its
    ``points``, ``fit`` and ``measures`` groups, each shown or hidden by the panel."""

    def __init__(self, app: LiveApp) -> None:
        self.app = app
        self.view_box: tuple[np.ndarray, np.ndarray] | None = None  # the first goat's box, floor frame
        self.crop_box: tuple[np.ndarray, np.ndarray] | None = None  # the last goat's box, floor frame
        self._to_floor = np.eye(4)  # camera -> floor frame (4, 4), the last fit's floor
        self.frame: RGBDFrame | None = None  # the frame shown
        scene = app.server.scene
        scene.set_up_direction("+z")
        self.camera_frame = scene.add_frame("/camera", show_axes=False, wxyz=vtf.SO3.from_matrix(_UPRIGHT).wxyz)
        self.nodes = {n: scene.add_frame(f"/camera/{n}", show_axes=False) for n in ("points", "fit", "measures")}
        self.grid: viser.GridHandle | None = None

    def show(self, node: str, visible: bool) -> None:
        self.nodes[node].visible = visible

    def aim(self, client: viser.ClientHandle) -> None:
        """Aim a browser's camera at the first goat (once a fit has found it)."""
        if self.view_box is not None:
            look_at_box(client.camera, *self.view_box, direction=VIEW_DIRECTION)

    def show_points(self, frame: RGBDFrame) -> None:
        """The frame's points, only those round the last goat while the panel asks so."""
        self.frame = frame
        points, colors = frame_points(frame)
        if self.app.gui.crop.value and self.crop_box is not None:
            lo, hi = self.crop_box
            floor = points @ self._to_floor[:3, :3].T + self._to_floor[:3, 3]
            near = ((floor >= lo - CROP_MARGIN) & (floor <= hi + CROP_MARGIN)).all(axis=1) & (floor[:, 2] > -0.05)
            points, colors = points[near], colors[near]
        self.app.server.scene.add_point_cloud("/camera/points/cloud", points, colors, point_size=POINT_SIZE,
                                              point_shape="circle")  # fmt: skip

    def _place_floor(self, fit: RGBDFit) -> None:
        """Turn the scene so the fit's floor is z = 0 and +Z up; aim the browsers at the first goat."""
        server = self.app.server
        to_floor = self._to_floor = fit.ground.camera_to_floor()
        self.camera_frame.wxyz = vtf.SO3.from_matrix(to_floor[:3, :3]).wxyz
        self.camera_frame.position = tuple(to_floor[:3, 3])
        goat = fit.posed_vertices @ to_floor[:3, :3].T + to_floor[:3, 3]
        lo, hi = goat.min(axis=0), goat.max(axis=0)
        self.crop_box = (lo, hi)
        if self.grid is None:
            centre = (float(lo[0] + hi[0]) / 2, float(lo[1] + hi[1]) / 2, 0.0)
            self.grid = server.scene.add_grid("/floor", width=3.0, height=2.0, cell_size=0.1, position=centre)
        if self.view_box is None:
            self.view_box = padded_box(goat)
            for client in server.get_clients().values():
                self.app.connect(client)

    def show_fit(self, fit: RGBDFit) -> None:
        """The fitted goat on its floor, coloured by its quality, with its measurements: one message."""
        scene = self.app.server.scene
        with self.app.server.atomic():
            self._place_floor(fit)
            scene.add_mesh_simple("/camera/fit/mesh", fit.posed_vertices.astype(np.float32), fit.faces,
                                  color=QUALITY_COLORS[fit.quality["flag"]], opacity=MESH_OPACITY, cast_shadow=False,
                                  receive_shadow=False)  # fmt: skip
            values = fit.measurements.as_dict()
            ground = fit.ground  # labels on the side the camera (the origin) sees
            segments = measurement_segments(self.app.fitter.model.data, fit.posed_vertices, ground.normal,
                                            ground.offset, viewpoint=np.zeros(3))  # fmt: skip
            draw_measurements(scene, "/camera/measures", segments, values)

    def clear_fit(self) -> None:
        """No goat and no measurements (a frame refused)."""
        scene = self.app.server.scene
        with self.app.server.atomic():
            scene.remove_by_name("/camera/fit/mesh")
            remove_measurements(scene, "/camera/measures")
