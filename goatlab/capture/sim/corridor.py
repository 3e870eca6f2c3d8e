"""The paper's capture rig as a scene: a fenced walking corridor in a barn, and eight depth cameras.

World frame, as the model's canonical frame: metres, +Z up, the corridor runs along +X (the goat walks
toward +X, head first), the floor is z = 0. The goat stands near the origin; every camera looks at
:data:`GOAT_CENTRE`.

Geometry (:class:`CorridorLayout`): two fences of square posts every metre and three horizontal rails
(at 0.3, 0.6 and 0.9 m) bound a corridor 0.6 m wide and 4 m long; a barn floor and four walls surround
it, so rays past the goat find a background as in a real pen. Posts and rails are real boxes: they
occlude the goat's legs, belly and flank in the side views.

Cameras (:func:`corridor_cameras`): camera 0 looks straight down from 2.4 m; cameras 1-7 stand outside
the fences (both sides, four diagonals) or just above the corridor's end, 0.6-1.5 m high and
1.5-2.3 m from the goat's centre, as a rig bolted to the corridor frame would hold them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import trimesh

from goatlab.capture.cameras import Camera, Intrinsics
from goatlab.capture.sim.scene import FENCE_ID, FLOOR_ID, GOAT_ID, WALL_ID, Scene, SceneObject

GOAT_CENTRE = (0.0, 0.0, 0.5)

# Colours (linear RGB in [0, 1]) and near-IR reflectivities (1 = white wall). A white coat is bright in
# the IR too; weathered wood and galvanised steel are darker, concrete in between.
COAT_RGB = (0.93, 0.90, 0.83)
HOOF_RGB = (0.30, 0.28, 0.26)
CONCRETE_RGB = (0.52, 0.52, 0.50)
WOOD_RGB = (0.45, 0.33, 0.22)
STEEL_RGB = (0.62, 0.64, 0.66)
WALL_RGB = (0.78, 0.75, 0.68)
BACKGROUND_RGB = (0.35, 0.36, 0.38)  # the dim barn roof, where rays hit nothing
COAT_IR, CONCRETE_IR, WOOD_IR, STEEL_IR, WALL_IR = 0.9, 0.7, 0.45, 0.5, 0.8
HOOF_HEIGHT_M = 0.03  # coat vertices below this are hoof-coloured


@dataclasses.dataclass(frozen=True)
class CorridorLayout:
    """Dimensions of the corridor and the barn around it (metres).

    Attributes:
        length: corridor length along X, centred on x = 0.
        width: clear width between the fences' inner faces.
        post_size: side of the square posts.
        post_spacing: distance between posts along X (a post at each end).
        post_height: height of the posts.
        rail_heights: heights of the rails' centres.
        rail_height: vertical size of a rail; rail_depth: its thickness across the corridor.
        barn_size: (x, y) extent of the barn floor, centred on the origin; walls stand on its edges.
        wall_height: height of the barn walls.
    """

    length: float = 4.0
    width: float = 0.6
    post_size: float = 0.04
    post_spacing: float = 1.0
    post_height: float = 1.05
    rail_heights: tuple[float, ...] = (0.3, 0.6, 0.9)
    rail_height: float = 0.04
    rail_depth: float = 0.03
    barn_size: tuple[float, float] = (9.0, 7.0)
    wall_height: float = 3.0

    @property
    def fence_y(self) -> float:
        """|y| of the fences' centre lines."""
        return self.width / 2 + self.post_size / 2


def _box(extents: tuple[float, float, float], centre: tuple[float, float, float]) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(centre))


def _quad(corners: np.ndarray) -> trimesh.Trimesh:
    """Two triangles over four corners given counter-clockwise as seen from the side the normal faces."""
    return trimesh.Trimesh(np.asarray(corners, dtype=np.float64), [[0, 1, 2], [0, 2, 3]], process=False)


def fence_meshes(layout: CorridorLayout = CorridorLayout()) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """Both fences: (posts, rails), world frame, metres."""
    n_posts = int(round(layout.length / layout.post_spacing)) + 1
    xs = np.linspace(-layout.length / 2, layout.length / 2, n_posts)
    s = layout.post_size
    posts, rails = [], []
    for y in (-layout.fence_y, layout.fence_y):
        posts += [_box((s, s, layout.post_height), (x, y, layout.post_height / 2)) for x in xs]
        rails += [_box((layout.length + s, layout.rail_depth, layout.rail_height), (0.0, y, z))
                  for z in layout.rail_heights]  # fmt: skip
    return trimesh.util.concatenate(posts), trimesh.util.concatenate(rails)


def barn_meshes(layout: CorridorLayout = CorridorLayout()) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """(floor, walls): the floor quad at z = 0 (normal +Z) and four walls facing inward, metres."""
    hx, hy = layout.barn_size[0] / 2, layout.barn_size[1] / 2
    h = layout.wall_height
    floor = _quad(np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]]))
    ground = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
    walls = []
    for (x0, y0), (x1, y1) in zip(ground, ground[1:] + ground[:1]):
        # Ground corners run counter-clockwise seen from above, so (b, a, a-up, b-up) faces inward.
        walls.append(_quad(np.array([[x1, y1, 0], [x0, y0, 0], [x0, y0, h], [x1, y1, h]])))
    return floor, trimesh.util.concatenate(walls)


