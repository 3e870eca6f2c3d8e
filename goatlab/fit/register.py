"""Registration of the goat model to a fused scan from clicked landmarks (the paper's core).

Stages (:data:`goatlab.fit.stages.REGISTRATION_STAGES`): a similarity from the landmarks (Umeyama),
then pose by linear blend skinning with landmark, two-way scan correspondence, scale, collision and
joint-limit terms, then shape (betas), then a per-vertex displacement field in the rest pose with
Laplacian, edge-length and normal-consistency terms. The displacements live in the rest pose, so the
rest mesh (``rest.ply``) is the exact inverse LBS of the displaced posed mesh.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import open3d as o3d
import torch
import trimesh
from scipy.spatial import cKDTree
from torch import Tensor

from goatlab.eval import metrics as M
from goatlab.fit.fit_dir import FitSource
from goatlab.fit.losses import MeshRegulariser, Pairs, landmark_loss, nearest_pairs, pair_loss, vertex_normals
from goatlab.fit.optimise import UNIT, Callback, FitParams, full_forward, run_stage
from goatlab.fit.priors import CollisionModel, Priors
from goatlab.fit.quality import REGISTRATION_BANDS, grade
from goatlab.fit.result import ModelFit
from goatlab.fit.rigid import Similarity, umeyama
from goatlab.fit.stages import REGISTRATION_STAGES, Stage, check_part_names
from goatlab.io.errors import GoatlabInputError, naming
from goatlab.io.jsonfile import read_json
from goatlab.io.landmark_formats import read_landmark_file
from goatlab.io.landmarks import LandmarkSet
from goatlab.io.meshes import check_goat_sized, load_mesh, load_scan
from goatlab.measure.goat import measure_model_mesh
from goatlab.model.goat_model import GoatModel
from goatlab.threads import torch_threads

MIN_LANDMARKS = 4
MAX_LANDMARK_GAP = 0.03  # metres: a placed landmark further than this from the scan is not on it
SAMPLES = 4000  # correspondences per direction per refresh


@dataclasses.dataclass
class Scan:
    """A scan ready for fitting: points with unit normals (metres) and a KD-tree over them."""

    points: np.ndarray  # (S, 3)
    normals: np.ndarray  # (S, 3)
    tree: cKDTree
    surface: trimesh.Trimesh | np.ndarray  # the triangles when the scan is a mesh, else the points
    source: str

    @classmethod
    def from_geometry(cls, geometry: trimesh.Trimesh | trimesh.PointCloud | np.ndarray, source: str = "scan") -> Scan:
        """From a triangle mesh (vertex normals) or points (normals estimated, oriented outward)."""
        if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
            mesh = geometry
            points = np.asarray(mesh.vertices, float)
            normals = np.asarray(mesh.vertex_normals, float)
            surface: trimesh.Trimesh | np.ndarray = mesh
        else:
            points = np.asarray(geometry.vertices if hasattr(geometry, "vertices") else geometry, float)
            normals = _estimate_normals(points) if len(points) >= 10 else np.zeros_like(points)
            surface = points
        if len(points) < 100 or not np.isfinite(points).all():
            raise GoatlabInputError(f"{source}: the scan is empty or holds non-finite points ({len(points)} points)")
        return cls(points, normals, cKDTree(points), surface, source)


def _estimate_normals(points: np.ndarray) -> np.ndarray:
    """Unit normals (S, 3) of points, oriented away from their centroid (a body is roughly convex)."""
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.03, max_nn=30))
    n = np.asarray(pcd.normals)
    flip = ((points - points.mean(axis=0)) * n).sum(axis=1) < 0
    n[flip] *= -1
    return n


@dataclasses.dataclass(kw_only=True)
class Registration(ModelFit):
    """The result of :func:`register_scan` (metres, the scan's frame for ``posed_vertices``; quality
    graded by :data:`goatlab.fit.quality.REGISTRATION_BANDS`; no ``std``)."""

    initial: Similarity  # the landmarks' similarity (Umeyama) the fit started from


def landmark_targets(landmarks: LandmarkSet, names: Sequence[str], source: str) -> tuple[np.ndarray, np.ndarray]:
    """(L, 3) positions in metres (0 where missing) and (L,) weights of ``names``; checks the count."""
    lms = landmarks.in_units("m")
    unknown = sorted(set(lms.names) - set(names))
    if unknown:
        raise GoatlabInputError(f"{source}: unknown landmark names {unknown}")
    pos, w = lms.positions(names), lms.weights(names)
    w = np.where(np.isfinite(pos).all(axis=1), w, 0.0)
    if (w > 0).sum() < MIN_LANDMARKS:
        raise GoatlabInputError(
            f"{source}: only {int((w > 0).sum())} landmarks are placed; registration needs at least {MIN_LANDMARKS}"
        )
    return np.nan_to_num(pos), w


def initial_alignment(model: GoatModel, targets: np.ndarray, weights: np.ndarray, source: str) -> Similarity:
    """Similarity from the mean goat's landmarks onto the scan's, with a plausibility check."""
    rest = model.data.landmark_positions(model.data.v_template.astype(float))
    sim = umeyama(rest, targets, weights)
    if not 0.5 < sim.scale < 2.0:
        raise GoatlabInputError(
            f"{source}: the landmarks span {sim.scale:.2f} times the mean goat: wrong units, or not a goat"
        )
    return sim


class ScanTerms:
    """The registration's terms for one scan (see :mod:`goatlab.fit.stages` for their units)."""

    def __init__(self, model: GoatModel, scan: Scan, targets: np.ndarray, weights: np.ndarray, log_scale0: float,
                 seed: int = 0) -> None:  # fmt: skip
        self.model, self.scan = model, scan
        dtype = model.v_template.dtype
        self.targets = torch.as_tensor(targets, dtype=dtype)
        self.weights = torch.as_tensor(weights, dtype=dtype)
        self.log_scale0 = log_scale0
        self.rng = np.random.default_rng(seed)
        self.faces = model.faces
        data = model.data
        self.priors = Priors.build(model.joint_names, CollisionModel.of_model(data), dtype, model.shape_prior)
        self.regulariser = MeshRegulariser.build(data.f, data.num_vertices, dtype)
        stiff_names = [str(n) for n in data.part_names]
        self.part_labels = np.asarray(data.part_labels)
        self._stiff_names = stiff_names
        self.s2m: Pairs | None = None
        self.m2s: Pairs | None = None

    def stiffness(self, stage: Stage) -> Tensor:
        """(N, 1) per-vertex multiplier of the Laplacian term (the stage's part_stiffness)."""
        per_part = np.array([stage.part_stiffness.get(n, 1.0) for n in self._stiff_names])
        return torch.as_tensor(per_part[self.part_labels], dtype=self.targets.dtype)[:, None]

    def refresh(self, vertices: Tensor, stage: Stage) -> None:
        """Recompute both directions' correspondences for the current posed mesh (N, 3)."""
        v = vertices.detach()
        n = vertex_normals(v, self.faces).numpy()
        v = v.numpy()
        dtype = self.targets.dtype
        mv = self.rng.choice(len(v), size=min(SAMPLES, len(v)), replace=False)
        qi, ti = nearest_pairs(v[mv], n[mv], self.scan.tree, self.scan.normals, stage.max_distance)
        self.m2s = Pairs.of(mv[qi], self.scan.points[ti], self.scan.normals[ti], dtype)
        sv = self.rng.choice(len(self.scan.points), size=min(SAMPLES, len(self.scan.points)), replace=False)
        qi, ti = nearest_pairs(self.scan.points[sv], self.scan.normals[sv], cKDTree(v), n, stage.max_distance)
        self.s2m = Pairs.of(ti, self.scan.points[sv[qi]], self.scan.normals[sv[qi]], dtype)

    def __call__(self, out, params: FitParams, stage: Stage, refresh: bool) -> dict[str, Tensor]:
        verts = out.vertices[0]
        terms: dict[str, Tensor] = {}
        w = stage.weight
        if w("landmark"):
            terms["landmark"] = landmark_loss(out.landmarks, self.targets, self.weights) / UNIT**2
        if w("scan_to_model") or w("model_to_scan"):
            if refresh or self.s2m is None:
                self.refresh(verts, stage)
            terms["scan_to_model"] = pair_loss(verts, self.s2m, stage.sigma) / UNIT**2
            terms["model_to_scan"] = pair_loss(verts, self.m2s, stage.sigma) / UNIT**2
        if w("scale_to_umeyama"):
            terms["scale_to_umeyama"] = ((params.log_scale - self.log_scale0) ** 2).sum() / UNIT**2
        terms.update(self.priors.terms(stage, params.full_pose(), params.betas, out.vertices, out.joints))
        if w("laplacian") or w("edge") or w("normal"):
            d = params.displacements[0]
            rest = out.v_shaped[0]
            base = rest - d
            stiff = self.stiffness(stage)
            terms["laplacian"] = self.regulariser.laplacian_loss(d, stiff) / UNIT**2
            terms["edge"] = self.regulariser.edge_loss(rest, base) / UNIT**2
            terms["normal"] = self.regulariser.normal_loss(rest, self.faces, base)
        return terms


