"""The capture simulator: what the real rig's cameras would record, rendered from a goat mesh.

Modules:

- :mod:`~goatlab.capture.sim.scene`: triangle meshes with object ids, colours and IR reflectivities;
- :mod:`~goatlab.capture.sim.corridor`: the paper's fenced corridor in a barn and its eight cameras;
- :mod:`~goatlab.capture.sim.raycast`: Embree ray casting: clean depth, normals, object ids, shaded colour;
- :mod:`~goatlab.capture.sim.sensor`: the Azure Kinect DK depth-sensor model (noise, dropout, FOV, edges);
- :mod:`~goatlab.capture.sim.board_render`: a printed ChArUco board in the colour and IR images;
- :mod:`~goatlab.capture.sim.mkv_writer`: Azure Kinect ``.mkv`` recordings, as k4arecorder lays them out;
- :mod:`~goatlab.capture.sim.validation`: test scenes and the real sensor's figures the model is checked against.

It builds on the real pipeline's types (:mod:`goatlab.capture.cameras`, :mod:`goatlab.capture.frames`,
:mod:`goatlab.capture.recording`); the pipeline never imports it. The synthetic data sets made with it are
in :mod:`goatlab.synth`.

Typical use (synthetic frames of a goat in the corridor)::

    scene = corridor_scene(goat_mesh)
    raycaster = Raycaster(scene)
    for camera in corridor_cameras():
        view = raycaster.render(camera)
        depth_mm = simulate_depth(view, rng)
        write_frame(out / camera.name, depth_mm, view.color, camera.intrinsics, goat_mask(view))
"""

from goatlab.capture.sim.corridor import GOAT_CENTRE, CorridorLayout, corridor_cameras, corridor_scene, goat_coat_colors
from goatlab.capture.sim.raycast import Raycaster, RenderedView, render_view
from goatlab.capture.sim.scene import FENCE_ID, FLOOR_ID, GOAT_ID, NO_OBJECT, WALL_ID, Scene, SceneObject
from goatlab.capture.sim.sensor import (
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
    "AZURE_FOV_POLYGON", "FENCE_ID", "FLOOR_ID", "GOAT_CENTRE", "GOAT_ID", "NO_OBJECT", "WALL_ID", "CorridorLayout",
    "Raycaster", "RenderedView", "Scene", "SceneObject", "SensorParams", "amplitude", "corridor_cameras",
    "corridor_scene", "fov_mask", "goat_coat_colors", "goat_mask", "invalid_probability", "noise_sigma_m",
    "render_view", "simulate_depth",
]  # fmt: skip
