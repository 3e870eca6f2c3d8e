"""A foreign body: a third-party quadruped mesh the shape space never saw, as a test goat.

The rigged cow of the Hyperspectral Inverse Skinning project (``cragl_rigged_cow_wolf/cow``, MIT; a
cartoon cow with horns and a large head, 11,666 vertices, centimetres, +Y up, +Z toward the head)
with its seven poses (``poses/cow-i.obj``, same vertex order). :func:`load_foreign_body` brings it
into the model frame (metres, +Z up, +X toward the head, +Y to the left) at a Saanen doe's withers
height (0.72 m, by :func:`withers_height_m`); :func:`render_foreign_view` puts it in the single-view
corridor and renders a depth frame with the project's sensor model, as
:func:`goatlab.synth.single_view.render_case` does for the synthetic does.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import trimesh

from goatlab.capture.cameras import Camera
from goatlab.capture.frames import RGBDFrame
from goatlab.capture.sim.corridor import corridor_scene
from goatlab.capture.sim.raycast import Raycaster
from goatlab.capture.sim.sensor import SensorParams, goat_mask, simulate_depth
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.girth import chest_loop, plane_frame

# The third-party data folder beside the project (``../shared/data``), as the tests find it.
FOREIGN_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cragl_rigged_cow_wolf"
# Withers height the foreign body is scaled to: a Saanen doe's (the template's mean is 0.715 m).
WITHERS_HEIGHT_M = 0.72
# The hoof soles: vertices this share of the body's height above its lowest point.
SOLE_SHARE = 0.03

# File frame (+X left, +Y up, +Z head; centimetres) to the model frame (+X head, +Y left, +Z up):
# a cyclic permutation of the axes, so a proper rotation (no mirror).
_FILE_TO_MODEL = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_CM = 0.01
_BODIES = {"cow": ("cow/cow_clean.obj", "cow/poses/cow-*.obj")}


@dataclasses.dataclass(frozen=True)
class HoofPoints:
    """Where a body stands (model frame, metres): the mean sole point of the fore and hind hooves."""

    fore: np.ndarray  # (3,)
    hind: np.ndarray  # (3,)


def hoof_points(mesh: trimesh.Trimesh) -> HoofPoints:
    """The fore and hind hooves of a standing quadruped (model frame, +X toward the head).

    The soles are the vertices within :data:`SOLE_SHARE` of the body's height above its lowest
    point; those ahead of the soles' fore-aft midpoint are the fore hooves, the rest the hind.

    Raises:
        GoatlabInputError: the soles are not split into fore and hind (the body does not stand on
            four legs).
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    low = v[:, 2].min()
    soles = v[v[:, 2] <= low + SOLE_SHARE * (v[:, 2].max() - low)]
    mid = 0.5 * (soles[:, 0].min() + soles[:, 0].max())
    fore, hind = soles[soles[:, 0] > mid], soles[soles[:, 0] <= mid]
    if len(fore) == 0 or len(hind) == 0:
        raise GoatlabInputError("the body's lowest points are not split into fore and hind hooves")
    return HoofPoints(fore.mean(axis=0), hind.mean(axis=0))


def withers_height_m(mesh: trimesh.Trimesh) -> float:
    """Withers height of a standing quadruped mesh (model frame, metres, +X toward the head).

    The rule: the highest point of the trunk's cross-section in the vertical plane square to the
    body axis (x = const) through the fore hooves (:func:`hoof_points`), above the lowest point of
    the mesh. The trunk's section is the outermost closed loop around the point halfway up the
    body at the midline (:func:`goatlab.measure.girth.chest_loop`); head, neck and horns, where the
    plane cuts them apart from the trunk, are separate loops and do not count. Where the neck
    joins the trunk ahead of the fore hooves (as in a goat), the plane cuts the neck's base, which is
    level with the withers. On the project's mean doe the rule gives 725 mm, 7 mm above its withers
    keypoint (718 mm). The rule is for a body standing square on four hooves (the rest mesh), not for
    a pose with a lifted leg.

    Raises:
        GoatlabInputError: no standing body (see :func:`hoof_points`), or no closed trunk section there.
    """
    return section_top_height(mesh, hoof_points(mesh).fore[0])


