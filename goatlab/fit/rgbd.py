"""Single-view RGBD fitting: the goat model fitted to one depth frame, on CPU, without a renderer.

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
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import cv2
import numpy as np
import torch
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from torch import Tensor

from goatlab.capture.cameras import Intrinsics
from goatlab.capture.frames import RGBDFrame
from goatlab.capture.ground import GroundPlane, fit_ground_plane
from goatlab.capture.segment import SourceFault, segment_goat
from goatlab.eval import metrics as M
from goatlab.fit.losses import Pairs, geman_mcclure, nearest_pairs, pair_loss, vertex_normals
from goatlab.fit.optimise import UNIT, Callback, FitParams, StageLog, run_stage
from goatlab.fit.priors import CollisionModel, Priors
from goatlab.fit.quality import FRAME_BANDS, grade
from goatlab.fit.result import ModelFit
from goatlab.fit.rigid import Similarity
from goatlab.fit.stages import Stage
from goatlab.fit.subset import SubsetGoat, SubsetOutput, spread_vertices
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.goat import measure_model_mesh
from goatlab.measure.measurements import MEASUREMENT_KEYS, Measurements
from goatlab.model.goat_model import GoatModel

if TYPE_CHECKING:
    from goatlab.fit.keypoints2d import Keypoints2D

SUBSET_VERTICES = 2000
DEPTH_SAMPLES = 1500
CONTOUR_SAMPLES = 400
OCCLUDED_M = 0.03  # a vertex this far behind the observed surface is hidden by something in front
MIN_FACING_COS = 0.35  # visible vertices seen more obliquely than this are not matched to the depth
BACKGROUND_M = 0.05  # an observation this far behind a vertex shows background through it
HOOVES = ("fore_hoof_l", "fore_hoof_r", "hind_hoof_l", "hind_hoof_r")
SOLE_M = 0.006  # vertices this close to a hoof's lowest point in the rest pose form its sole
SUPPORT_M = 0.015  # a hoof's sole this close to the lowest sole's height bears weight (is drawn to the floor)
GROUND_SIGMA = 0.03  # metres: the robust kernel's scale of a supporting sole's height


@dataclasses.dataclass
class Observation:
    """One frame prepared for fitting (camera frame, metres)."""

    intrinsics: Intrinsics
    depth: np.ndarray  # (H, W) metres, NaN = no reading
    mask: np.ndarray  # (H, W) bool, the goat
    points: np.ndarray  # (P, 3) the goat's observed points
    normals: np.ndarray  # (P, 3) their unit normals, facing the camera
    ground: GroundPlane
    keypoints: Keypoints2D | None = None
    outside: np.ndarray = dataclasses.field(init=False)  # (H, W) pixels from each pixel to where the goat may be
    contour: np.ndarray = dataclasses.field(init=False)  # (C, 2) (u, v) pixels of the mask's outline
    contour_depth: np.ndarray = dataclasses.field(init=False)  # (C,) metres

    def __post_init__(self) -> None:
        m = self.mask.astype(np.uint8)
        self.outside = cv2.distanceTransform(1 - maybe_goat(self.mask, self.depth), cv2.DIST_L2, 5).astype(np.float32)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        c = np.concatenate([x[:, 0] for x in contours]) if contours else np.zeros((0, 2), int)
        d = self.depth[c[:, 1], c[:, 0]] if len(c) else np.zeros(0)
        ok = np.isfinite(d)
        self.contour, self.contour_depth = c[ok].astype(float), d[ok]


EDGE_BAND_PX = 12  # pixels without a reading this close to the goat's mask may be goat (see maybe_goat)


def maybe_goat(mask: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(H, W) uint8: 1 where the goat may be: its mask, the pixels without a reading within
    :data:`EDGE_BAND_PX` of it, and one pixel beyond both (flying pixels at the edge, and rounding).

    The silhouette term pushes a model vertex only as far as this region. Pushing it to the mask
    itself shrank the goat: its rim, seen edge-on, returns too little light and drops out (up to 3
    px, measured on the simulator), and where a fence bar crosses the goat, the invalid band at the
    bar's edge lies on the goat. A tolerance of 12 px fitted better than 3 px on the benchmark's
    frames (true chamfer 5.8 against 7.3 mm, 18 frames of 3 does).
    """
    m = mask.astype(np.uint8)
    near = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * EDGE_BAND_PX + 1,) * 2))
    maybe = m | (near & ~np.isfinite(depth)).astype(np.uint8)
    return cv2.dilate(maybe, np.ones((3, 3), np.uint8))


def observation(
    frame: RGBDFrame, mask: np.ndarray, ground: GroundPlane, keypoints: Keypoints2D | None = None,
    xyz: np.ndarray | None = None,
) -> Observation:
    """The goat's points and normals from a frame and its goat mask (H, W); ``xyz`` (H, W, 3) is the
    frame's back-projection when the caller has it."""
    depth = frame.depth_m
    rows, cols = np.nonzero(mask & np.isfinite(depth))
    if xyz is None:
        xyz = frame.intrinsics.unproject(np.nan_to_num(depth, nan=0.0))
    normals = pixel_normals(xyz, rows, cols)
    ok = np.isfinite(normals).all(axis=1)
    if ok.sum() < 200:
        raise GoatlabInputError(f"the goat shows only {int(ok.sum())} depth pixels: too few to fit")
    return Observation(frame.intrinsics, depth, mask & np.isfinite(depth), xyz[rows[ok], cols[ok]], normals[ok],
                       ground, keypoints)  # fmt: skip


def observe(frame: RGBDFrame, keypoints: Keypoints2D | None = None) -> Observation:
    """Find the goat and the floor in a frame (the frame's mask when it has one) and prepare it.

    Raises:
        GoatlabInputError (its subclasses in :mod:`goatlab.capture.segment`): no depth, wrong
            intrinsics, no floor, no goat in view, a person in view.
    """
    if frame.mask is None:
        seg = segment_goat(frame.depth, frame.intrinsics)
        mask, ground = seg.mask, seg.ground
    else:
        xyz = frame.intrinsics.unproject(frame.depth * 1e-3)
        mask = frame.mask
        ground = fit_ground_plane(xyz[(frame.depth > 0) & ~mask])
    return observation(frame, mask, ground, keypoints)