def register_scan(
    scan: Scan,
    landmarks: LandmarkSet,
    model: GoatModel,
    stages: Sequence[Stage] = REGISTRATION_STAGES,
    callback: Callback | None = None,
    ground_truth: GroundTruth | None = None,
    seed: int = 0,
) -> Registration:
    """Fit the model to a scan.

    Args:
        scan: the fused scan (:meth:`Scan.from_geometry`), metres.
        landmarks: its clicked landmarks; at least 4 placed, unsure ones count half, occluded none.
        model: the goat model (its shape space decides how far the betas reach).
        stages: the coarse-to-fine schedule (a stage file's: :func:`goatlab.fit.stages.read_stage_file`).
        callback: ``(stage, iteration, params)`` for a live view.
        ground_truth: the truth when the scan is synthetic (adds ``gt_*`` metrics).

    Raises:
        GoatlabInputError: too few landmarks, landmarks not on this scan, implausible size, a stage's
            part stiffness for a part the model lacks.
    """
    t0 = time.perf_counter()
    check_part_names(stages, model.data.part_names)
    targets, weights = landmark_targets(landmarks, model.landmark_names, scan.source)
    gap = scan.tree.query(targets[weights > 0], workers=1)[0]
    if np.median(gap) > MAX_LANDMARK_GAP:
        raise GoatlabInputError(
            f"{scan.source}: the landmarks lie {np.median(gap) * 1000:.0f} mm (median) off the scan: "
            "a landmark file of another scan, or other units"
        )
    sim = initial_alignment(model, targets, weights, scan.source)
    params = FitParams.from_similarity(model, sim)
    terms = ScanTerms(model, scan, targets, weights, float(np.log(sim.scale)), seed)
    timings = {"setup": time.perf_counter() - t0}
    logs = []
    forward = full_forward(model)
    for stage in stages:
        logs.append(run_stage(forward, params, stage, terms, callback))
        timings[stage.name] = logs[-1].seconds
    with torch.no_grad():
        out = params.forward(model)
    posed = out.vertices[0].double().numpy()
    rest = (out.v_shaped[0] * params.scale()[0, 0]).double().numpy()
    t1 = time.perf_counter()
    metrics = scan_metrics(scan, posed, model.data.f, out.landmarks[0].double().numpy(), targets, weights)
    if ground_truth is not None:
        metrics.update(ground_truth.metrics(posed, rest, out.joints[0].double().numpy(), model.data.f))
    measurements = measure_model_mesh(model.data, rest)
    timings["metrics"] = time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t0
    return Registration(params=params, posed_vertices=posed, rest_vertices=rest, faces=np.asarray(model.data.f),
                        initial=sim, stages=logs, metrics=metrics, quality=grade(metrics, REGISTRATION_BANDS),
                        timings_s=timings, measurements=measurements, shape_prior=model.shape_prior.name,
                        shape_space=model.data.shape_space_id())  # fmt: skip


