"""Build the rigged Saanen template and its initial shape space into a model file, from a seed.

``goatlab template --out goatlab/data/goat_model.npz`` regenerates the shipped model bit-for-bit
(the seed draws the herd whose PCA gives the shape space; the surface itself is deterministic).

Two herd plans (:attr:`TemplateConfig.herd_plan`): ``"saanen"``, the PCA of the paper's 6-18-month
cohort morphed from the template (the space shipped before the wide herd), and ``"wide"``, for which
this module builds the rig with the linearised factor space (:func:`factor_space`) and
:func:`goatlab.synth.wide_space.wide_space_model` learns the shipped space from the wide herd (it
needs the synthetic herd and :mod:`goatlab.fit.shape_space`, layers above this one).
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import trimesh
from threadpoolctl import threadpool_limits

from goatlab.measure import keypoints_from_landmarks
from goatlab.model.lbs import surface_points
from goatlab.model.model_file import ModelData
from goatlab.model.pca import pca_shape_space
from goatlab.model.skeleton import JOINT_NAMES, LANDMARK_NAMES, MEASUREMENT_KEYPOINT_NAMES, PARENTS, PART_NAMES
from goatlab.template.anatomy import ANATOMY_SD, GoatAnatomy, sample_herd
from goatlab.template.body_plan import BodyPlan, body_plan
from goatlab.template.morph import anatomy_directions, correspondence, shape_goat
from goatlab.template.rig import joint_regressor, part_labels, skinning_weights, surface_point
from goatlab.template.surface import decimate, loop_subdivision_matrix, mesh_field, project_to_surface

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class TemplateConfig:
    """Knobs of the build (defaults make the shipped model)."""

    seed: int = 0
    voxel: float = 0.003  # marching-cubes grid, metres
    base_vertices: int = 3600  # before Loop subdivision (the paper: 3,647)
    herd_plan: str = "wide"  # "wide" (the shipped space) or "saanen" (the single-cohort space)
    herd_size: int | None = None  # does behind the space; None: the plan's (HERD_SIZES)
    max_components: int | None = None  # None: the plan's (MAX_COMPONENTS)

    def __post_init__(self) -> None:
        if self.herd_plan not in HERD_PLANS:
            raise ValueError(f"unknown herd plan {self.herd_plan!r}; the plans are {', '.join(HERD_PLANS)}")

    @property
    def does(self) -> int:
        """Does behind the shape space."""
        return HERD_SIZES[self.herd_plan] if self.herd_size is None else self.herd_size

    @property
    def components(self) -> int:
        """The most shape components kept."""
        return MAX_COMPONENTS[self.herd_plan] if self.max_components is None else self.max_components


HERD_PLANS = ("wide", "saanen")
HERD_SIZES = {"wide": 96, "saanen": 120}  # wide: 8 does of each of its 12 training populations
MAX_COMPONENTS = {"wide": 24, "saanen": 20}  # wide: chosen by benchmarks/bench_shape_space.py


def _probe_landmarks(mesh: trimesh.Trimesh, plan: BodyPlan) -> tuple[np.ndarray, np.ndarray]:
    """Cast each landmark's probe ray; returns faces (32,) and barycentric coordinates (32, 3).

    A ray that slips through between two triangles (it can, exactly on an edge of a symmetric mesh)
    is cast again with its direction tilted by a milliradian.
    """
    faces = np.full(len(LANDMARK_NAMES), -1)
    points = np.zeros((len(LANDMARK_NAMES), 3))
    tilt = np.array([1e-3, -7e-4, 5e-4])
    for attempt in range(4):
        todo = np.flatnonzero(faces < 0)
        if len(todo) == 0:
            break
        origins = np.stack([plan.probes[LANDMARK_NAMES[i]].origin for i in todo])
        dirs = np.stack([plan.probes[LANDMARK_NAMES[i]].direction for i in todo]) + attempt * tilt
        loc, ray_idx, tri = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
        faces[todo[ray_idx]] = tri
        points[todo[ray_idx]] = loc
    if (faces < 0).any():
        missed = [LANDMARK_NAMES[i] for i in np.flatnonzero(faces < 0)]
        raise RuntimeError(f"template landmark probes missed the surface: {missed}")
    return faces, surface_point(mesh, faces, points)


def _closest_face_coords(mesh: trimesh.Trimesh, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest surface faces (P,) and barycentric coordinates (P, 3) of points (P, 3): the inverse of
    :func:`goatlab.model.lbs.surface_points`."""
    closest, _, tri = trimesh.proximity.closest_point(mesh, points)
    return tri, surface_point(mesh, tri, closest)