TRACK_WINDOW_M = 0.12  # tracking keeps pixels this close in depth to the last fit's surface
TRACK_MARGIN_PX = 12  # ... and this close to its outline
WINDOW_VERTEX_STEP = 4  # the last fit's vertices (7 mm apart) that draw its window: about 3 px apart at 2.5 m
OPEN_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def observe_tracked(frame: RGBDFrame, last: RGBDFit, keypoints: Keypoints2D | None = None) -> Observation:
    """The goat of the next frame found from the last fit, without segmenting the whole image.

    Keeps the pixels above the last frame's floor whose depth lies within :data:`TRACK_WINDOW_M` of
    the last fitted surface (its z-buffer, spread by :data:`TRACK_MARGIN_PX`): fences in front and
    walls behind fall outside the window. About 10 ms where :func:`observe` takes about 70 ms.
    Assumes the camera did not move (a fixed mount); a moved camera loses track and the next cold
    fit (:func:`observe`) finds the floor again.

    The observation covers a window of the frame around the last fit (:func:`tracking_window`), its
    intrinsics' principal point moved to match: the image work scales with the goat, not the sensor.
    """
    # Every WINDOW_VERTEX_STEP-th vertex is enough for the window and the z-buffers spread by the margin.
    surface = last.posed_vertices[::WINDOW_VERTEX_STEP]
    frame, keypoints = tracking_window(frame, surface, keypoints)
    k = frame.intrinsics
    h, w = frame.depth.shape
    size = 2 * TRACK_MARGIN_PX + 1
    znear = ndimage.minimum_filter(zbuffer(k, surface, (h, w)), size=size)
    zfar = ndimage.maximum_filter(zbuffer(k, surface, (h, w), far=True), size=size)
    depth = frame.depth_m
    xyz = k.unproject(np.nan_to_num(depth, nan=0.0))
    with np.errstate(invalid="ignore"):
        mask = (depth > znear - TRACK_WINDOW_M) & (depth < zfar + TRACK_WINDOW_M)
        mask &= last.ground.height(xyz) > 0.02
    # cv2's opening: a tenth of scipy's time (2 ms) for the same 3 x 3 cross
    mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, OPEN_CROSS).astype(bool)
    return observation(frame, mask, last.ground, keypoints, xyz)


WINDOW_MARGIN_PX = 48  # the tracking window reaches this far past the last fit's outline


def tracking_window(
    frame: RGBDFrame, vertices: np.ndarray, keypoints: Keypoints2D | None = None, margin_px: int = WINDOW_MARGIN_PX,
) -> tuple[RGBDFrame, Keypoints2D | None]:  # fmt: skip
    """The part of ``frame`` within ``margin_px`` of where ``vertices`` (N, 3, camera frame) project,
    as a frame of its own: the image cropped, the principal point shifted by the crop's corner (the
    same camera-frame points), ``keypoints`` shifted with it. The whole frame when they project
    nowhere in it."""
    uv = frame.intrinsics.project(vertices)
    uv = uv[np.isfinite(uv).all(axis=1)]
    h, w = frame.depth.shape
    if not len(uv):
        return frame, keypoints
    x0, y0 = (np.floor(uv.min(axis=0)) - margin_px).astype(int).clip(0, [w - 1, h - 1])
    x1, y1 = (np.ceil(uv.max(axis=0)) + margin_px + 1).astype(int).clip([x0 + 1, y0 + 1], [w, h])
    k = frame.intrinsics
    crop = dataclasses.replace(k, width=int(x1 - x0), height=int(y1 - y0), cx=k.cx - x0, cy=k.cy - y0)
    window = RGBDFrame(frame.depth[y0:y1, x0:x1], frame.color[y0:y1, x0:x1], crop,
                       None if frame.mask is None else frame.mask[y0:y1, x0:x1])  # fmt: skip
    if keypoints is not None:
        keypoints = dataclasses.replace(keypoints, uv=keypoints.uv - np.array([x0, y0], float))
    return window, keypoints


def zbuffer(intrinsics: Intrinsics, vertices: np.ndarray, shape: tuple[int, int], far: bool = False) -> np.ndarray:
    """(H, W) nearest (``far``: farthest) depth of the projected vertices per pixel; inf (-inf) elsewhere."""
    uv = intrinsics.project(vertices)
    h, w = shape
    ok = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    idx = (uv[ok, 1].astype(int), uv[ok, 0].astype(int))
    if far:
        z = np.full(shape, -np.inf)
        np.maximum.at(z, idx, vertices[ok, 2])
    else:
        z = np.full(shape, np.inf)
        np.minimum.at(z, idx, vertices[ok, 2])
    return z


