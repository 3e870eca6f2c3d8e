"""A window's captures, warped to the canonical (rest) pose, aligned to its reference capture there
(metres, the model frame).

Each capture's fit is a few millimetres off in its own way (a leg a little more bent, the trunk a
little turned), so its points, warped to the rest pose by its own skinning
(:mod:`goatlab.fit.skinning_field`), do not lie on the reference capture's: fused as they are, the
surfaces average into a blur that grows with the window. :func:`align_to_reference` moves a
capture's canonical points by a smooth displacement field onto the points already there (the
reference's, then the captures aligned before it), an ICP on a deformation graph:

- the graph's nodes are the rest vertices thinned to one per :attr:`AlignConfig.node_spacing` cube;
  a point moves by the Gaussian-weighted mean (sigma :attr:`AlignConfig.sigma`) of its
  :data:`NODE_NEIGHBOURS` nearest nodes' displacements;
- each iteration matches every point to its nearest target point within a distance that shrinks
  from 20 to 8 mm (:attr:`AlignConfig.match_mm`), keeps the pairs whose normals agree, and moves each
  node by the Gaussian-weighted mean of its points' point-to-plane offsets, shrunk toward zero by
  :attr:`AlignConfig.damping` points' weight (a node with few matches hardly moves; one with none
  stays);
- what the target does not hold (the surface this capture adds: the belly, the inner legs) moves
  with the nodes near it, so new surface follows the correction of the matched surface round it
  (within a few ``sigma``; farther from every match it stays where its own warp put it).

:func:`near_model` drops points that a bad warp took far from the model's rest surface (a leg's
points taken to the other leg, a pixel off the goat): beyond :attr:`AlignConfig.model_mm` of the
reference fit's rest vertices no goat surface lies.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from goatlab import tolerances as tol

NODE_NEIGHBOURS = 8  # graph nodes blended per point


@dataclasses.dataclass(frozen=True)
class AlignConfig:
    """How a capture is aligned to the reference in the canonical pose.

    Attributes:
        node_spacing: the deformation graph's node spacing (one rest vertex per cube of this edge), metres.
        sigma: the Gaussian width of a node's reach, metres (the correction's smoothness).
        match_mm: the largest point-to-target distance matched, per iteration, mm (the last repeats).
        normal_cos: a match's normals must agree to this cosine.
        damping: the weight (in points) pulling a node's displacement toward zero.
        model_mm: points farther than this from the rest vertices are dropped (:func:`near_model`), mm.
    """

    node_spacing: float = 0.015
    sigma: float = 0.025
    match_mm: tuple[float, ...] = (20.0, 15.0, 10.0, 8.0, 8.0, 8.0)
    normal_cos: float = 0.5
    damping: float = 2.0
    model_mm: float = 25.0


@dataclasses.dataclass(frozen=True)
class Aligned:
    """A capture aligned (:func:`align_to_reference`).

    Attributes:
        points: (P, 3) float, the capture's canonical points moved, metres.
        matched: the fraction of its points matched to the target in the last iteration.
        moved_mm: the median displacement of its points, mm.
    """

    points: np.ndarray
    matched: float
    moved_mm: float


def graph_nodes(rest: np.ndarray, spacing: float) -> np.ndarray:
    """(J, 3) float: the rest vertices ``rest`` (N, 3), metres, thinned to the first in each cube of
    edge ``spacing`` (metres)."""
    key = np.floor(np.asarray(rest, np.float64) / spacing).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return np.asarray(rest, np.float64)[np.sort(first)]


def align_to_reference(
    points: np.ndarray, normals: np.ndarray, target: np.ndarray, target_normals: np.ndarray, rest: np.ndarray,
    cfg: AlignConfig = AlignConfig(),
) -> Aligned:  # fmt: skip
    """Move a capture's canonical points onto the target's by a smooth displacement (module docstring).

    Args:
        points: (P, 3) float, the capture's points in the canonical pose, metres.
        normals: (P, 3) float, their unit normals there.
        target: (T, 3) float, the points to align to (the reference capture's, and those aligned
            before), canonical, metres.
        target_normals: (T, 3) float, their unit normals.
        rest: (N, 3) float, the canonical rest vertices the deformation graph is built on, metres.
        cfg: the graph and the matching.
    """
    points = np.asarray(points, np.float64)
    if not len(points) or not len(target):
        return Aligned(points.copy(), 0.0, 0.0)
    nodes = graph_nodes(rest, cfg.node_spacing)
    k = min(NODE_NEIGHBOURS, len(nodes))
    d, j = cKDTree(nodes).query(points, k)
    d, j = d.reshape(len(points), k), j.reshape(len(points), k)
    w = np.exp(-0.5 * (d / cfg.sigma) ** 2)
    w[:, 0] = np.maximum(w[:, 0], tol.DEGENERATE)  # a point far from every node moves with its nearest
    blend = sparse.csr_matrix((w.ravel(), (np.repeat(np.arange(len(points)), k), j.ravel())), shape=(len(points), len(nodes)))
    row = np.asarray(blend.sum(axis=1)).ravel()
    shift = np.zeros((len(nodes), 3))
    tree = cKDTree(target)
    ok = np.zeros(len(points), dtype=bool)
    for limit_mm in cfg.match_mm:
        moved = points + (blend @ shift) / row[:, None]
        dist, i = tree.query(moved, distance_upper_bound=limit_mm / 1000.0)
        ok = np.isfinite(dist)
        i = np.where(ok, i, 0)
        n_t = target_normals[i]
        ok &= np.einsum("pc,pc->p", normals, n_t) >= cfg.normal_cos
        offset = np.einsum("pc,pc->p", target[i] - moved, n_t)[:, None] * n_t
        offset[~ok] = 0.0
        kept = sparse.diags(ok.astype(np.float64)) @ blend
        shift += (kept.T @ offset) / (np.asarray(kept.sum(axis=0)).ravel() + cfg.damping)[:, None]
    step = (blend @ shift) / row[:, None]
    return Aligned(points + step, float(ok.mean()), float(1000.0 * np.median(np.linalg.norm(step, axis=1))))


def near_model(points: np.ndarray, rest: np.ndarray, max_mm: float) -> np.ndarray:
    """(P,) bool: which canonical points ``points`` (P, 3), metres, lie within ``max_mm`` (mm) of the
    rest vertices ``rest`` (N, 3)."""
    if not len(points):
        return np.zeros(0, dtype=bool)
    dist, _ = cKDTree(rest).query(points, distance_upper_bound=max_mm / 1000.0)
    return np.isfinite(dist)
