"""What the live app draws: the frame's points (cropped round the last fit), the fitted goat coloured
by its quality with its six measurements, on the floor the fit found (the scene turned from the
camera's axes to +Z up), and the browsers' cameras aimed at the first goat. A rig's capture
(:class:`goatlab.capture.rig_frames.RigFrame`) is drawn in the rig's world frame (floor z = 0): each
camera's frustum and its points in its own colour (:data:`VIEW_COLORS`), a camera missing from the
capture without points."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import viser
import viser.transforms as vtf

from goatlab.capture.frames import RGBDFrame
from goatlab.capture.rig_frames import RigFrame
from goatlab.fit.result import RGBDFit
from goatlab.measure.overlay import measurement_segments
from goatlab.ui.common import look_at_box
from goatlab.ui.overlays import MeasureOverlay, padded_box

if TYPE_CHECKING:
    from goatlab.ui.live import LiveApp

POINT_STRIDE = 3  # every third pixel of every third row: about 40,000 points of a 640x576 frame
POINT_SIZE = 0.005  # metres
CROP_MARGIN = 0.15  # metres: "around the goat" keeps the points this close to the last fit's box
MESH_OPACITY = 0.45
QUALITY_COLORS = {"good": (60, 150, 230), "poor": (245, 150, 0), "failed": (220, 40, 40)}
VIEW_DIRECTION = (-1.0, 0.4, 0.6)  # floor frame: from the camera's side, left of it and above
VIEW_COLORS = ((230, 90, 60), (60, 180, 90), (150, 90, 220), (230, 190, 40), (40, 170, 210), (220, 80, 170))
FRUSTUM_SCALE = 0.2  # metres: a rig camera's frustum drawn this deep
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
        self._floor_sent: np.ndarray | None = None  # the floor frame /camera was last turned to
        self.frame: RGBDFrame | RigFrame | None = None  # the frame shown
        self.world = False  # drawn in a rig's world frame (a rig's capture shown)
        self.viewpoint = np.zeros(3)  # where the measurements' labels face: the camera (a rig's first), scene frame
        scene = app.server.scene
        scene.set_up_direction("+z")
        self.camera_frame = scene.add_frame("/camera", show_axes=False, wxyz=vtf.SO3.from_matrix(_UPRIGHT).wxyz)
        self.nodes = {n: scene.add_frame(f"/camera/{n}", show_axes=False) for n in ("points", "fit", "measures")}
        self.grid: viser.GridHandle | None = None
        self.measures = MeasureOverlay(scene, "/camera/measures")
        self._mesh: viser.MeshHandle | None = None  # the fitted goat (moved in place while its faces stay)

    def show(self, node: str, visible: bool) -> None:
        self.nodes[node].visible = visible

    def aim(self, client: viser.ClientHandle) -> None:
        """Aim a browser's camera at the first goat (once a fit has found it)."""
        if self.view_box is not None:
            look_at_box(client.camera, *self.view_box, direction=VIEW_DIRECTION)

    def show_points(self, frame: RGBDFrame | RigFrame) -> None:
        """The frame's points (a rig's: each view's), only those round the last goat while the panel asks so."""
        self.frame = frame
        if isinstance(frame, RigFrame):
            self._show_views(frame)
            return
        points, colors = frame_points(frame)
        near = self._near(points @ self._to_floor[:3, :3].T + self._to_floor[:3, 3])
        self.app.server.scene.add_point_cloud("/camera/points/cloud", points[near], colors[near], point_size=POINT_SIZE,
                                              point_shape="circle")  # fmt: skip

    def _near(self, floor: np.ndarray) -> np.ndarray:
        """(P,) bool: which points (P, 3) float, floor frame, metres, to draw (all, or those round the
        last goat while the panel asks so)."""
        if not self.app.gui.crop.value or self.crop_box is None:
            return np.ones(len(floor), bool)
        lo, hi = self.crop_box
        return ((floor >= lo - CROP_MARGIN) & (floor <= hi + CROP_MARGIN)).all(axis=1) & (floor[:, 2] > -0.05)

    def _show_views(self, frame: RigFrame) -> None:
        """A rig's capture in its world frame: each camera's frustum (once) and its points in its colour."""
        scene = self.app.server.scene
        with self.app.server.atomic():
            if not self.world:  # the first capture: the scene turned to the rig's world, the cameras drawn
                self.world, self._to_floor, self._floor_sent = True, np.eye(4), np.eye(4)
                self.camera_frame.wxyz, self.camera_frame.position = (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
                self.viewpoint = next(iter(frame.cameras.values())).camera_to_world[:3, 3].copy()
                for i, (name, cam) in enumerate(frame.cameras.items()):
                    k = cam.intrinsics
                    scene.add_camera_frustum(f"/camera/views/{name}", fov=float(2 * np.arctan(k.height / (2 * k.fy))),
                                             aspect=k.width / k.height, scale=FRUSTUM_SCALE,
                                             color=VIEW_COLORS[i % len(VIEW_COLORS)],
                                             wxyz=vtf.SO3.from_matrix(cam.camera_to_world[:3, :3]).wxyz,
                                             position=tuple(cam.camera_to_world[:3, 3]))  # fmt: skip
            for i, (name, cam) in enumerate(frame.cameras.items()):
                node = f"/camera/points/{name}"
                if name not in frame.frames:
                    scene.remove_by_name(node)
                    continue
                points, _ = frame_points(frame.frames[name])
                world = cam.to_world(points)
                world = world[self._near(world)].astype(np.float32)
                colors = np.tile(np.array(VIEW_COLORS[i % len(VIEW_COLORS)], np.uint8), (len(world), 1))
                scene.add_point_cloud(node, world, colors, point_size=POINT_SIZE, point_shape="circle")

    def _place_floor(self, fit: RGBDFit) -> None:
        """Turn the scene so the fit's floor is z = 0 and +Z up; aim the browsers at the first goat."""
        server = self.app.server
        # a rig's fit is in its world frame already (floor z = 0)
        to_floor = np.eye(4) if fit.rig is not None else fit.ground.camera_to_floor()
        if self._floor_sent is None or not np.array_equal(to_floor, self._floor_sent):  # a tracked fit keeps
            self.camera_frame.wxyz = vtf.SO3.from_matrix(to_floor[:3, :3]).wxyz  # the floor: nothing to send
            self.camera_frame.position = tuple(to_floor[:3, 3])
            self._floor_sent = to_floor
        self._to_floor = to_floor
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
        """The fitted goat on its floor, coloured by its quality, with its measurements: one message (the
        goat's and the measures' nodes moved in place, the floor frame sent when it changes)."""
        scene = self.app.server.scene
        with self.app.server.atomic():
            self._place_floor(fit)
            vertices, color = fit.posed_vertices.astype(np.float32), QUALITY_COLORS[fit.quality["flag"]]
            mesh = self._mesh
            if mesh is not None and np.array_equal(mesh.faces, fit.faces):
                # the same mesh moved: its vertices alone go out (a third of the bytes: the faces stay)
                mesh.vertices = vertices
                if tuple(mesh.color) != tuple(color):
                    mesh.color = color
            else:
                self._mesh = scene.add_mesh_simple("/camera/fit/mesh", vertices, fit.faces, color=color,
                                                   opacity=MESH_OPACITY, cast_shadow=False, receive_shadow=False)
            values = fit.measurements.as_dict()
            ground = fit.ground  # labels on the side the camera (a rig's first) sees
            segments = measurement_segments(self.app.fitter.model.data, fit.posed_vertices, ground.normal,
                                            ground.offset, viewpoint=self.viewpoint)  # fmt: skip
            self.measures.draw(segments, values)

    def clear_fit(self) -> None:
        """No goat and no measurements (a frame refused)."""
        with self.app.server.atomic():
            if self._mesh is not None:
                self._mesh.remove()
                self._mesh = None
            self.measures.remove()
