"""A held-out test goat nobody here made: "Goat+motions" by Pablo444 (CC-BY 4.0), posed by its own
animations.

The file (``goat_pablo444_ccby/scene.gltf`` with ``scene.bin``, from the third-party data folder;
:data:`CREDIT` is the credit its licence asks for) is a low-poly adult goat with horns: one skinned
mesh of 1,460 vertices and 2,336 triangles (one glTF primitive; its vertices are split along texture
seams, 1,188 positions once welded: a closed body with the horns, and two open eye pieces), a 31-joint
skin and 11 animations (``walk``, ``trot``, ``run``, ``idle`` ...), Y up, centimetres.

:func:`load_gltf_goat` reads it (:func:`goatlab.model.gltf_animation.read_animated_skin`) and
:meth:`GltfGoat.posed` poses it at time ``t`` of an animation (linear blend skinning of the file's own
skin), in the model frame (metres, +Z up, +X toward the head, +Y to the left) at a Saanen doe's withers
height (:data:`goatlab.synth.foreign.WITHERS_HEIGHT_M`, 0.72 m), standing on z = 0, the body placed
as :mod:`goatlab.synth.foreign` places the cow. :func:`gltf_goat_cases` renders it in the
single-view corridor (:func:`goatlab.synth.foreign.render_foreign_view`) with its truth.

The rules (on the stored rest pose of the file: standing square, which the ``idle`` animation starts
from within 3 cm):

- **withers height**: :func:`goatlab.synth.foreign.withers_height_m`, the top of the trunk's section
  in the vertical plane through the fore hooves (the same rule as the cow's); the scale makes it 0.72 m;
- **hip height**: the highest top of the trunk's sections (:func:`goatlab.synth.foreign.section_top_height`)
  in five planes evenly from the skin's hip joints (``L_Hip_021``/``R_Hip_025``, mean x) to its root
  spine joint (``Spine_01_01``, the pelvis), the rump between the hip points; 728 mm at that scale;
- **body length**: none. The anatomical one (point of shoulder to pin bone) needs landmarks the file
  does not have: the skin's shoulder joints are not the point of the shoulder and it has no joint at
  the ischium, so no rule here would be more than a guess;
- **horns**: the two texture charts (faces joined through shared file vertices) that hold the
  highest vertex on each side of the midline; 57 file vertices and 85 triangles each (40 welded
  vertices of their own, their base rings shared with the head)."""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np
import trimesh

from goatlab.capture.sim.sensor import SensorParams
from goatlab.capture.frames import write_frame
from goatlab.io.atomic import atomic_write_bytes, atomic_write_text
from goatlab.io.errors import GoatlabInputError
from goatlab.io.meshes import save_mesh
from goatlab.model.gltf_animation import AnimatedSkin, read_animated_skin
from goatlab.synth.foreign import (WITHERS_HEIGHT_M, ForeignView, hoof_points, render_foreign_view,
                                   section_top_height, withers_height_m)  # fmt: skip
from goatlab.synth.single_view import DISTANCES_M, single_view_camera

# The third-party data folder beside the project (``../shared/data``), as the tests find it.
GLTF_GOAT_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "goat_pablo444_ccby"
CREDIT = "Goat+motions by Pablo444, CC-BY 4.0"
# The file read into goatlab's Z-up frame (goatlab.model.gltf: +X the goat's left, -Y the head, +Z up)
# to the model frame (+X head, +Y left, +Z up): a quarter turn about Z, a proper rotation.
_FILE_TO_MODEL = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
_HIP_JOINTS, _PELVIS_JOINT = ("L_Hip_021", "R_Hip_025"), "Spine_01_01"
_HIP_PLANES = 5
# The benchmark's frames: shares of each animation's duration.
CASE_TIMES: dict[str, tuple[float, ...]] = {"walk": (0.0, 0.25, 0.5, 0.75), "idle": (0.0, 0.3, 0.6)}


@dataclasses.dataclass(frozen=True)
class GoatHeights:
    """The truth heights of the goat (metres, above its lowest point, rest pose; see the module)."""

    withers_m: float
    hip_m: float


