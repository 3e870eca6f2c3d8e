"""The single-view energy: the terms of one depth frame against the goat model's vertex subset, on CPU,
without a renderer.

The energy (paper's terms plus what a real sensor needs), all in camera coordinates:

- depth: observed goat points against the model surface that faces the camera (point-to-plane,
  robust), and visible model vertices against the observed points;
- silhouette: model vertices that project where the sensor saw background (farther than the model)
  pay the distance to the mask (a distance transform, sampled bilinearly); the mask's outline pays its
  distance to the model's projected outline. Pixels hidden by a nearer object (a fence bar) cost
  nothing, so occluders do not push the goat away;
- 2D keypoints when given (projected landmarks, confidence-weighted);
- normals of matched points; the ground plane (no vertex below it, hooves drawn to it);
- priors: shape (PCA Mahalanobis), joint limits and a pose norm, and leg/udder collisions.

A differentiable renderer is not needed: silhouette and visibility come from the projected
vertices and the observed depth, about 3 ms a step on a 2,000-vertex subset (:mod:`goatlab.fit.subset`).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor

from goatlab import tolerances as tol
from goatlab.eval.frame_metrics import OCCLUDED_M, quick_tree
from goatlab.fit.losses import Pairs, geman_mcclure, nearest_pairs, pair_loss
from goatlab.fit.observation import Observation
from goatlab.fit.optimise import UNIT, FitParams
from goatlab.fit.priors import CollisionModel, Priors, detail_terms
from goatlab.fit.rig_observation import RigObservation
from goatlab.fit.stages import Stage
from goatlab.fit.subset import SubsetGoat, SubsetOutput, hoof_bottoms

DEPTH_SAMPLES = 1500
CONTOUR_SAMPLES = 400
MIN_FACING_COS = 0.35  # visible vertices seen more obliquely than this are not matched to the depth
BACKGROUND_M = 0.05  # an observation this far behind a vertex shows background through it
SUPPORT_M = 0.015  # a hoof's sole this close to the lowest sole's height bears weight (is drawn to the floor)
GROUND_SIGMA = 0.03  # metres: the robust kernel's scale of a supporting sole's height


@dataclasses.dataclass
class ContourPairs:
    """Outline pixels of the mask paired with the nearest rim vertex of the model."""

    vertex: np.ndarray  # (C,) subset vertex ids
    pixel: Tensor  # (C, 2) the outline pixels (u, v)
    depth: Tensor  # (C,) their depth, metres
    outward: Tensor  # (C, 2) unit, the rim vertex's outward direction in the image


class ViewTerms:
    """What one camera's view adds to the energy: its depth pairs (kept in the fit's frame), silhouette,
    outline and keypoints. The fit's frame is the camera's own for a single view (``rotation`` None)
    and the rig's world for a capture of several cameras (``rotation``, ``translation``: world ->
    camera, ``x_cam = R x + t``)."""

    def __init__(self, obs: Observation, landmark_names: list[str], dtype: torch.dtype, rng: np.random.Generator,
                 rotation: np.ndarray | None = None, translation: np.ndarray | None = None) -> None:  # fmt: skip
        self.obs, self.dtype, self.rng = obs, dtype, rng
        self.rot = None if rotation is None else torch.as_tensor(rotation, dtype=dtype)
        self.rotation = None if rotation is None else np.asarray(rotation, float)
        self.t = None if translation is None else torch.as_tensor(translation, dtype=dtype)
        self.translation = None if translation is None else np.asarray(translation, float)
        self.tree = quick_tree(obs.points)
        # The observed points and normals in the fit's frame (the pairs' targets).
        self.points, self.normals = self.to_fit_frame(obs.points), self.to_fit_frame(obs.normals, False)
        k = obs.intrinsics
        self.f = torch.tensor([k.fx, k.fy], dtype=dtype)
        self.c = torch.tensor([k.cx, k.cy], dtype=dtype)
        h, w = obs.depth.shape
        self.size = torch.tensor([w - 1, h - 1], dtype=dtype)
        self.outside = torch.as_tensor(obs.outside, dtype=dtype)[None, None]
        self.depth = np.nan_to_num(obs.depth, nan=0.0)
        self.kp_model: list[int] = []
        if obs.keypoints is not None:
            kp = obs.keypoints
            idx = {n: i for i, n in enumerate(kp.names)}
            self.kp_model = [landmark_names.index(n) for n in kp.names if n in landmark_names]
            rows = [idx[landmark_names[i]] for i in self.kp_model]
            self.kp_uv = torch.as_tensor(np.array([kp.uv[r] for r in rows]), dtype=dtype)
            self.kp_conf = torch.as_tensor(np.array([kp.confidence[r] for r in rows]), dtype=dtype)
        self.s2m: Pairs | None = None
        self.m2s: Pairs | None = None
        self.contour_pairs: ContourPairs | None = None
        self.background: Tensor | None = None

    def to_fit_frame(self, x: np.ndarray, points: bool = True) -> np.ndarray:
        """(n, 3) camera-frame points (directions, ``points`` False) in the fit's frame."""
        if self.rotation is None:
            return x
        return (x - self.translation) @ self.rotation if points else x @ self.rotation

    def to_camera(self, v: Tensor) -> Tensor:
        """(n, 3) fit-frame points -> camera frame."""
        return v if self.rot is None else v @ self.rot.T + self.t

    def to_camera_np(self, v: np.ndarray, points: bool = True) -> np.ndarray:
        """:meth:`to_camera` on numpy points (directions, ``points`` False)."""
        if self.rotation is None:
            return v
        return v @ self.rotation.T + self.translation if points else v @ self.rotation.T

    def project(self, v: Tensor) -> Tensor:
        """(n, 3) camera points -> (n, 2) pixels."""
        return v[:, :2] / v[:, 2:3].clamp_min(0.1) * self.f + self.c

    def refresh(self, v_fit: np.ndarray, n_fit: np.ndarray, stage: Stage) -> None:
        """Visibility, correspondences and contour pairs for the current pose (vertices and unit
        normals (n, 3), fit frame)."""
        v, n = self.to_camera_np(v_fit), self.to_camera_np(n_fit, False)
        uv = self.project(torch.as_tensor(v, dtype=self.dtype)).numpy()
        h, w = self.depth.shape
        ui = np.clip(np.round(uv[:, 0]).astype(int), 0, w - 1)
        vi = np.clip(np.round(uv[:, 1]).astype(int), 0, h - 1)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
        d_obs = np.where(inside, self.depth[vi, ui], 0.0)
        facing = (n * v).sum(axis=1) < 0
        occluded = (d_obs > 0) & (d_obs < v[:, 2] - OCCLUDED_M)
        visible = facing & ~occluded & inside
        # Vertices over pixels where the sensor saw something farther: background shows through.
        self.background = torch.as_tensor(inside & (d_obs > v[:, 2] + BACKGROUND_M) & ~self.obs.mask[vi, ui],
                                          dtype=self.dtype)  # fmt: skip
        dtype = self.dtype
        vis = np.flatnonzero(visible)
        # Seen edge-on, the sensor has no reading (the edge pixels drop out): such vertices would be
        # pulled inward to the nearest reading and thin the body, so they match nothing.
        view = v / np.linalg.norm(v, axis=1, keepdims=True)
        frontal = np.flatnonzero(visible & ((n * view).sum(axis=1) < -MIN_FACING_COS))
        if len(vis) >= 10:
            qi, ti = nearest_pairs(v[frontal], n[frontal], self.tree, self.obs.normals, stage.max_distance)
            self.m2s = Pairs.of(frontal[qi], self.points[ti], self.normals[ti], dtype)
            sample = self.rng.choice(len(self.obs.points), size=min(DEPTH_SAMPLES, len(self.obs.points)), replace=False)
            qi, ti = nearest_pairs(self.obs.points[sample], self.obs.normals[sample], quick_tree(v[vis]), n[vis],
                                   stage.max_distance)  # fmt: skip
            self.s2m = Pairs.of(vis[ti], self.points[sample[qi]], self.normals[sample[qi]], dtype)
        else:
            self.m2s = self.s2m = Pairs.of(np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)), dtype)
        # The mask's outline against the model's outline (visible vertices seen edge-on), one-sided:
        # the mask ends short of the goat where the sensor left an invalid band at the edge, so an
        # outline pixel inside the model's outline says nothing, one outside it pulls the rim out.
        rim = np.flatnonzero(facing & inside & (np.abs((n * view).sum(axis=1)) < 0.35))
        c = self.obs.contour
        if len(rim) >= 10 and len(c):
            pick = self.rng.choice(len(c), size=min(CONTOUR_SAMPLES, len(c)), replace=False)
            _, nearest = quick_tree(uv[rim]).query(c[pick], workers=1)
            ids = rim[nearest]
            # The rim vertices' outward direction in the image: their normals' projection.
            ahead = self.project(torch.as_tensor(v[ids] + 0.01 * n[ids], dtype=dtype)).numpy() - uv[ids]
            ahead /= np.maximum(np.linalg.norm(ahead, axis=1, keepdims=True), tol.DEGENERATE)
            self.contour_pairs = ContourPairs(ids, torch.as_tensor(c[pick], dtype=dtype),
                                              torch.as_tensor(self.obs.contour_depth[pick], dtype=dtype),
                                              torch.as_tensor(ahead, dtype=dtype))  # fmt: skip
        else:
            self.contour_pairs = None

    def image_terms(self, v_fit: Tensor, landmarks_fit: Tensor, stage: Stage) -> dict[str, Tensor]:
        """The silhouette, outline (``coverage``) and keypoint terms of this view (those the stage weighs)."""
        w = stage.weight
        terms: dict[str, Tensor] = {}
        v = self.to_camera(v_fit)
        uv = self.project(v)
        if w("silhouette"):
            grid = (uv / self.size * 2 - 1)[None, None]  # (1, 1, n, 2) in [-1, 1]
            dist_px = torch.nn.functional.grid_sample(self.outside, grid, align_corners=True)[0, 0, 0]
            dist_m = dist_px * v[:, 2] / self.f.mean()
            terms["silhouette"] = (self.background * dist_m**2).sum() / self.background.sum().clamp_min(1) / UNIT**2
        if w("coverage") and self.contour_pairs is not None:
            cp = self.contour_pairs
            beyond_px = torch.relu(((cp.pixel - uv[torch.as_tensor(cp.vertex)]) * cp.outward).sum(dim=1))
            r_m = beyond_px * cp.depth / self.f.mean()
            terms["coverage"] = geman_mcclure(r_m**2, stage.sigma).mean() / UNIT**2
        if w("keypoints") and self.obs.keypoints is not None and len(self.kp_model):
            lm = self.to_camera(landmarks_fit[self.kp_model])
            r_m = (self.project(lm) - self.kp_uv).norm(dim=1) * lm[:, 2] / self.f.mean()
            robust = (self.kp_conf * geman_mcclure(r_m**2, 2 * stage.sigma)).sum()
            terms["keypoints"] = robust / self.kp_conf.sum().clamp_min(tol.UNIT) / UNIT**2
        return terms