def pixel_normals(xyz: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(P, 3) unit normals, facing the camera, at pixels (rows, cols) of an organised point image
    (H, W, 3) from central differences; NaN at gaps and on the image border."""
    h, w, _ = xyz.shape
    r = np.clip(rows, 1, h - 2)
    c = np.clip(cols, 1, w - 2)
    flat, i = xyz.reshape(-1, 3), r * w + c  # flat indices and the cross product written out: a
    dx = flat[i + 1] - flat[i - 1]  # third less time than 2-D indexing and np.cross (a tracked frame's)
    dy = flat[i + w] - flat[i - w]
    n = np.empty_like(dx)
    n[:, 0] = dx[:, 1] * dy[:, 2] - dx[:, 2] * dy[:, 1]
    n[:, 1] = dx[:, 2] * dy[:, 0] - dx[:, 0] * dy[:, 2]
    n[:, 2] = dx[:, 0] * dy[:, 1] - dx[:, 1] * dy[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        n /= np.sqrt((n * n).sum(axis=1))[:, None]
    n[(rows != r) | (cols != c)] = np.nan
    flip = (n * flat[rows * w + cols]).sum(axis=1) > 0
    n[flip] *= -1
    return n


@dataclasses.dataclass
class ContourPairs:
    """Outline pixels of the mask paired with the nearest rim vertex of the model."""

    vertex: np.ndarray  # (C,) subset vertex ids
    pixel: Tensor  # (C, 2) the outline pixels (u, v)
    depth: Tensor  # (C,) their depth, metres
    outward: Tensor  # (C, 2) unit, the rim vertex's outward direction in the image


class FrameTerms:
    """The single-view terms for one observation (units as :mod:`goatlab.fit.stages`)."""

    def __init__(self, goat: SubsetGoat, obs: Observation, seed: int = 0) -> None:
        self.goat, self.obs = goat, obs
        model = goat.model
        dtype = model.v_template.dtype
        self.dtype = dtype
        self.rng = np.random.default_rng(seed)
        self.tree = cKDTree(obs.points)
        k = obs.intrinsics
        self.f = torch.tensor([k.fx, k.fy], dtype=dtype)
        self.c = torch.tensor([k.cx, k.cy], dtype=dtype)
        h, w = obs.depth.shape
        self.size = torch.tensor([w - 1, h - 1], dtype=dtype)
        self.outside = torch.as_tensor(obs.outside, dtype=dtype)[None, None]
        self.depth = np.nan_to_num(obs.depth, nan=0.0)
        self.n_up = torch.as_tensor(obs.ground.normal, dtype=dtype)
        self.priors = Priors.build(model.joint_names, subset_collisions(goat), dtype)
        self.soles = sole_vertices(goat)
        if obs.keypoints is not None:
            kp = obs.keypoints
            idx = {n: i for i, n in enumerate(kp.names)}
            self.kp_model = [model.landmark_names.index(n) for n in kp.names if n in model.landmark_names]
            rows = [idx[model.landmark_names[i]] for i in self.kp_model]
            self.kp_uv = torch.as_tensor(np.array([kp.uv[r] for r in rows]), dtype=dtype)
            self.kp_conf = torch.as_tensor(np.array([kp.confidence[r] for r in rows]), dtype=dtype)
        self.s2m: Pairs | None = None
        self.m2s: Pairs | None = None
        self.contour_pairs: ContourPairs | None = None
        self.background: Tensor | None = None

    def project(self, v: Tensor) -> Tensor:
        """(n, 3) camera points -> (n, 2) pixels."""
        return v[:, :2] / v[:, 2:3].clamp_min(0.1) * self.f + self.c

    def refresh(self, out: SubsetOutput, stage: Stage) -> None:
        """Visibility, correspondences and contour pairs for the current pose."""
        v = out.vertices[0].detach().numpy().astype(float)
        n = out.normals[0].detach().numpy().astype(float)
        uv = self.project(out.vertices[0].detach()).numpy()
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
            self.m2s = Pairs.of(frontal[qi], self.obs.points[ti], self.obs.normals[ti], dtype)
            sample = self.rng.choice(len(self.obs.points), size=min(DEPTH_SAMPLES, len(self.obs.points)), replace=False)
            qi, ti = nearest_pairs(self.obs.points[sample], self.obs.normals[sample], cKDTree(v[vis]), n[vis],
                                   stage.max_distance)  # fmt: skip
            self.s2m = Pairs.of(vis[ti], self.obs.points[sample[qi]], self.obs.normals[sample[qi]], dtype)
        else:
            self.m2s = self.s2m = Pairs.of(np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)), dtype)
        # The mask's outline against the model's outline (visible vertices seen edge-on), one-sided:
        # the mask ends short of the goat where the sensor left an invalid band at the edge, so an
        # outline pixel inside the model's outline says nothing, one outside it pulls the rim out.
        rim = np.flatnonzero(facing & inside & (np.abs((n * view).sum(axis=1)) < 0.35))
        c = self.obs.contour
        if len(rim) >= 10 and len(c):
            pick = self.rng.choice(len(c), size=min(CONTOUR_SAMPLES, len(c)), replace=False)
            _, nearest = cKDTree(uv[rim]).query(c[pick], workers=1)
            ids = rim[nearest]
            # The rim vertices' outward direction in the image: their normals' projection.
            ahead = self.project(torch.as_tensor(v[ids] + 0.01 * n[ids], dtype=dtype)).numpy() - uv[ids]
            ahead /= np.maximum(np.linalg.norm(ahead, axis=1, keepdims=True), 1e-9)
            self.contour_pairs = ContourPairs(ids, torch.as_tensor(c[pick], dtype=dtype),
                                              torch.as_tensor(self.obs.contour_depth[pick], dtype=dtype),
                                              torch.as_tensor(ahead, dtype=dtype))  # fmt: skip
        else:
            self.contour_pairs = None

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
            lm = out.landmarks[0][self.kp_model]
            r_m = (self.project(lm) - self.kp_uv).norm(dim=1) * lm[:, 2] / self.f.mean()
            robust = (self.kp_conf * geman_mcclure(r_m**2, 2 * stage.sigma)).sum()
            terms["keypoints"] = robust / self.kp_conf.sum().clamp_min(1e-6) / UNIT**2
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
    """Per hoof joint of :data:`HOOVES`, the subset vertices of its sole (lowest in the rest pose)."""
    names = goat.model.joint_names
    dominant = goat.weights.argmax(dim=1).numpy()
    z = goat.v_template[:, 2].numpy()
    out = []
    for name in HOOVES:
        ids = np.flatnonzero(dominant == names.index(name))
        out.append(ids[z[ids] <= z[ids].min() + SOLE_M])
    return out


def subset_forward(goat: SubsetGoat):
    """``(params, stage) -> SubsetOutput`` for :func:`goatlab.fit.optimise.run_stage`."""

    def forward(params: FitParams, stage: Stage) -> SubsetOutput:
        k = goat.model.num_betas if stage.num_betas is None else stage.num_betas
        return goat(params.betas[:, :k], params.full_pose(), params.transl, params.scale())

    return forward


# Cold fit: place (from the heading the outline gives, more when unsure: FrameFitter.place), then
# pose, then shape. Tracking: one short stage warm-started from the previous frame. Weights tuned on
# synthetic frames (benchmarks/bench_rgbd.py);
# the paper's single-view weights (silhouette 0.1, keypoints 0.02, depth 0.002, normal 0.002,
# regularisation 0.01) are relative to its own units and renderer.
FRAME_DATA_WEIGHTS = {"depth": 1.0, "model_to_depth": 1.0, "depth_normal": 0.2, "silhouette": 1.0, "coverage": 0.5,
         "keypoints": 0.5, "ground": 1.0, "collision": 10.0, "pose_limits": 100.0}  # fmt: skip
RGBD_STAGES: tuple[Stage, ...] = (
    Stage("place", ("orient", "transl", "scale"), {**FRAME_DATA_WEIGHTS, "pose_l2": 1.0, "shape": 0.1},
          lr=0.03, max_iters=25, patience=8, match_every=5, max_distance=0.25, sigma=0.05, num_betas=0),
    Stage("pose", ("orient", "transl", "scale", "pose", "betas"), {**FRAME_DATA_WEIGHTS, "pose_l2": 0.5, "shape": 0.1},
          lr=0.015, max_iters=80, patience=10, match_every=5, max_distance=0.1, sigma=0.03, num_betas=4),
    Stage("shape", ("orient", "transl", "scale", "pose", "betas"), {**FRAME_DATA_WEIGHTS, "pose_l2": 0.3, "shape": 0.02},
          lr=0.008, max_iters=80, patience=10, match_every=5, max_distance=0.05, sigma=0.015),
)  # fmt: skip
TRACK_ITERS = 3  # Gauss-Newton steps a tracking step may take (TRACK_STAGE, below)
# Tracking frees the pose alone: the shape (betas, scale) stays the cold fit's, so the measurements of
# a tracked frame need no measuring (FrameFitter.track_step), and the joint shape fit over the
# sequence's keyframes (goatlab.fit.joint) refines it. The pose is solved by Gauss-Newton
# (goatlab.fit.gauss_newton), up to TRACK_ITERS steps, stopping once the loss is settled
# (gauss_newton.SETTLED_LOSS). Measured (benchmarks/bench_live.py): on the shipped walk one step
# gave a chamfer of 4.8 mm in 22 ms where Adam's ten iterations gave 5.9 mm in 110 ms; on the
# synthetic walks the steps after the first cut the error against the truth from 7.3 to 6.4 mm and
# the recoveries from 6.7 to 0.8 per 100 frames.
TRACK_STAGE = Stage("track", ("orient", "transl", "pose"), {**FRAME_DATA_WEIGHTS, "pose_l2": 0.3, "shape": 0.02},
                    max_iters=TRACK_ITERS, match_every=1, max_distance=0.08, sigma=0.02,
                    solver="gauss_newton")  # fmt: skip
TRACK_SUBSET_VERTICES = SUBSET_VERTICES  # measured: 800 vertices were ~20 % faster a step and tracked 1 mm worse
# Recovery of a lost track (FrameFitter.recover): the last good pose turned by each of these about
# the floor's normal, placed by position and heading alone.
RECOVER_TURNS_DEG = (0.0, 30.0, -30.0)
# ... the turns tried only when the unturned pose's recovery loss is over this: on the benchmark's
# synthetic walks the unturned pose won all 8 recoveries with a loss of 1.7-7.8, the turned ones
# reached 19.6-35.8.
RECOVER_LOSS_SUSPECT = 12.0
RECOVER_STAGE = Stage("recover", ("orient", "transl"), {**FRAME_DATA_WEIGHTS, "pose_l2": 0.3, "shape": 0.02},
                      lr=0.02, max_iters=15, patience=5, match_every=5, max_distance=0.25, sigma=0.05)  # fmt: skip


HEADINGS_DEG = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)  # the placement's search, about the main axis


def run_frame_stage(
    goat: SubsetGoat, forward, params: FitParams, stage: Stage, terms: FrameTerms, callback: Callback | None = None
) -> StageLog:  # fmt: skip
    """One stage of a single-view fit on ``goat``'s subset, by the stage's solver (Adam:
    :func:`goatlab.fit.optimise.run_stage`; Gauss-Newton: :func:`goatlab.fit.gauss_newton.run_gauss_newton`)."""
    if stage.solver == "gauss_newton":
        from goatlab.fit.gauss_newton import run_gauss_newton  # it builds on this module's terms

        return run_gauss_newton(goat, forward, params, stage, terms, callback)
    return run_stage(forward, params, stage, terms, callback)


def single_view_stages(stages: Sequence[Stage], source: str = "stages") -> tuple[tuple[Stage, ...], Stage]:
    """The cold stages and the tracking stage that a stage file gives a :class:`FrameFitter`.

    A stage named ``track`` (:data:`TRACK_STAGE`'s name) replaces the tracking stage; the others, in
    their order, replace the cold stages (:data:`RGBD_STAGES`; the first places the goat,
    :meth:`FrameFitter.place`). What the file does not give keeps its default: a file of a ``track`` stage
    alone changes tracking only, a file without one keeps :data:`TRACK_STAGE`.

    Raises:
        GoatlabInputError: naming ``source``: one cold stage only (a cold fit needs a placing stage
            and at least one after it; a one-stage fit would read as a tracking step).
    """
    track = next((s for s in stages if s.name == TRACK_STAGE.name), TRACK_STAGE)
    cold = tuple(s for s in stages if s.name != TRACK_STAGE.name) or RGBD_STAGES
    if len(cold) < 2:
        raise GoatlabInputError(f"{source}: one cold stage ({cold[0].name!r}); a single-view fit needs two at least "
                                f"(the first places the goat from {len(HEADINGS_DEG)} headings), or none to keep "
                                f"the default ones ({', '.join(s.name for s in RGBD_STAGES)})")  # fmt: skip
    return cold, track


def main_axis(obs: Observation) -> np.ndarray:
    """(3,) unit, horizontal (in the ground plane), camera frame: the main axis of the goat's points
    seen from above (their first principal direction), of arbitrary sign."""
    up = obs.ground.normal
    flat = obs.points - np.outer(obs.ground.height(obs.points), up)
    axis = np.linalg.svd(flat - flat.mean(axis=0), full_matrices=False)[2][0]
    axis = axis - (axis @ up) * up
    return axis / np.linalg.norm(axis)


LEG_FRACTION = 0.3  # points lower than this share of the goat's height (95th percentile) are legs
END_QUANTILE = 0.02  # the extent of the body and of the legs along the axis, robust to stray points
# The head's overhang past the forelegs beats the rump's past the hind legs by this much at least,
# or the fast placement also tries the other way round. On the benchmark's 84 cold goat frames (see
# PLACE_LOSS_SUSPECT) the guessed end was the eight-heading search's in 83; the larger overhang less
# the smaller was 0.01-0.45 m, median 0.25 m, under 0.08 m in 4 frames.
OVERHANG_MARGIN_M = 0.08


@dataclasses.dataclass(frozen=True)
class HeadingGuess:
    """Which way along the main axis the goat faces, from its outline (metres, camera frame).

    The head and neck reach well past the forelegs, the rump only a little past the hind legs: the
    end of the axis whose body overhangs its legs more is the head's.

    Attributes:
        axis: (3,) unit, horizontal: the main axis (:func:`main_axis`) turned toward the guessed head.
        overhang_m: how far the body reaches past the legs at the guessed head end and at the other.
    """

    axis: np.ndarray
    overhang_m: tuple[float, float]

    @property
    def margin_m(self) -> float:
        """The head end's overhang less the tail end's."""
        return self.overhang_m[0] - self.overhang_m[1]

    @property
    def confident(self) -> bool:
        """The ends differ by :data:`OVERHANG_MARGIN_M` or more."""
        return self.margin_m >= OVERHANG_MARGIN_M


def guess_heading(obs: Observation) -> HeadingGuess:
    """The goat's facing along its main axis, from how far the body overhangs the legs at each end
    (:class:`HeadingGuess`). A view with too few leg points (legs hidden) gives a zero margin: not
    confident."""
    axis = main_axis(obs)
    h = obs.ground.height(obs.points)
    s = (obs.points - obs.points.mean(axis=0)) @ axis
    legs = h < LEG_FRACTION * np.quantile(h, 0.95)
    if legs.sum() < 20:
        return HeadingGuess(axis, (0.0, 0.0))
    lo, hi = np.quantile(s, [END_QUANTILE, 1 - END_QUANTILE])
    legs_lo, legs_hi = np.quantile(s[legs], [END_QUANTILE, 1 - END_QUANTILE])
    ahead, behind = float(hi - legs_hi), float(legs_lo - lo)
    return HeadingGuess(axis, (ahead, behind)) if ahead >= behind else HeadingGuess(-axis, (behind, ahead))


def initial_params(model: GoatModel, obs: Observation, heading_deg: float, axis: np.ndarray | None = None) -> FitParams:
    """The mean goat standing on the ground plane, its head turned ``heading_deg`` from ``axis``
    ((3,) unit, horizontal; default the points' main axis, :func:`main_axis`), its body centre half a
    body width behind the seen surface's centre, away from the camera."""
    up = obs.ground.normal
    pts = obs.points
    flat = pts - np.outer(obs.ground.height(pts), up)
    axis = main_axis(obs) if axis is None else axis
    a = np.radians(heading_deg)
    x = np.cos(a) * axis + np.sin(a) * np.cross(up, axis)
    y = np.cross(up, x)
    rot = np.stack([x, y, up], axis=1)  # model -> camera
    v = model.data.v_template.astype(float)
    toward = flat.mean(axis=0) - (flat.mean(axis=0) @ up) * up  # horizontal, camera -> goat
    target = flat.mean(axis=0) + 0.11 * toward / max(np.linalg.norm(toward), 1e-9)
    anchor = np.array([0.5 * (v[:, 0].min() + v[:, 0].max()), 0.0, v[:, 2].min()])
    return FitParams.from_similarity(model, Similarity(rot, target - rot @ anchor, 1.0))


@dataclasses.dataclass(kw_only=True)
class RGBDFit(ModelFit):
    """A single-view fit (metres; ``posed_vertices`` in the camera frame; quality graded by
    :data:`goatlab.fit.quality.FRAME_BANDS`; ``std`` the per-measure posterior standard deviation, mm,
    NaN for quick fits). ``fit.json``'s quality carries the ground plane."""

    ground: GroundPlane
    centroid: np.ndarray  # (3,) mean of the frame's goat points, camera frame: a warm start from this
    # fit shifts by how far the next frame's goat moved from here
    heading: dict | None = None  # how a cold fit chose its heading (Placed.summary); None: tracked

    def extra_quality(self) -> dict:
        """The floor; the camera's pose recovered from it, and the placement benchmark's warnings
        about measuring from there (:mod:`goatlab.fit.placement`)."""
        from goatlab.fit.placement import camera_pose, placement_warnings  # it reads RGBDFit

        pose = camera_pose(self)
        out = {"ground": {"normal": self.ground.normal.tolist(), "offset": float(self.ground.offset)},
               "camera": {**dataclasses.asdict(pose), "placement": pose.placement()},
               "warnings": placement_warnings(pose)}  # fmt: skip
        if self.heading is not None:
            out["heading"] = self.heading
        return out


# Per-measure error of single-frame fits that the posterior does not see (the unseen far side,
# detail outside the shape space), added in quadrature: the RMS error of 18 cold single-frame fits
# of 3 in-family does (standing, walking, head lowering; side and oblique at 1.5-2.5 m; herd seed 7,
# which the benchmark's default seed does not draw). Re-measure after changing the fit.
MODEL_ERROR_MM = {"body_length": 10.5, "body_height": 6.0, "hip_height": 10.5, "chest_width": 16.5,
                  "hip_width": 17.5, "chest_girth": 28.5}  # fmt: skip
TYPICAL_CHAMFER_MM = 3.6  # the observed chamfer of those fits (median; 90th percentile 4.8 mm)


# The fast placement's fallbacks (FrameFitter.place), from the placing stage's loss on the benchmark's
# 84 cold goat frames (the shipped walk, in family, breeds, placements; benchmarks/bench_cold.py): from the
# right end 1.6-7.6 for adult does (up to 12.3 for kids, whom the mean goat fits worse), from the wrong
# end 12.5 or more; the wrong end's loss 1.9 times the right end's or more, but for one rear-quarter
# view (1.35 times: the eight-heading search's case). The other end is tried over PLACE_LOSS_SUSPECT;
# every heading where both ends are over PLACE_LOSS_SEARCH (no right-way placement was) or alike.
PLACE_LOSS_SUSPECT = 9.0
PLACE_LOSS_SEARCH = 15.0
AMBIGUOUS_RATIO = 1.5


@dataclasses.dataclass
class Placed:
    """What :meth:`FrameFitter.place` did: each heading's placing stage ``(log, params, heading_deg)``
    (headings relative to ``guess.axis``, or to the main axis without a guess), how the heading was
    chosen (``"outline"``: the guess alone; ``"both ends"``; ``"search"``: every heading) and why."""

    tries: list[tuple[StageLog, FitParams, float]]
    method: str
    why: str
    guess: HeadingGuess | None

    @property
    def best(self) -> tuple[StageLog, FitParams, float]:
        return min(self.tries, key=lambda t: t[0].loss)

    @property
    def log(self) -> StageLog:
        return self.best[0]

    @property
    def params(self) -> FitParams:
        return self.best[1]

    @property
    def seconds(self) -> float:
        return sum(t[0].seconds for t in self.tries)

    def summary(self) -> dict:
        """``fit.json``'s ``quality["heading"]``: the method, why, the headings tried with their
        placing losses, the one kept, and the outline's overhangs (m) when guessed."""
        out = {"method": self.method, "why": self.why, "kept_deg": self.best[2],
               "tried": [{"heading_deg": h, "loss": float(log.loss)} for log, _, h in self.tries]}  # fmt: skip
        if self.guess is not None:
            out["overhang_m"] = [round(x, 4) for x in self.guess.overhang_m]
        return out


DRIFT_FACTOR, DRIFT_MARGIN_MM = 1.3, 3.0  # a tracked fit this far past the last cold fit's chamfer has drifted


def lost(fit: RGBDFit, anchor_mm: float) -> bool:
    """Whether a tracked fit lost the goat: failed, or drifted past :data:`DRIFT_FACTOR` times (and
    :data:`DRIFT_MARGIN_MM` more than) ``anchor_mm``, the chamfer of the last cold fit."""
    chamfer = fit.metrics["chamfer"]
    return fit.quality["flag"] == "failed" or chamfer > max(DRIFT_FACTOR * anchor_mm, anchor_mm + DRIFT_MARGIN_MM)


@dataclasses.dataclass
class NextFit:
    """A sequence's frame fitted (:meth:`FrameFitter.next_fit`): how it started (``tracked`` from the
    last fit, ``recovered`` from it after tracking lost the goat, or ``cold``) and the seconds spent
    finding the goat in the frame (segmentation; the fit's own ``timings_s`` hold the rest)."""

    fit: RGBDFit
    observation: Observation
    start: str
    observe_s: float


class FrameFitter:
    """Fits frames with one model: holds the vertex subset and the measurement Jacobian, so a sequence
    pays for them once. ``search_headings``: every cold fit tries all of :data:`HEADINGS_DEG`
    (the default guesses the heading from the outline: :meth:`place`)."""

    def __init__(self, model: GoatModel, stages: Sequence[Stage] = RGBD_STAGES, track: Stage = TRACK_STAGE,
                 subset_vertices: int = SUBSET_VERTICES, track_vertices: int = TRACK_SUBSET_VERTICES,
                 search_headings: bool = False) -> None:  # fmt: skip
        self.model = model
        self.search_headings = search_headings
        self.goat = SubsetGoat(model, spread_vertices(model, subset_vertices))
        self.forward = subset_forward(self.goat)
        self.track_goat = (self.goat if track_vertices == subset_vertices  # the tracking step's
                           else SubsetGoat(model, spread_vertices(model, track_vertices)))  # fmt: skip
        self.track_forward = subset_forward(self.track_goat)
        self.stages, self.track = tuple(stages), track
        self._dm: np.ndarray | None = None  # the measurement Jacobian (a cache: the same for every frame)

    def fit(self, obs: Observation, callback: Callback | None = None, quick: bool = False) -> RGBDFit:
        """Cold fit: placed from the heading :meth:`place` picks, then the pose and shape stages (a
        sequence's later frames go through :meth:`next_fit`).

        Args:
            obs: the frame.
            callback: ``(stage, iteration, params)`` for a live view.
            quick: the metrics from vertex KD-trees instead of exact surface distances, without the
                silhouette IoU and the posterior std: about 100 ms less (tracking steps are always quick).
        """
        t0 = time.perf_counter()
        terms = FrameTerms(self.goat, obs)
        timings: dict[str, float] = {}
        first, *rest = self.stages
        placed = self.place(obs, terms, callback)
        params, logs = placed.params, [placed.log]
        timings[first.name] = placed.seconds
        terms.s2m = None
        for stage in rest:
            logs.append(run_frame_stage(self.goat, self.forward, params, stage, terms, callback))
            timings[stage.name] = logs[-1].seconds
        fit = self.result(obs, params, terms, logs, timings, quick, t0)
        fit.heading = placed.summary()
        return fit

    def next_fit(
        self, frame: RGBDFrame, last: RGBDFit | None, anchor_mm: float, keypoints: Keypoints2D | None = None,
        before: RGBDFit | None = None,
    ) -> NextFit:  # fmt: skip
        """A sequence's next frame: tracked from ``last`` (the goat found near it, :func:`observe_tracked`,
        and :meth:`track_step`); a lost track re-placed from ``last`` (:meth:`recover`); fitted cold
        (:func:`observe`, :meth:`fit`) only when there is no last fit or the recovery is lost too.

        A fit is lost when it failed, or when its chamfer grew past :data:`DRIFT_FACTOR` times (and
        :data:`DRIFT_MARGIN_MM` more than) ``anchor_mm``, the chamfer of the sequence's last cold fit.
        ``before``: the fit before ``last``, whose change to ``last`` the step starts ahead by
        (:func:`warm_start`).

        Raises:
            GoatlabInputError: the frame refused by :func:`observe` (no goat in view...).
        """
        t0 = time.perf_counter()
        if last is not None:
            try:
                obs = observe_tracked(frame, last, keypoints)
            except SourceFault:
                raise
            except GoatlabInputError:  # the goat left the window: look for it in the whole frame
                obs = None
            if obs is not None:
                seen = time.perf_counter() - t0
                fit, start = self.track_step(obs, last, before=before), "tracked"
                if lost(fit, anchor_mm):
                    fit, start = self.recover(obs, last), "recovered"
                if not lost(fit, anchor_mm):
                    return NextFit(fit, obs, start, seen)
        t0 = time.perf_counter()
        obs = observe(frame, keypoints)
        return NextFit(self.fit(obs), obs, "cold", time.perf_counter() - t0)

    def track_step(
        self, obs: Observation, last: RGBDFit | FitParams, callback: Callback | None = None,
        before: RGBDFit | None = None,
    ) -> RGBDFit:  # fmt: skip
        """One tracking step: the tracking stage (:data:`TRACK_STAGE`) on the tracking subset, started
        from the last fit (:func:`warm_start`). Quick metrics; the last fit's measurements kept when the
        stage leaves the shape (betas and scale) as it was."""
        t0 = time.perf_counter()
        terms = FrameTerms(self.track_goat, obs)
        params = warm_start(last, obs, before)
        log = run_frame_stage(self.track_goat, self.track_forward, params, self.track, terms, callback)
        return self._keep_shape(last, (self.track,), lambda kept: self.result(
            obs, params, terms, [log], {self.track.name: log.seconds}, True, t0, measurements=kept))  # fmt: skip

    def recover(self, obs: Observation, good: RGBDFit, callback: Callback | None = None) -> RGBDFit:
        """Re-place a goat that tracking lost, from its last good fit ``good``: that pose moved to this
        frame's points goes through :data:`RECOVER_STAGE` (position and heading alone: the shape and
        pose are known); when its loss is over :data:`RECOVER_LOSS_SUSPECT`, the pose turned by each
        other of :data:`RECOVER_TURNS_DEG` about the floor's normal does too, and the least loss is
        kept; the tracking stage finishes it. A tenth of a second to a few tenths, where a cold fit
        takes seconds. The shape is left as it was unless the tracking stage frees it."""
        t0 = time.perf_counter()
        terms = FrameTerms(self.track_goat, obs)
        start = warm_start(good, obs)
        tries = []
        for turn in RECOVER_TURNS_DEG:
            p = turned(start, obs.ground.normal, turn, self.track_goat)
            terms.s2m = None
            tries.append((run_frame_stage(self.track_goat, self.track_forward, p, RECOVER_STAGE, terms, callback), p))
            if tries[0][0].loss < RECOVER_LOSS_SUSPECT:
                break  # the last heading fits: no turn needed
        log, params = min(tries, key=lambda t: t[0].loss)
        terms.s2m = None
        logs = [log, run_frame_stage(self.track_goat, self.track_forward, params, self.track, terms, callback)]
        timings = {RECOVER_STAGE.name: sum(t[0].seconds for t in tries), self.track.name: logs[1].seconds}
        return self._keep_shape(good, (RECOVER_STAGE, self.track), lambda kept: self.result(
            obs, params, terms, logs, timings, True, t0, measurements=kept))  # fmt: skip

    @staticmethod
    def _keep_shape(
        last: RGBDFit | FitParams, stages: Sequence[Stage], result: Callable[[Measurements | None], RGBDFit],
    ) -> RGBDFit:  # fmt: skip
        """``result(measurements)``, given the last fit's measurements when no stage frees the shape
        (the measures are of the rest shape: a pose change leaves them as they were), else None (measure
        again); with the shape kept the fit keeps the last fit's std too (that shape's uncertainty)."""
        shape_free = any(name in ("betas", "scale") for st in stages for name in st.free)
        if shape_free or not isinstance(last, RGBDFit):
            return result(None)
        fit = result(last.measurements)
        fit.std = dict(last.std)
        return fit

    def place(self, obs: Observation, terms: FrameTerms, callback: Callback | None = None) -> Placed:
        """The first (placing) stage of a cold fit, from one heading or more (:data:`HEADINGS_DEG`).

        With ``search_headings`` every heading is tried and the lowest loss kept. Otherwise (the
        default) the goat starts facing the way its outline says (:func:`guess_heading`); the other
        way round is tried too when the outline is not :attr:`HeadingGuess.confident` or the
        placement's loss is over :data:`PLACE_LOSS_SUSPECT`, and every heading when both ends' losses
        are over :data:`PLACE_LOSS_SEARCH` or within :data:`AMBIGUOUS_RATIO` of each other.
        """
        first = self.stages[0]

        def attempt(heading_deg: float, axis: np.ndarray | None) -> tuple[StageLog, FitParams, float]:
            p = initial_params(self.model, obs, heading_deg, axis)
            terms.s2m = None
            return run_frame_stage(self.goat, self.forward, p, first, terms, callback), p, heading_deg

        if self.search_headings:
            tries = [attempt(h, None) for h in HEADINGS_DEG]
            return Placed(tries, "search", "asked for (search_headings)", None)
        guess = guess_heading(obs)
        tries = [attempt(0.0, guess.axis)]
        why = "the outline"
        if not guess.confident or tries[0][0].loss > PLACE_LOSS_SUSPECT:
            why = "outline unsure" if not guess.confident else "placement loss high"
            tries.append(attempt(180.0, guess.axis))
            low, high = sorted(t[0].loss for t in tries)
            if low > PLACE_LOSS_SEARCH or high < AMBIGUOUS_RATIO * low:
                tries += [attempt(h, guess.axis) for h in HEADINGS_DEG if h not in (0.0, 180.0)]
                why += ", both ends high" if low > PLACE_LOSS_SEARCH else ", both ends alike"
        method = {1: "outline", 2: "both ends"}.get(len(tries), "search")
        return Placed(tries, method, why, guess)

    def result(
        self, obs: Observation, params: FitParams, terms: FrameTerms, logs: list[StageLog], timings: dict[str, float],
        quick: bool, t0: float, frames: Sequence[tuple[FitParams, FrameTerms]] | None = None,
        measurements: Measurements | None = None,
    ) -> RGBDFit:  # fmt: skip
        """The fit of ``obs`` at ``params``: the full mesh, its measurements, metrics and quality.

        Args:
            terms: the frame's terms (their correspondences feed the posterior std).
            logs, timings: what the stages did (``timings`` gains ``metrics`` and ``total``).
            quick: metrics from vertex KD-trees, no IoU and no std.
            t0: when the fit started (``time.perf_counter()``).
            frames: every frame that shares this fit's shape, with its parameters and terms (a
                sequence's joint fit): the std's posterior is over all of them. Default: this frame;
                empty: no std (NaN), for a caller that computes it over several fits.
            measurements: the rest shape's measurements when the caller knows them (a tracking step
                that kept the last fit's shape); default: measured.
        """
        t1 = time.perf_counter()
        with torch.no_grad():
            out = params.forward(self.model)
        posed = out.vertices[0].double().numpy()
        rest_v = (out.v_shaped[0] * params.scale()[0, 0]).double().numpy()
        if measurements is None:
            measurements = measure_model_mesh(self.model.data, rest_v)
        timings["measure"] = time.perf_counter() - t1
        if quick:
            normals = vertex_normals(out.vertices[0], self.model.faces).double().numpy()
            metrics = quick_frame_metrics(obs, posed, normals, terms.tree)
        else:
            metrics = frame_metrics(obs, posed, self.model.data.f)
        frames = [(params, terms)] if frames is None else frames
        std = ({key: float("nan") for key in MEASUREMENT_KEYS} if quick or not frames
               else self.measurement_std(frames, metrics["chamfer"]))  # fmt: skip
        timings["metrics"] = time.perf_counter() - t1
        timings["total"] = time.perf_counter() - t0
        return RGBDFit(params=params, posed_vertices=posed, rest_vertices=rest_v, faces=np.asarray(self.model.data.f),
                       stages=logs, metrics=metrics, quality=grade(metrics, FRAME_BANDS), timings_s=timings,
                       measurements=measurements, std=std, ground=obs.ground, centroid=obs.points.mean(axis=0))  # fmt: skip

    def measurement_jacobian(self) -> np.ndarray:
        """(6, K + 1) d measurement (mm) / d (betas, log scale) at the mean goat (nearly linear)."""
        if self._dm is None:
            d = self.model.data
            base = d.v_template.astype(float)
            m0 = _measure_vector(d, base)
            cols = [(_measure_vector(d, base + 0.1 * d.shapedirs[:, :, k]) - m0) / 0.1 for k in range(d.num_betas)]
            cols.append((_measure_vector(d, base * np.exp(0.01)) - m0) / 0.01)
            self._dm = np.stack(cols, axis=1)
        return self._dm

    def measurement_std(
        self, frames: Sequence[tuple[FitParams, FrameTerms]], chamfer_mm: float,
        model_error: dict[str, float] | None = None,
    ) -> dict[str, float]:  # fmt: skip
        """Standard deviation (mm) of each measure of a shape seen in ``frames`` (one, or a sequence's
        keyframes sharing their betas and scale), whose fit left ``chamfer_mm`` of residual.

        Two parts in quadrature: the Laplace approximation over (betas, log scale) given the depth
        residuals of every frame (their own RMS as the noise) and the N(0, 1) shape prior; and what
        the views cannot tell, the measured model error (:data:`MODEL_ERROR_MM`, or ``model_error``),
        grown in proportion to the residual past :data:`TYPICAL_CHAMFER_MM`: a goat the shape space
        cannot express leaves a larger residual, and its measures are off by more.
        """
        k = self.model.num_betas
        model_error = MODEL_ERROR_MM if model_error is None else model_error
        misfit = max(1.0, chamfer_mm / TYPICAL_CHAMFER_MM) if np.isfinite(chamfer_mm) else np.inf
        info = np.diag(np.r_[np.ones(k), np.full(1, 1 / 0.05**2)])  # the prior's information
        used = 0
        for params, terms in frames:
            pairs = terms.s2m
            if pairs is None or len(pairs.vertex) < 20:
                continue
            jac, r = self._residual_jacobian(params, pairs)
            noise = max(float(np.sqrt((r**2).mean())), 1e-3)
            info += jac.T @ jac / noise**2
            used += 1
        if not used:
            return {key: float("nan") for key in MEASUREMENT_KEYS}
        dm = self.measurement_jacobian()
        var = np.einsum("mi,ij,mj->m", dm, np.linalg.inv(info), dm)
        return {key: float(np.sqrt(v + (model_error[key] * misfit) ** 2)) for key, v in zip(MEASUREMENT_KEYS, var)}

    def _residual_jacobian(self, params: FitParams, pairs: Pairs) -> tuple[np.ndarray, np.ndarray]:
        """(P, K + 1) d residual / d (betas, log scale) of the point-to-plane pairs, and the (P,) residuals (m).

        At a fixed pose the skinned vertices are affine in the betas (the rest shape and the joints
        are linear in them, the joints' rotations fixed), so each beta's column is the exact
        difference of one unit step, all K steps in one batched forward pass; the log scale's column
        is the vertices less the translation. The same as forward-mode autodiff to float rounding
        (``tests/test_rgbd.py``), without the ~1 s import of ``torch._dynamo`` that autodiff's
        forward mode pulls in through the skinning's decompositions.
        """
        k = self.model.num_betas
        ids = torch.as_tensor(pairs.vertex)
        with torch.no_grad():
            betas = params.betas[:, :k].repeat(k + 1, 1)
            betas[1:] += torch.eye(k, dtype=betas.dtype)
            out = self.goat(betas, params.full_pose().expand(k + 1, -1, -1), params.transl.expand(k + 1, -1),
                            params.scale().expand(k + 1, -1))  # fmt: skip
            v = out.vertices[:, ids].double()  # (K + 1, P, 3)
            normal, target = pairs.normal.double(), pairs.target.double()
            r = ((v[0] - target) * normal).sum(dim=1)
            d_betas = ((v[1:] - v[:1]) * normal).sum(dim=2).T
            d_scale = ((v[0] - params.transl.double()) * normal).sum(dim=1, keepdim=True)
        return torch.cat([d_betas, d_scale], dim=1).numpy(), r.numpy()


MOTION_CARRY = 1.0  # the share of the last frame-to-frame pose change a tracking step is started ahead by


def warm_start(init: RGBDFit | FitParams, obs: Observation, before: RGBDFit | None = None) -> FitParams:
    """A copy of the parameters to start a tracking step from: a last fit's, translated by how far the
    goat's points moved since its frame, and, given the fit ``before`` it, its joints turned on by
    :data:`MOTION_CARRY` of the change between the two (a walking goat's legs swing on); given
    parameters as they are."""
    if isinstance(init, FitParams):
        return init.copy()
    params = init.params.copy()
    shift = obs.points.mean(axis=0) - init.centroid
    params.transl += torch.as_tensor(shift, dtype=params.transl.dtype)
    if before is not None and MOTION_CARRY:
        params.pose += MOTION_CARRY * (init.params.pose - before.params.pose)
    return params


def turned(params: FitParams, up: np.ndarray, degrees: float, goat: SubsetGoat) -> FitParams:
    """A copy of ``params`` turned by ``degrees`` about the axis ``up`` (unit, camera frame) through
    the posed subset's centroid (the goat turned where it stands)."""
    p = params.copy()
    if not degrees:
        return p

    def centroid(q: FitParams) -> Tensor:
        with torch.no_grad():
            return goat(q.betas, q.full_pose(), q.transl, q.scale()).vertices[0].mean(dim=0)

    before = centroid(p)
    turn = Rotation.from_rotvec(np.radians(degrees) * np.asarray(up, float))
    orient = turn * Rotation.from_rotvec(p.orient[0].double().numpy())
    p.orient[0] = torch.as_tensor(orient.as_rotvec(), dtype=p.orient.dtype)
    p.transl += before - centroid(p)
    return p


def _measure_vector(model_data, vertices: np.ndarray) -> np.ndarray:
    m = measure_model_mesh(model_data, vertices)
    return np.array(list(m.as_dict().values()))


def visible_vertices(obs: Observation, vertices: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(N,) bool: facing the camera, inside the image, over a pixel with a reading and not behind the
    observed surface. A vertex over a pixel without one (an invalid band at the goat's edge, a hole in
    the coat) has nothing to be compared with: counting it would add its distance to the nearest
    reading, centimetres away, to the fit's residual."""
    k = obs.intrinsics
    uv = k.project(vertices)
    h, w = obs.depth.shape
    inside = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    ui = np.clip(np.round(np.nan_to_num(uv[:, 0])).astype(int), 0, w - 1)
    vi = np.clip(np.round(np.nan_to_num(uv[:, 1])).astype(int), 0, h - 1)
    d = np.nan_to_num(obs.depth[vi, ui], nan=0.0)
    occluded = d < vertices[:, 2] - OCCLUDED_M
    return inside & ((normals * vertices).sum(axis=1) < 0) & (d > 0) & ~occluded


def frame_metrics(obs: Observation, posed: np.ndarray, faces: np.ndarray) -> dict[str, float]:
    """The fit metrics for a single view (mm): observed points to the fitted surface (its triangles,
    :func:`goatlab.eval.metrics.near_surface_distances`), the visible fitted vertices to the observed
    points, their mean; plus the silhouette IoU."""
    mesh = trimesh.Trimesh(posed, faces, process=False)
    vis = visible_vertices(obs, posed, np.asarray(mesh.vertex_normals))
    out = {"scan_to_mesh": float(1000 * M.near_surface_distances(obs.points, posed, faces).mean()),
           "mesh_to_scan": M.mesh_to_scan(posed[vis], obs.points) if vis.any() else float("inf")}  # fmt: skip
    out["chamfer"] = 0.5 * (out["scan_to_mesh"] + out["mesh_to_scan"])
    out["silhouette_iou"] = silhouette_iou(obs, posed, faces)
    out["visible_vertices"] = int(vis.sum())
    return out


QUICK_POINTS = 3000  # quick_frame_metrics's sample of the observed points and of the visible vertices


def evenly(rows: np.ndarray, count: int) -> np.ndarray:
    """Every k-th of ``rows`` (N, ...), the least k that leaves at most ``count``."""
    return rows[:: max(1, -(-len(rows) // count))]


def quick_frame_metrics(
    obs: Observation, posed: np.ndarray, normals: np.ndarray, obs_tree: cKDTree
) -> dict[str, float]:
    """:func:`frame_metrics` from vertex KD-trees, without the IoU; for tracking. An observed point's
    distance to the surface is taken to its nearest vertex's tangent plane (to the vertex itself it
    would read a few millimetres high, the vertices lying about 7 mm apart), its mean over an even
    subsample of at most :data:`QUICK_POINTS` of the points (the query of every point took 8 ms of a
    tracked frame's 60-80), and the visible vertices' distance to the points likewise over at most
    :data:`QUICK_POINTS` of them. ``normals``: (N, 3) of ``posed``, unit."""
    points = evenly(obs.points, QUICK_POINTS)
    # An unbalanced tree: built in half the time (1.9 against 3.6 ms for the 14,394 vertices), the
    # same neighbours, queried once.
    _, nearest = cKDTree(posed, balanced_tree=False, compact_nodes=False).query(points, workers=1)
    s2m = np.abs(((points - posed[nearest]) * normals[nearest]).sum(axis=1))
    vis = visible_vertices(obs, posed, normals)
    m2s = obs_tree.query(evenly(posed[vis], QUICK_POINTS), workers=1)[0] if vis.any() else np.array([np.inf])
    out = {"scan_to_mesh": float(s2m.mean() * 1000), "mesh_to_scan": float(m2s.mean() * 1000)}
    out["chamfer"] = 0.5 * (out["scan_to_mesh"] + out["mesh_to_scan"])
    out["visible_vertices"] = int(vis.sum())
    return out


def silhouette_iou(obs: Observation, posed: np.ndarray, faces: np.ndarray) -> float:
    """IoU of the fitted mesh's projection with the goat mask, over the pixels where the sensor saw
    the goat or what is behind it (pixels without a reading, or hidden by a nearer object, left out)."""
    h, w = obs.depth.shape
    uv = obs.intrinsics.project(posed)
    tri = np.round(uv[faces] * 4).astype(np.int32)  # 2 fractional bits for cv2's sub-pixel fill
    ok = np.isfinite(uv[faces]).all(axis=(1, 2))
    image = np.zeros((h, w), np.uint8)
    cv2.fillPoly(image, list(tri[ok]), 1, lineType=cv2.LINE_8, shift=2)
    model = cv2.morphologyEx(image, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)  # sub-pixel gaps
    # The model's nearest depth per pixel, splatted from its vertices and spread over the gaps.
    zbuf = ndimage.minimum_filter(zbuffer(obs.intrinsics, posed, (h, w)), size=7)
    seen = np.isfinite(obs.depth) & ~(model & (obs.depth < zbuf - OCCLUDED_M) & ~obs.mask)
    inter = (model & obs.mask & seen).sum()
    union = ((model | obs.mask) & seen).sum()
    return float(inter / max(union, 1))