def build_surface(plan: BodyPlan, cfg: TemplateConfig) -> tuple[trimesh.Trimesh, trimesh.Trimesh, object]:
    """The base mesh and its Loop subdivision snapped onto the implicit surface.

    Returns:
        (base mesh, subdivided mesh, sparse subdivision map (N_fine, N_base)).
    """
    fine = mesh_field(plan.primitives, cfg.voxel)
    base = decimate(fine, cfg.base_vertices)
    S, faces = loop_subdivision_matrix(base.faces, len(base.vertices))
    verts = project_to_surface(plan.primitives, S @ base.vertices)
    return base, trimesh.Trimesh(verts, faces, process=False), S


def factor_space(anatomy_dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The linearised factor space: one component per anatomy factor, its +1 SD displacement.

    The rig of the ``"wide"`` plan carries it until the learned space replaces it.

    Args:
        anatomy_dirs: (N, 3, A) metres, :func:`goatlab.template.morph.anatomy_directions`.

    Returns:
        shapedirs (N, 3, A) ordered by RMS displacement, largest first, and shape_std (A,) metres RMS.
    """
    rms = np.sqrt((anatomy_dirs**2).sum(axis=1).mean(axis=0))
    order = np.argsort(-rms, kind="stable")
    return anatomy_dirs[:, :, order], rms[order]


def build_template(cfg: TemplateConfig = TemplateConfig()) -> ModelData:
    """Build the whole model: surface, rig, landmarks, measurement keypoints, shape space.

    Runs single-threaded (BLAS and OpenMP), so the result does not depend on the machine's cores.
    """
    with threadpool_limits(limits=1):
        return _build(cfg)


def _build(cfg: TemplateConfig) -> ModelData:
    plan = body_plan(GoatAnatomy())
    base, mesh, S = build_surface(plan, cfg)
    log.info("surface: base %d vertices, subdivided %d", len(base.vertices), len(mesh.vertices))
    w_base = skinning_weights(plan.primitives, base.vertices, base.faces)
    weights = np.asarray(S @ w_base)
    weights = weights / weights.sum(axis=1, keepdims=True)
    labels = part_labels(plan.primitives, mesh.vertices)
    regressor = joint_regressor(mesh, plan.joint_array())
    lmk_faces, lmk_bary = _probe_landmarks(mesh, plan)
    lmk_pos = surface_points(mesh.vertices, mesh.faces, lmk_faces, lmk_bary)  # the probe hits, from (face, bary)
    kp = keypoints_from_landmarks(mesh, dict(zip(LANDMARK_NAMES, lmk_pos)))
    kp_faces, kp_bary = _closest_face_coords(mesh, np.stack([kp[n] for n in MEASUREMENT_KEYPOINT_NAMES]))

    corr = correspondence(plan.primitives, mesh.vertices)
    anat = anatomy_directions(corr, mesh.vertices)
    if cfg.herd_plan == "saanen":
        rng = np.random.default_rng(cfg.seed)
        herd = sample_herd(cfg.does, rng)
        disp = np.stack([shape_goat(corr, an) - mesh.vertices for an in herd])
        shapedirs, shape_std = pca_shape_space(disp, cfg.components)
        log.info("shape space: %d components from %d does", shapedirs.shape[2], len(herd))
    else:
        shapedirs, shape_std = factor_space(anat)

    f32 = np.float32
    return ModelData(
        v_template=mesh.vertices.astype(f32),
        f=mesh.faces.astype(np.int32),
        shapedirs=shapedirs.astype(f32),
        J_regressor=regressor.astype(f32),
        weights=weights.astype(f32),
        kintree_table=np.stack([np.array(PARENTS), np.arange(len(PARENTS))]).astype(np.int32),
        joint_names=np.array(JOINT_NAMES),
        shape_std=shape_std.astype(f32),
        landmark_names=np.array(LANDMARK_NAMES),
        landmark_faces=lmk_faces.astype(np.int32),
        landmark_bary=lmk_bary.astype(f32),
        keypoint_names=np.array(MEASUREMENT_KEYPOINT_NAMES),
        keypoint_faces=kp_faces.astype(np.int32),
        keypoint_bary=kp_bary.astype(f32),
        part_labels=labels.astype(np.int8),
        part_names=np.array(PART_NAMES),
        extras={
            "anatomy_names": np.array(GoatAnatomy.names()),
            "anatomy_sd": np.array([ANATOMY_SD[n] for n in GoatAnatomy.names()], dtype=f32),
            "anatomy_dirs": anat.astype(f32),
            "template_seed": np.array(cfg.seed),
            "herd_plan": np.array(cfg.herd_plan),
            "base_faces": base.faces.astype(np.int32),
            "base_vertices": base.vertices.astype(f32),
        },
    )