IMAGE_TERMS = ("silhouette", "coverage", "keypoints")  # a view's own (ViewTerms.image_terms), in the loss's order


def concat_pairs(pairs: list[Pairs]) -> Pairs:
    """One :class:`Pairs` of several views' (their mean then weighs every pair alike)."""
    if len(pairs) == 1:
        return pairs[0]
    return Pairs(np.concatenate([p.vertex for p in pairs]), torch.cat([p.target for p in pairs]),
                 torch.cat([p.normal for p in pairs]))  # fmt: skip


class FrameTerms:
    """The terms of one observation (units as :mod:`goatlab.fit.stages`): a single view's
    (:class:`goatlab.fit.observation.Observation`, camera frame) or a rig capture's
    (:class:`goatlab.fit.rig_observation.RigObservation`, world frame), one :class:`ViewTerms` per
    camera. The depth pairs of every view are pooled (``s2m``, ``m2s``: each pair counts alike); the
    silhouette, outline and keypoint terms are each view's mean; the floor and the priors count once."""

    def __init__(self, goat: SubsetGoat, obs: Observation | RigObservation, seed: int = 0) -> None:
        self.goat, self.obs = goat, obs
        model = goat.model
        dtype = model.v_template.dtype
        self.dtype = dtype
        self.rng = np.random.default_rng(seed)
        names = list(model.landmark_names)
        if isinstance(obs, RigObservation):
            self.views = [ViewTerms(v.obs, names, dtype, self.rng, v.rotation, v.translation) for v in obs.views]
        else:
            self.views = [ViewTerms(obs, names, dtype, self.rng)]
        self.n_up = torch.as_tensor(obs.ground.normal, dtype=dtype)
        self.priors = Priors.build(model.joint_names, subset_collisions(goat), dtype, model.shape_prior)
        self.soles = sole_vertices(goat)
        self.s2m: Pairs | None = None
        self.m2s: Pairs | None = None

    @property
    def view_share(self) -> float:
        """Each view's weight in an image term (silhouette, outline, keypoints): their mean over the views."""
        return 1.0 / len(self.views)

    @property
    def tree(self) -> cKDTree:
        """A single view's KD-tree of its points (camera frame)."""
        if len(self.views) > 1:
            raise AttributeError("a rig's points have one KD-tree per view (FrameTerms.views)")
        return self.views[0].tree

    def refresh(self, out: SubsetOutput, stage: Stage) -> None:
        """Visibility, correspondences and contour pairs of every view for the current pose."""
        self.refresh_at(out.vertices[0].detach().numpy().astype(float), out.normals[0].detach().numpy().astype(float),
                        stage)  # fmt: skip

    def refresh_at(self, v: np.ndarray, n: np.ndarray, stage: Stage) -> None:
        """:meth:`refresh` at the subset's vertices ``v`` and unit normals ``n`` (n, 3), fit frame."""
        for view in self.views:
            view.refresh(v, n, stage)
        self.s2m = concat_pairs([view.s2m for view in self.views])
        self.m2s = concat_pairs([view.m2s for view in self.views])

    def __call__(self, out: SubsetOutput, params: FitParams, stage: Stage, refresh: bool) -> dict[str, Tensor]:
        if refresh or self.s2m is None:
            self.refresh(out, stage)
        v = out.vertices[0]
        w = stage.weight
        terms: dict[str, Tensor] = {}
        terms["depth"] = pair_loss(v, self.s2m, stage.sigma) / UNIT**2
        terms["model_to_depth"] = pair_loss(v, self.m2s, stage.sigma) / UNIT**2
        if w("depth_normal") and len(self.s2m.vertex):
            nm = out.normals[0][torch.as_tensor(self.s2m.vertex)]
            terms["depth_normal"] = (1 - (nm * self.s2m.normal).sum(dim=1)).mean()
        per_view = [view.image_terms(v, out.landmarks[0], stage) for view in self.views]
        for key in IMAGE_TERMS:
            values = [t[key] for t in per_view if key in t]
            if values:
                terms[key] = values[0] if len(values) == 1 else torch.stack(values).mean()
        if w("ground"):
            h = v @ self.n_up + float(self.obs.ground.offset)
            soles = torch.stack([h[ids].min() for ids in self.soles])  # each hoof's lowest point
            # Only the hooves the goat stands on are drawn to the floor: a walking goat lifts one or two.
            support = soles.detach() <= soles.detach().min() + SUPPORT_M
            drawn = geman_mcclure(soles[support] ** 2, GROUND_SIGMA).mean()
            terms["ground"] = ((torch.relu(-h) ** 2).mean() + drawn) / UNIT**2
        if w("scale_to_one"):  # size belongs to the shape space; the scale only helps the first placement
            terms["scale_to_one"] = (params.log_scale**2).sum() / UNIT**2
        terms.update(self.priors.terms(stage, params.full_pose(), params.betas, out.vertices, out.joints))
        if (w("detail_size") or w("detail_smooth")) and params.detail.shape[1]:
            terms.update(detail_terms(params.detail, self.goat.model.detail_basis.eigenvalues))
        return terms