@dataclasses.dataclass
class GltfGoat:
    """The file's goat, ready to pose in the model frame.

    Attributes:
        skin: the file's skinned mesh, node tree and animations.
        scale: metres per file unit (the withers scale).
        shift: (3,) metres, added after scaling (hooves' fore-aft midpoint at x = 0, midline at
            y = 0, the rest pose's lowest point at z = 0).
        keep: (M,) int64, the file vertex each welded vertex is taken from.
        faces: (F, 3) int64 triangles over the welded vertices (the file's, in its order).
        horn_faces: (F,) bool, the horns' triangles.
        heights: the truth heights.
    """

    skin: AnimatedSkin
    scale: float
    shift: np.ndarray
    keep: np.ndarray
    faces: np.ndarray
    horn_faces: np.ndarray
    heights: GoatHeights

    @property
    def animation_names(self) -> tuple[str, ...]:
        """The file's animation names."""
        return tuple(self.skin.animations)

    def duration(self, animation: str) -> float:
        """Seconds of ``animation`` (a name or its short form, e.g. ``"walk"``)."""
        return self.skin.animation(animation).duration

    def vertices(self, animation: str | None = None, t: float = 0.0) -> np.ndarray:
        """(M, 3) float64 welded vertices, metres, model frame, at time ``t`` (seconds) of ``animation``
        (None: the rest pose); a looping animation's time is taken modulo its duration."""
        if animation is not None:
            t = float(np.mod(t, self.duration(animation)))
        posed = self.skin.pose(animation, t)[self.keep]
        return self.scale * posed @ _FILE_TO_MODEL.T + self.shift

    def posed(self, animation: str | None = None, t: float = 0.0, horns: bool = True) -> trimesh.Trimesh:
        """The goat's surface (metres, model frame) at time ``t`` of ``animation``; ``horns=False``
        leaves the horns out (:meth:`without_horns`)."""
        mesh = trimesh.Trimesh(self.vertices(animation, t), self.faces, process=False)
        return mesh if horns else self.without_horns(mesh)

    def without_horns(self, mesh: trimesh.Trimesh) -> trimesh.Trimesh:
        """``mesh`` (the goat's welded vertices and faces, any frame) without the horns' triangles and
        the vertices only they use, so that a metric over its vertices leaves the horns out too."""
        faces = self.faces[~self.horn_faces]
        used, index = np.unique(faces, return_inverse=True)
        return trimesh.Trimesh(np.asarray(mesh.vertices)[used], index.reshape(faces.shape), process=False)


def _weld(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The file vertex kept for each distinct position (M,) and each file vertex's welded index (N,)."""
    _, keep, index = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    return keep.astype(np.int64), index.reshape(-1).astype(np.int64)


def horn_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) bool: the triangles of the two texture charts that hold the highest vertex on each side
    of the midline (model frame, y > 0 and y < 0), the horns of this file.

    Args:
        vertices: (N, 3) the file's (unwelded) vertices, model frame.
        faces: (F, 3) int over them.

    Raises:
        GoatlabInputError: a chart so found is over a tenth of the mesh (no separate horns).
    """
    charts = trimesh.graph.connected_component_labels(
        trimesh.Trimesh(vertices, faces, process=False).face_adjacency, node_count=len(faces))
    chart_of_vertex = np.full(len(vertices), -1)
    chart_of_vertex[faces.reshape(-1)] = np.repeat(charts, 3)
    used = chart_of_vertex >= 0
    horns = np.zeros(len(faces), dtype=bool)
    for side in (vertices[:, 1] > 0, vertices[:, 1] < 0):
        candidates = np.flatnonzero(side & used)
        top = candidates[np.argmax(vertices[candidates, 2])]
        chart = charts == chart_of_vertex[top]
        if chart.sum() > 0.1 * len(faces):
            raise GoatlabInputError(f"the highest chart on one side has {chart.sum()} of {len(faces)} triangles: no horns")
        horns |= chart
    return horns


def load_gltf_goat(root: str | os.PathLike = GLTF_GOAT_DATA) -> GltfGoat:
    """The Pablo444 goat of ``root/scene.gltf``, scaled and placed (see :class:`GltfGoat` and the module).

    Raises:
        GoatlabInputError: a missing or unreadable file, or a body that does not stand on four hooves.
    """
    skin = read_animated_skin(Path(root) / "scene.gltf")
    keep, weld = _weld(skin.mesh.vertices)
    faces = weld[skin.mesh.faces]
    rest_file = skin.pose() @ _FILE_TO_MODEL.T
    horns = horn_faces(rest_file, skin.mesh.faces)
    unit = trimesh.Trimesh(rest_file[keep], faces, process=False)
    scale = WITHERS_HEIGHT_M / withers_height_m(unit)
    hooves = hoof_points(unit)
    shift = -scale * np.array([0.5 * (hooves.fore[0] + hooves.hind[0]), 0.5 * (rest_file[:, 1].min() + rest_file[:, 1].max()),
                               rest_file[:, 2].min()])  # fmt: skip
    goat = GltfGoat(skin, scale, shift, keep, faces, horns, GoatHeights(0.0, 0.0))
    goat.heights = _heights(goat)
    return goat


def _heights(goat: GltfGoat) -> GoatHeights:
    """The truth heights of the rest pose by the module's rules (metres)."""
    rest = goat.posed()
    names = goat.skin.mesh.joint_names
    for name in (*_HIP_JOINTS, _PELVIS_JOINT):
        if name not in names:
            raise GoatlabInputError(f"the skin has no joint {name!r}: no hip-height rule for it")
    joints = goat.scale * goat.skin.mesh.joint_positions @ _FILE_TO_MODEL.T + goat.shift
    x_hip = float(np.mean([joints[names.index(n), 0] for n in _HIP_JOINTS]))
    x_pelvis = float(joints[names.index(_PELVIS_JOINT), 0])
    hip = max(section_top_height(rest, x) for x in np.linspace(x_hip, x_pelvis, _HIP_PLANES))
    return GoatHeights(withers_height_m(rest), hip)