def section_top_height(mesh: trimesh.Trimesh, x: float) -> float:
    """Height (metres, above the mesh's lowest point) of the highest point of the trunk's
    cross-section in the vertical plane square to the body axis at ``x`` (model frame, metres).

    The trunk's section is the outermost closed loop around the point halfway up the body at the
    midline (:func:`goatlab.measure.girth.chest_loop`): legs, head, neck and horns cut apart from the
    trunk by the plane are loops of their own and do not count.

    Raises:
        GoatlabInputError: no closed trunk section at ``x``.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    low, high = v[:, 2].min(), v[:, 2].max()
    frame = plane_frame(np.array([x, 0.0, 0.5 * (low + high)]), np.array([1.0, 0.0, 0.0]))
    loop = chest_loop(mesh, frame)
    return float(frame.to_3d(loop)[:, 2].max() - low)


@dataclasses.dataclass
class ForeignBody:
    """A foreign body in the model frame, at the project's withers height.

    Attributes:
        name: e.g. ``"cow"``.
        rest: the rest mesh (metres, lowest point at z = 0, midline at y = 0, the hooves' fore-aft
            midpoint at x = 0), watertight.
        poses: the posed meshes (same vertex order and faces), each moved by the rest's transform and
            then set on the ground (its own lowest point at z = 0).
        scale: metres per file unit (the file's centimetres times the withers scale).
    """

    name: str
    rest: trimesh.Trimesh
    poses: list[trimesh.Trimesh]
    scale: float


def _read_obj(path: Path) -> trimesh.Trimesh:
    if not path.is_file():
        raise GoatlabInputError(f"{path}: foreign body mesh not found")
    mesh = trimesh.load(path, process=False, maintain_order=True)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise GoatlabInputError(f"{path}: not a triangle mesh")
    return mesh


def load_foreign_posed(name: str = "cow", root: str | os.PathLike = FOREIGN_DATA) -> ForeignBody:
    """A foreign body and its poses (see :class:`ForeignBody`), from the third-party data folder.

    The file's vertices (centimetres, +Y up, +Z head) are rotated to the model frame, scaled so that
    :func:`withers_height_m` of the rest mesh is :data:`WITHERS_HEIGHT_M`, and moved to stand on
    z = 0 with its hooves centred about x = 0 and its midline at y = 0.

    Raises:
        GoatlabInputError: an unknown name, or a missing or unreadable file.
    """
    if name not in _BODIES:
        raise GoatlabInputError(f"unknown foreign body {name!r}; known: {', '.join(_BODIES)}")
    rest_rel, poses_glob = _BODIES[name]
    folder = Path(root)
    rest_file = _read_obj(folder / rest_rel)
    rotated = (np.asarray(rest_file.vertices, dtype=np.float64) * _CM) @ _FILE_TO_MODEL.T
    unit = trimesh.Trimesh(rotated, rest_file.faces, process=False)
    scale = WITHERS_HEIGHT_M / withers_height_m(unit)
    hooves = hoof_points(unit)
    shift = -scale * np.array([0.5 * (hooves.fore[0] + hooves.hind[0]), 0.5 * (rotated[:, 1].min() + rotated[:, 1].max()),
                               rotated[:, 2].min()])  # fmt: skip

    def place(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
        v = scale * (np.asarray(mesh.vertices, dtype=np.float64) * _CM) @ _FILE_TO_MODEL.T + shift
        v[:, 2] -= v[:, 2].min()
        return trimesh.Trimesh(v, mesh.faces, process=False)

    pose_files = sorted(folder.glob(poses_glob), key=lambda p: int(p.stem.rsplit("-", 1)[1]))
    poses = []
    for path in pose_files:
        posed = _read_obj(path)
        if len(posed.vertices) != len(rest_file.vertices) or not np.array_equal(posed.faces, rest_file.faces):
            raise GoatlabInputError(f"{path}: not a pose of {folder / rest_rel} (other vertices or faces)")
        poses.append(place(posed))
    return ForeignBody(name, place(rest_file), poses, scale * _CM)


def load_foreign_body(name: str = "cow", root: str | os.PathLike = FOREIGN_DATA) -> trimesh.Trimesh:
    """The rest mesh of :func:`load_foreign_posed` (model frame, metres, withers 0.72 m)."""
    return load_foreign_posed(name, root).rest


@dataclasses.dataclass
class ForeignView:
    """One rendered frame of a foreign body with its truth (camera frame, metres)."""

    name: str
    frame: RGBDFrame  # without a mask: the fitter must find the body itself
    mask: np.ndarray  # (H, W) bool, the body's pixels with a depth reading
    camera: Camera
    gt_mesh: trimesh.Trimesh  # the body's surface, camera frame


def render_foreign_view(
    mesh: trimesh.Trimesh, camera: Camera, rng: np.random.Generator, sensor: SensorParams = SensorParams(),
    name: str = "cow",
) -> ForeignView:  # fmt: skip
    """Render ``mesh`` (model frame = world frame, standing in the corridor) from ``camera``.

    The corridor scene, ray caster and sensor model of the single-view cases
    (:func:`goatlab.synth.single_view.render_case`); a camera from
    :func:`goatlab.synth.single_view.single_view_camera` gives their placements.
    """
    view = Raycaster(corridor_scene(mesh)).render(camera)
    depth = simulate_depth(view, rng, sensor)
    frame = RGBDFrame(depth, view.color, camera.intrinsics)
    in_cam = trimesh.Trimesh(camera.to_camera(np.asarray(mesh.vertices)), mesh.faces, process=False)
    return ForeignView(name, frame, goat_mask(view) & (depth > 0), camera, in_cam)