@functools.lru_cache(maxsize=4)
def subset_collisions(goat: SubsetGoat) -> CollisionModel:
    """The model's collision capsules with their vertex groups restricted to the subset (cached)."""
    full = CollisionModel.of_model(goat.model.data)
    local = {int(v): i for i, v in enumerate(goat.vertex_ids)}
    return dataclasses.replace(full, vertex_ids=[np.array([local[int(v)] for v in ids if int(v) in local],
                                                          dtype=np.int64) for ids in full.vertex_ids])  # fmt: skip


@functools.lru_cache(maxsize=4)
def sole_vertices(goat: SubsetGoat) -> list[np.ndarray]:
    """Per hoof of :data:`~goatlab.fit.subset.HOOVES`, the subset's indices of its bottom
    (:func:`goatlab.fit.subset.hoof_bottoms`: sole, toe and heel, which the fitting subset holds),
    whose lowest point in a pose is the hoof's: a turned hoof stands on its toe."""
    return [np.flatnonzero(np.isin(goat.vertex_ids, bottom)) for bottom in hoof_bottoms(goat.model)]


def subset_forward(goat: SubsetGoat):
    """``(params, stage) -> SubsetOutput`` for :func:`goatlab.fit.optimise.run_stage`."""

    def forward(params: FitParams, stage: Stage) -> SubsetOutput:
        k = goat.model.num_betas if stage.num_betas is None else stage.num_betas
        detail = params.detail if params.uses_detail() else None
        return goat(params.betas[:, :k], params.full_pose(), params.transl, params.scale(), detail)

    return forward
