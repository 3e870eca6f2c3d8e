"""Test scenes and the real sensor's figures, for validating the sensor model (tests and benchmarks).

The reference numbers were measured on a real Azure Kinect DK capture (NFOV unbinned, the pyk4a test
recording). The noise figures bin wall patches by range only; the incidence beside each figure is the median of the
recording's patches in that bin, measured on the same recording (the pyk4a test capture) with
:func:`goatlab.capture.depth_stats.patch_noise`, which reproduces those figures there: the walls
nearer than 1.4 m were seen at 63-72 degrees, the 1.4-1.6 m one frontally. A simulated plane is
compared with a figure at the incidence the figure was measured at.
"""

from __future__ import annotations

import numpy as np
import trimesh

from goatlab.capture.cameras import Camera, Intrinsics
from goatlab.capture.depth_stats import PatchNoise, patch_noise
from goatlab.capture.sim.raycast import Raycaster
from goatlab.capture.sim.scene import WALL_ID, Scene, SceneObject
from goatlab.capture.sim.sensor import SensorParams, simulate_depth

# (range m, incidence degrees, plane-fit noise mm) of the real walls.
AZURE_NOISE: tuple[tuple[float, float, float], ...] = (
    (0.7, 63.0, 0.50), (0.9, 65.0, 0.59), (1.1, 69.0, 0.79), (1.3, 72.0, 1.0), (1.5, 12.0, 0.70),
    (1.9, 25.0, 1.1), (2.1, 38.0, 1.4),
)  # fmt: skip
AZURE_LAG1 = (0.35, 0.40)  # residual lag-1 correlation, range over the recording
# Depth edges with the near surface >= 0.5 m away.
AZURE_EDGES: dict[str, float] = {
    "flying_fraction": 0.17,  # of crossings
    "flying_px": 1.1,  # per flying crossing
    "flying_at_1px": 0.85,  # of flying pixels
    "band_invalid": 0.22,  # of band pixels
    "band_flying": 0.038,  # of band pixels
    "gap_0px": 0.35,  # of crossings
    "gap_median_px": 1.0,
    "gap_p90_px": 6.0,
}
FOV_FRACTION = 0.82  # of the image inside the hexagon
RANGE_BIN_M = 0.1  # half-width of the stats' range bins

BOX_ID = 3
_PLANE_HALF_SIZE_M = 20.0


def plane_scene(reflectivity: float = 1.0, object_id: int = WALL_ID) -> Scene:
    """A 40 m square wall in the plane z = 0 (normal +Z), IR reflectivity ``reflectivity`` (1 = white wall)."""
    h = _PLANE_HALF_SIZE_M
    quad = trimesh.Trimesh([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    return Scene([SceneObject("wall", quad, object_id, np.array([0.8, 0.8, 0.8]), reflectivity)])


def plane_camera(distance_m: float, incidence_deg: float, intrinsics: Intrinsics | None = None) -> Camera:
    """A camera looking at the origin of :func:`plane_scene` from ``distance_m``, its optical axis
    ``incidence_deg`` from the plane's normal (tilted about the image x axis)."""
    t = np.radians(incidence_deg)
    eye = [0.0, -distance_m * np.sin(t), distance_m * np.cos(t)]
    return Camera.look_at("plane", eye, [0.0, 0.0, 0.0], up=(0.0, 1.0, 0.0), intrinsics=intrinsics)


def box_and_wall_scene() -> tuple[Scene, Camera]:
    """A 0.6 m box whose front face is 1.2 m from the camera, 0.8 m before a frontal wall: straight edges."""
    box = trimesh.creation.box((0.6, 0.6, 0.6))
    box.apply_translation([0.0, 0.0, 0.8])
    scene = plane_scene()
    scene.objects.append(SceneObject("box", box, BOX_ID, np.array([0.5, 0.3, 0.2]), 0.8))
    return scene, plane_camera(2.0, 0.0)


def plane_noise(
    raycaster: Raycaster,
    distance_m: float,
    incidence_deg: float,
    rng: np.random.Generator,
    params: SensorParams = SensorParams(),
) -> PatchNoise:
    """Simulated plane-fit noise of :func:`plane_scene` seen as :func:`plane_camera` gives, counting the
    patches in the range bin ``distance_m`` +- :data:`RANGE_BIN_M` as the stats do."""
    view = raycaster.render(plane_camera(distance_m, incidence_deg))
    depth = simulate_depth(view, rng, params)
    return patch_noise(depth, view.camera.intrinsics, region=np.abs(view.depth - distance_m) < RANGE_BIN_M)