@dataclasses.dataclass
class GltfGoatCase:
    """One benchmark frame of the goat with its truth.

    Attributes:
        name: e.g. ``"pablo walk 0.25 side"`` (animation, share of its duration, view).
        animation: the animation's short name; ``t``: seconds into it.
        view: the rendered frame (no mask in ``view.frame``), its true mask, camera, and the surface
            with horns in the camera frame (``view.gt_mesh``).
        gt_mesh_no_horns: the surface without the horns (:meth:`GltfGoat.without_horns`), camera frame, metres.
        heights: the truth heights (rest pose).
    """

    name: str
    animation: str
    t: float
    view: ForeignView
    gt_mesh_no_horns: trimesh.Trimesh
    heights: GoatHeights


def gltf_goat_cases(
    goat: GltfGoat, seed: int = 0, views: Sequence[str] = ("side", "oblique"),
    times: Mapping[str, Sequence[float]] = CASE_TIMES, sensor: SensorParams = SensorParams(),
) -> Iterator[GltfGoatCase]:  # fmt: skip
    """The benchmark's frames, deterministically from ``seed``: for each view one camera at a distance
    drawn in :data:`goatlab.synth.single_view.DISTANCES_M` (:func:`~goatlab.synth.single_view.single_view_camera`),
    and for each animation of ``times`` a frame at each share of its duration, rendered with the
    project's sensor model ``sensor``."""
    rng = np.random.default_rng(seed)
    for view in views:
        camera = single_view_camera(view, float(rng.uniform(*DISTANCES_M)), rng)
        for animation, shares in times.items():
            for share in shares:
                t = share * goat.duration(animation)
                mesh = goat.posed(animation, t)
                name = f"pablo {animation} {share:.2f} {view}"
                seen = render_foreign_view(mesh, camera, rng, sensor, name)
                yield GltfGoatCase(name, animation, t, seen, goat.without_horns(seen.gt_mesh), goat.heights)


def write_gltf_goat_case(folder: str | os.PathLike, case: GltfGoatCase) -> Path:
    """A frame folder (:mod:`goatlab.capture.frames`, no ``mask.png``: fitting finds the goat) with
    ``gt/``: ``mesh.ply`` and ``mesh_no_horns.ply`` (camera frame, metres), ``mask.png`` (the true
    mask, 0 / 255) and ``truth.json`` (heights in mm, animation, time, camera, credit). Every file
    is written atomically."""
    out = Path(folder)
    frame = case.view.frame
    write_frame(out, frame.depth, frame.color, frame.intrinsics, keep_previous=False)
    gt = out / "gt"
    gt.mkdir(parents=True, exist_ok=True)
    save_mesh(gt / "mesh.ply", case.view.gt_mesh.vertices, case.view.gt_mesh.faces, keep_previous=False)
    save_mesh(gt / "mesh_no_horns.ply", case.gt_mesh_no_horns.vertices, case.gt_mesh_no_horns.faces, keep_previous=False)
    ok, png = cv2.imencode(".png", case.view.mask.astype(np.uint8) * 255)
    if not ok:
        raise GoatlabInputError(f"{gt / 'mask.png'}: the mask could not be encoded")
    atomic_write_bytes(gt / "mask.png", png.tobytes(), keep_previous=False)
    truth = {"format": "goatlab.gltf-goat-view/1", "name": case.name, "animation": case.animation, "t_s": case.t,
             "withers_height_mm": 1000 * case.heights.withers_m, "hip_height_mm": 1000 * case.heights.hip_m,
             "camera": case.view.camera.to_json(), "credit": CREDIT}  # fmt: skip
    atomic_write_text(gt / "truth.json", json.dumps(truth, indent=1) + "\n", keep_previous=False)
    return out


def gltf_goat_pictures(goat: GltfGoat, out_dir: str | os.PathLike, walk_share: float = 0.25) -> list[Path]:
    """Headless PNGs (:func:`goatlab.render.render`) of the goat at rest and in a walk frame
    (``walk_share`` of the walk's duration), seen from its right (head to the right) and from the
    front quarter, horns darker; the titles credit the model (:data:`CREDIT`).

    Returns:
        The PNG paths: ``gltf_goat_rest.png``, ``gltf_goat_walk.png`` under ``out_dir``.
    """
    from goatlab.render import render

    colors = np.tile([0.93, 0.91, 0.84], (len(goat.keep), 1))
    colors[np.unique(goat.faces[goat.horn_faces])] = [0.45, 0.38, 0.3]
    out = Path(out_dir)
    walk_t = walk_share * goat.duration("walk")
    frames = (("rest", None, 0.0, "side", f"rest pose; {CREDIT}"),
              ("walk", "walk", walk_t, "three_quarter", f"walk, t = {walk_t:.2f} s; {CREDIT}"))  # fmt: skip
    return [render(goat.vertices(animation, t), goat.faces, out / f"gltf_goat_{name}.png", view=view, title=title,
                   colors=colors) for name, animation, t, view, title in frames]  # fmt: skip
