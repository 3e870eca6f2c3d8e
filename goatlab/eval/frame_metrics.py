"""How well a single-view fit matches its frame: the observed points against the fitted surface, the
visible fitted vertices against the points, and the silhouette IoU (millimetres; IoU a fraction).

Everything is in the camera frame, metres: ``posed`` (N, 3) float the fitted mesh's vertices,
``faces`` (F, 3) int, a view's ``points`` (P, 3) float the goat's observed points, its ``depth``
(H, W) float with NaN where the sensor gave no reading and its ``mask`` (H, W) bool. A view is
anything with those and its ``intrinsics`` (:class:`DepthView`; the fit's
:class:`goatlab.fit.observation.Observation` is one).

The fit sees the frame as the metrics do: its terms hide a vertex :data:`OCCLUDED_M` behind the
observed surface (:mod:`goatlab.fit.frame_terms`), its tracking window is drawn from :func:`zbuffer`
(:mod:`goatlab.fit.observation`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Protocol

import cv2
import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree

from goatlab.capture.cameras import Intrinsics
from goatlab.eval import metrics as M

OCCLUDED_M = 0.03  # a vertex this far behind the observed surface is hidden by something in front


class DepthView(Protocol):
    """What the metrics read of an observed frame (camera frame, metres)."""

    intrinsics: Intrinsics
    depth: np.ndarray  # (H, W) metres, NaN = no reading
    mask: np.ndarray  # (H, W) bool, the goat
    points: np.ndarray  # (P, 3) the goat's observed points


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


def visible_vertices(obs: DepthView, vertices: np.ndarray, normals: np.ndarray) -> np.ndarray:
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


def frame_metrics(obs: DepthView, posed: np.ndarray, faces: np.ndarray) -> dict[str, float]:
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


def quick_tree(points: np.ndarray) -> cKDTree:
    """A KD-tree of ``points`` (n, d) built for a few queries: unbalanced (the sliding midpoint rule)
    and not compacted, the same nearest neighbours as scipy's default tree in about half the build
    time (the 14,394 posed vertices 1.7 against 2.9 ms, a tracked frame's 20,000 points 2.8 against
    4.8), queries as fast."""
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def quick_frame_metrics(
    obs: DepthView, posed: np.ndarray, normals: np.ndarray, obs_tree: cKDTree
) -> dict[str, float]:
    """:func:`frame_metrics` from vertex KD-trees, without the IoU; for tracking. An observed point's
    distance to the surface is taken to its nearest vertex's tangent plane (to the vertex itself it
    would read a few millimetres high, the vertices lying about 7 mm apart), its mean over an even
    subsample of at most :data:`QUICK_POINTS` of the points (the query of every point took 8 ms of a
    tracked frame's 60-80), and the visible vertices' distance to the points likewise over at most
    :data:`QUICK_POINTS` of them. ``normals``: (N, 3) of ``posed``, unit."""
    points = evenly(obs.points, QUICK_POINTS)
    _, nearest = quick_tree(posed).query(points, workers=1)
    s2m = np.abs(((points - posed[nearest]) * normals[nearest]).sum(axis=1))
    vis = visible_vertices(obs, posed, normals)
    m2s = obs_tree.query(evenly(posed[vis], QUICK_POINTS), workers=1)[0] if vis.any() else np.array([np.inf])
    out = {"scan_to_mesh": float(s2m.mean() * 1000), "mesh_to_scan": float(m2s.mean() * 1000)}
    out["chamfer"] = 0.5 * (out["scan_to_mesh"] + out["mesh_to_scan"])
    out["visible_vertices"] = int(vis.sum())
    return out


def silhouette_iou(obs: DepthView, posed: np.ndarray, faces: np.ndarray) -> float:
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


def _in_camera(world_to_camera: np.ndarray, x: np.ndarray, points: bool = True) -> np.ndarray:
    """(n, 3) world points (directions, ``points`` False) in a camera's frame."""
    return x @ world_to_camera[:3, :3].T + (world_to_camera[:3, 3] if points else 0.0)


@dataclasses.dataclass
class RigMetrics:
    """:func:`rig_frame_metrics`: the fit's metrics over all views, and each view's own."""

    metrics: dict[str, float]
    views: dict[str, dict[str, float]]


def rig_frame_metrics(
    views: Sequence[tuple[str, DepthView, np.ndarray]], points: np.ndarray, posed: np.ndarray, faces: np.ndarray,
) -> RigMetrics:  # fmt: skip
    """:func:`frame_metrics` of a fit seen by several cameras (world frame, mm): every view's points
    ``points`` (P, 3, world) to the fitted surface, the vertices visible in any view to the points,
    their mean, the views' mean silhouette IoU; and each view's own metrics (a view whose chamfer is far above the others' is out of step with them: out of sync, or moved).

    Args:
        views: (name, view in its camera frame, (4, 4) world -> camera) per camera.
        posed: (N, 3) the fitted vertices, world; faces (F, 3).
    """
    mesh = trimesh.Trimesh(posed, faces, process=False)
    normals = np.asarray(mesh.vertex_normals)
    per_view, seen = {}, np.zeros(len(posed), bool)
    for name, view, w2c in views:
        cam = _in_camera(w2c, posed)
        seen |= visible_vertices(view, cam, _in_camera(w2c, normals, False))
        per_view[name] = {k: (round(v, 2) if isinstance(v, float) else v)
                          for k, v in frame_metrics(view, cam, faces).items()}  # fmt: skip
    out = {"scan_to_mesh": float(1000 * M.near_surface_distances(points, posed, faces).mean()),
                 "mesh_to_scan": M.mesh_to_scan(posed[seen], points) if seen.any() else float("inf")}  # fmt: skip
    out["chamfer"] = 0.5 * (out["scan_to_mesh"] + out["mesh_to_scan"])
    out["silhouette_iou"] = float(np.mean([m["silhouette_iou"] for m in per_view.values()]))
    out["visible_vertices"] = int(seen.sum())
    return RigMetrics(out, per_view)


def rig_quick_metrics(
    views: Sequence[tuple[str, DepthView, np.ndarray, cKDTree]], posed: np.ndarray, normals: np.ndarray,
) -> dict[str, float]:  # fmt: skip
    """:func:`quick_frame_metrics` of a fit seen by several cameras (world frame), as
    :func:`rig_frame_metrics` counts them: an even sample of every view's points against the fitted
    vertices' tangent planes, and an even sample of the vertices visible in any view against the
    nearest point of any view (``views``: name, view in its camera frame, (4, 4) world -> camera, and a
    KD-tree of the view's points in its camera frame)."""
    share = max(1, QUICK_POINTS // len(views))
    posed_tree = quick_tree(posed)
    s2m, seen = [], np.zeros(len(posed), bool)
    for _, view, w2c, _ in views:
        points = evenly(view.points, share) @ w2c[:3, :3] - w2c[:3, :3].T @ w2c[:3, 3]  # camera -> world
        _, nearest = posed_tree.query(points, workers=1)
        s2m.append(np.abs(((points - posed[nearest]) * normals[nearest]).sum(axis=1)))
        seen |= visible_vertices(view, _in_camera(w2c, posed), _in_camera(w2c, normals, False))
    sample = evenly(posed[seen], share)
    m2s = (np.min([tree.query(_in_camera(w2c, sample), workers=1)[0] for _, _, w2c, tree in views], axis=0)
           if len(sample) else np.array([np.inf]))  # fmt: skip
    out = {"scan_to_mesh": float(np.concatenate(s2m).mean() * 1000), "mesh_to_scan": float(m2s.mean() * 1000)}
    out["chamfer"] = 0.5 * (out["scan_to_mesh"] + out["mesh_to_scan"])
    out["visible_vertices"] = int(seen.sum())
    return out
