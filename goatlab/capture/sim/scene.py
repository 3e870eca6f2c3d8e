"""What a synthetic camera sees: triangle meshes with an object id, a colour and an IR reflectivity.

Object ids label the pixels of a render (0 = nothing hit); the corridor uses :data:`GOAT_ID`,
:data:`FLOOR_ID`, :data:`FENCE_ID` and :data:`WALL_ID`, and a calibration board
:data:`BOARD_ID`. Several objects may share an id (the fence's
posts and rails are two objects, one id).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from goatlab.io.errors import GoatlabInputError

NO_OBJECT = 0
GOAT_ID = 1
FLOOR_ID = 2
FENCE_ID = 3
WALL_ID = 4
BOARD_ID = 5  # a calibration board (goatlab.capture.sim.board_render)


@dataclasses.dataclass(eq=False)
class SceneObject:
    """One mesh of a scene.

    Attributes:
        name: what it is ("goat", "floor", ...).
        mesh: the surface, world frame, metres.
        object_id: label of its pixels, >= 1.
        albedo: (3,) float RGB in [0, 1] for the whole mesh, or (N, 3) per vertex (N = mesh vertices);
            uint8 input (0-255) is converted.
        ir_reflectivity: relative reflectivity at the depth camera's near-infrared wavelength (the rho of
            :mod:`goatlab.capture.sim.sensor`'s amplitude model; 1 = a white wall).
        smooth: interpolate vertex normals across faces (curved surfaces); False uses face normals (boxes).
    """

    name: str
    mesh: trimesh.Trimesh
    object_id: int
    albedo: np.ndarray
    ir_reflectivity: float = 1.0
    smooth: bool = False

    def __post_init__(self) -> None:
        if int(self.object_id) < 1:
            raise GoatlabInputError(f"scene object {self.name!r}: object_id must be >= 1, got {self.object_id}")
        self.object_id = int(self.object_id)
        albedo = np.asarray(self.albedo)
        albedo = albedo / 255.0 if albedo.dtype == np.uint8 else albedo.astype(np.float64)
        if albedo.shape not in ((3,), (len(self.mesh.vertices), 3)):
            raise GoatlabInputError(
                f"scene object {self.name!r}: albedo must be (3,) or ({len(self.mesh.vertices)}, 3), got {albedo.shape}"
            )
        if not np.isfinite(albedo).all() or albedo.min() < 0 or albedo.max() > 1:
            raise GoatlabInputError(f"scene object {self.name!r}: albedo must lie in [0, 1]")
        self.albedo = albedo
        if not np.isfinite(self.ir_reflectivity) or self.ir_reflectivity < 0:
            raise GoatlabInputError(f"scene object {self.name!r}: ir_reflectivity must be >= 0")

    def vertex_albedo(self) -> np.ndarray:
        """(N, 3) float RGB in [0, 1], one row per mesh vertex."""
        return np.broadcast_to(self.albedo, (len(self.mesh.vertices), 3))


@dataclasses.dataclass(eq=False)
class Scene:
    """Meshes to render, and the colour of rays that hit nothing.

    Attributes:
        objects: the meshes.
        background_rgb: (3,) float RGB in [0, 1].
    """

    objects: list[SceneObject]
    background_rgb: tuple[float, float, float] = (0.55, 0.6, 0.65)