def goat_coat_colors(goat_mesh: trimesh.Trimesh) -> np.ndarray:
    """A white-cream Saanen coat with a faint, smooth tone variation and dark hooves.

    Deterministic (a function of the vertex positions). Returns (N, 3) float RGB in [0, 1].
    """
    v = np.asarray(goat_mesh.vertices, dtype=np.float64)
    tone = 1.0 + 0.03 * np.sin(11.0 * v[:, 0] + 2.0) * np.cos(9.0 * v[:, 2])
    tone += 0.02 * np.sin(23.0 * v[:, 1] + 17.0 * v[:, 0])
    colors = np.clip(np.asarray(COAT_RGB)[None] * tone[:, None], 0.0, 1.0)
    colors[v[:, 2] < v[:, 2].min() + HOOF_HEIGHT_M] = HOOF_RGB
    return colors


def corridor_scene(
    goat_mesh: trimesh.Trimesh | None,
    goat_colors: np.ndarray | None = None,
    layout: CorridorLayout = CorridorLayout(),
    extra: Sequence[SceneObject] = (),
) -> Scene:
    """The goat in the corridor: goat (id 1), floor (2), fence posts and rails (3), barn walls (4).

    Args:
        goat_mesh: the goat's surface, world frame, metres (standing on z = 0, inside the corridor);
            None for the empty corridor.
        goat_colors: (3,) or (N, 3) RGB albedo, float in [0, 1] or uint8; default :func:`goat_coat_colors`.
        layout: corridor dimensions.
        extra: more objects (a calibration board).
    """
    floor, walls = barn_meshes(layout)
    posts, rails = fence_meshes(layout)
    goat = []
    if goat_mesh is not None:
        coat = goat_coat_colors(goat_mesh) if goat_colors is None else goat_colors
        goat = [SceneObject("goat", goat_mesh, GOAT_ID, coat, COAT_IR, smooth=True)]
    return Scene(
        objects=goat + [
            SceneObject("floor", floor, FLOOR_ID, np.array(CONCRETE_RGB), CONCRETE_IR),
            SceneObject("fence_posts", posts, FENCE_ID, np.array(WOOD_RGB), WOOD_IR),
            SceneObject("fence_rails", rails, FENCE_ID, np.array(STEEL_RGB), STEEL_IR),
            SceneObject("walls", walls, WALL_ID, np.array(WALL_RGB), WALL_IR),
        ] + list(extra),
        background_rgb=BACKGROUND_RGB,
    )


# (name, eye, target, up) of the eight cameras. The top camera looks straight down with +Y up in its
# image, so the corridor (and the goat's length) runs along the image's wider axis, head to the right.
_C = GOAT_CENTRE
_Z = (0.0, 0.0, 1.0)
RIG: tuple[tuple[str, tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]], ...] = (
    ("top", (0.0, 0.0, 2.4), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    ("left", (0.0, 1.6, 0.9), _C, _Z),
    ("right_low", (0.0, -1.5, 0.6), _C, _Z),
    ("front_left", (1.5, 1.1, 1.2), _C, _Z),
    ("front_right", (1.5, -1.1, 1.2), _C, _Z),
    ("back_left", (-1.5, 1.1, 1.2), _C, _Z),
    ("back_right", (-1.5, -1.1, 1.2), _C, _Z),
    ("rear", (-1.9, 0.0, 1.5), _C, _Z),
)
EYE_JITTER_M = 0.03  # std of the random placement error of a camera, per axis
TARGET_JITTER_M = 0.02  # std of the random error of where it points


def corridor_cameras(
    n: int = 8, rng: np.random.Generator | None = None, intrinsics: Intrinsics | None = None
) -> list[Camera]:
    """The first ``n`` cameras of the rig (:data:`RIG`); all but the top one look at :data:`GOAT_CENTRE`.

    Args:
        n: how many, 1-8 (camera 0 is the top view).
        rng: if given, each eye and target moves by Gaussian jitter (:data:`EYE_JITTER_M`,
            :data:`TARGET_JITTER_M` per axis), as a re-mounted rig would.
        intrinsics: default the Azure Kinect NFOV unbinned depth camera.
    """
    if not 1 <= n <= len(RIG):
        raise ValueError(f"n must be 1-{len(RIG)}, got {n}")
    cameras = []
    for name, eye, target, up in RIG[:n]:
        eye_, target_ = np.array(eye), np.array(target)
        if rng is not None:
            eye_ = eye_ + rng.normal(0.0, EYE_JITTER_M, 3)
            target_ = target_ + rng.normal(0.0, TARGET_JITTER_M, 3)
        cameras.append(Camera.look_at(name, eye_, target_, up=up, intrinsics=intrinsics))
    return cameras