def scan_metrics(
    scan: Scan, posed: np.ndarray, faces: np.ndarray, landmarks: np.ndarray, targets: np.ndarray, weights: np.ndarray
) -> dict[str, float]:
    """scan_to_mesh, mesh_to_scan, chamfer (mm), the landmark residual (mm) and the scan's coverage (fraction)."""
    mesh = trimesh.Trimesh(posed, faces, process=False)
    d_scan = M.nearest_distances(scan.points, mesh)
    out = {
        "scan_to_mesh": float(d_scan.mean() * 1000),
        "mesh_to_scan": M.mesh_to_scan(posed, scan.surface),
    }
    out["chamfer"] = 0.5 * (out["scan_to_mesh"] + out["mesh_to_scan"])
    placed = weights > 0
    out["landmark_rms"] = float(np.sqrt((((landmarks - targets)[placed]) ** 2).sum(axis=1).mean()) * 1000)
    out["coverage_20mm"] = float((d_scan < 0.02).mean())
    return out


@dataclasses.dataclass
class GroundTruth:
    """What a synthetic scan's ``gt/`` folder knows: the posed surface, and on the model's topology
    the rest surface and the posed joints."""

    mesh: trimesh.Trimesh
    rest_vertices: np.ndarray | None = None  # (N, 3) metres
    joints: np.ndarray | None = None  # (J, 3) metres, posed

    @classmethod
    def from_dir(cls, gt_dir: str | os.PathLike) -> GroundTruth | None:
        """``gt/`` of the synthetic layout, or None when there is none."""
        g = Path(gt_dir)
        if not (g / "mesh.ply").is_file():
            return None
        rest = load_mesh(g / "rest.ply", units="m").vertices if (g / "rest.ply").is_file() else None
        joints = None
        params = g / "params.json"
        if params.is_file():
            data = read_json(params)
            try:
                joints = np.asarray(data["joints"], dtype=np.float64)
            except (TypeError, KeyError, ValueError):
                raise GoatlabInputError(f"{params}: no 'joints' list of (x, y, z) positions") from None
            if joints.ndim != 2 or joints.shape[1] != 3 or not np.isfinite(joints).all():
                raise GoatlabInputError(
                    f"{params}: 'joints' must be finite (x, y, z) positions, got shape {joints.shape}"
                )
        return cls(load_mesh(g / "mesh.ply", units="m"), rest, joints)

    def metrics(self, posed: np.ndarray, rest: np.ndarray, joints: np.ndarray, faces: np.ndarray) -> dict[str, float]:
        """``gt_`` metrics (mm): the three surface distances to the true surface, the rest-shape
        vertex error and the posed joint error where the truth has them."""
        mesh = trimesh.Trimesh(posed, faces, process=False)
        out = {"gt_scan_to_mesh": M.scan_to_mesh(self.mesh, mesh), "gt_mesh_to_scan": M.mesh_to_scan(posed, self.mesh)}
        out["gt_chamfer"] = 0.5 * (out["gt_scan_to_mesh"] + out["gt_mesh_to_scan"])
        if self.rest_vertices is not None and self.rest_vertices.shape == rest.shape:
            out["gt_rest_vertex_error"] = float(np.linalg.norm(self.rest_vertices - rest, axis=1).mean() * 1000)
        if self.joints is not None and self.joints.shape == joints.shape:
            out["gt_joint_error"] = float(np.linalg.norm(self.joints - joints, axis=1).mean() * 1000)
        return out


