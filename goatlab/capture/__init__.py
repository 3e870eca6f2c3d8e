"""Capture: cameras, the corridor rig, ray-cast rendering, the depth-sensor model, RGBD frame folders.

Typical use (synthetic frames of a goat in the corridor)::

    scene = corridor_scene(goat_mesh)
    raycaster = Raycaster(scene)
    for camera in corridor_cameras():
        view = raycaster.render(camera)
        depth_mm = simulate_depth(view, rng)
        write_frame(out / camera.name, depth_mm, view.color, camera.intrinsics, goat_mask(view))
"""

from goatlab.capture.cameras import (
    CAMERAS_FORMAT,
    INTRINSICS_FORMAT,
    Camera,
    Intrinsics,
    azure_nfov_unbinned,
    read_cameras,
    read_intrinsics,
    write_cameras,
    write_intrinsics,
)
from goatlab.capture.corridor import GOAT_CENTRE, CorridorLayout, corridor_cameras, corridor_scene, goat_coat_colors
from goatlab.capture.depth_stats import (
    EdgeStats,
    PatchNoise,
    edge_crossings,
    invalid_fraction_by_bin,
    patch_noise,
    quantisation,
)
from goatlab.capture.frames import RGBDFrame, read_frame, write_frame
from goatlab.capture.raycast import Raycaster, RenderedView, render_view
from goatlab.capture.scene import FENCE_ID, FLOOR_ID, GOAT_ID, NO_OBJECT, WALL_ID, Scene, SceneObject
from goatlab.capture.sensor import (
    AZURE_FOV_POLYGON,
    SensorParams,
    amplitude,
    fov_mask,
    goat_mask,
    invalid_probability,
    noise_sigma_m,
    simulate_depth,
)

__all__ = [
    "AZURE_FOV_POLYGON", "CAMERAS_FORMAT", "FENCE_ID", "FLOOR_ID", "GOAT_CENTRE", "GOAT_ID", "INTRINSICS_FORMAT",
    "NO_OBJECT", "WALL_ID", "Camera", "CorridorLayout", "EdgeStats", "Intrinsics", "PatchNoise", "RGBDFrame",
    "Raycaster", "RenderedView", "Scene", "SceneObject", "SensorParams", "amplitude", "azure_nfov_unbinned",
    "corridor_cameras", "corridor_scene", "edge_crossings", "fov_mask", "goat_coat_colors", "goat_mask",
    "invalid_fraction_by_bin", "invalid_probability", "noise_sigma_m", "patch_noise", "quantisation", "read_cameras",
    "read_frame", "read_intrinsics", "render_view", "simulate_depth", "write_cameras", "write_frame",
    "write_intrinsics",
]  # fmt: skip