def register_files(
    scan_path: str | os.PathLike,
    landmarks_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    model: GoatModel | str | os.PathLike | None = None,
    goat_id: str | None = None,
    frame_id: str | None = None,
    units: str | None = None,
    stages: Sequence[Stage] = REGISTRATION_STAGES,
) -> Registration:
    """Register a scan file with its landmark file and write the fit folder.

    A synthetic scan's ``gt/`` folder beside it adds ground-truth metrics. ``model`` is a loaded
    model, a model file, or None for the shipped one; ``stages`` the schedule (``fit.json`` records it).
    """
    if not isinstance(model, GoatModel):
        model = GoatModel.load(model)
    check_part_names(stages, model.data.part_names)  # here, not in naming() below: not the landmarks' fault
    scan_path = Path(scan_path)
    geometry = load_scan(scan_path, units)
    check_goat_sized(geometry.vertices if isinstance(geometry, trimesh.Trimesh) else geometry, scan_path, units)
    scan = Scan.from_geometry(geometry, str(scan_path))
    truth = GroundTruth.from_dir(scan_path.parent / "gt")
    landmarks = read_landmark_file(landmarks_path)
    with naming(landmarks_path):  # too few landmarks, landmarks of another scan: the file is the user's to fix
        reg = register_scan(scan, landmarks, model, stages, ground_truth=truth)
    reg.write(out_dir, FitSource(str(scan_path), goat_id, frame_id))
    return reg


@functools.lru_cache(maxsize=4)
def _cached_model(path: str | None, breed: str | None) -> GoatModel:
    return GoatModel.load(path, breed=breed)


def register_job(
    out_dir: Path, scan: str, landmarks: str, model: str | None = None, goat_id: str | None = None,
    frame_id: str | None = None, stages: Sequence[Stage] = REGISTRATION_STAGES, breed: str | None = None,
) -> dict:  # fmt: skip
    """One job of a batch (:func:`goatlab.fit.batch.run_batch`): register and write into ``out_dir``.

    Returns the metrics, quality flag and seconds (small, picklable). A worker loads each model once.
    """
    with torch_threads(1):  # one scan per core: a batch parallelises over scans
        reg = register_files(scan, landmarks, out_dir, _cached_model(model, breed), goat_id, frame_id, stages=stages)
    return {"metrics": reg.metrics, "quality": reg.quality["flag"], "seconds": reg.timings_s["total"]}
