"""A fitted goat's skinning as a smooth warp of space: points near her posed surface to the canonical
(rest) pose and back (metres).

The model skins each vertex by a blend of its joints' transforms (:mod:`goatlab.model.lbs`); a fit
gives, per vertex ``i``, where it lies at rest (``rest_i``, the canonical frame: the rest pose, the
fit's scale applied, the model frame), where it lies posed (``posed_i``, the world) and the
rotation of its blended transform (``R_i``: the joints' rotations blended by the vertex's skinning
weights, made orthonormal). A point ``q`` near the rest surface is posed as the vertex transforms of
its nearest rest vertices carry it, blended::

    to_posed(q) = sum_k w_k(q) (posed_k + R_k (q - rest_k))

with weights that fall to zero at the edge of the neighbourhood (``(1 - d_k / d_K)^2`` over the
``K - 1`` nearest of ``K``), so the warp is continuous where the neighbour set changes. A posed point
goes to the canonical pose by inverting that map (:meth:`SkinningField.to_canonical`): started from
its nearest posed vertex's transform, then fixed-point steps ``q <- q + R(q)^T (p - to_posed(q))``,
so a point taken to the rest pose and back returns to where it was (to well under a millimetre), and
every capture of a window shares one canonical frame even where a fit's pose puts joints close.

Why this and not the nearest vertex's transform alone: that warp jumps where the nearest vertex
changes (a few millimetres on a bent joint), and its inverse is another map, so a scan posed back would
not land on the points it came from.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from scipy.spatial import cKDTree

from goatlab import tolerances as tol
from goatlab.fit.optimise import FitParams
from goatlab.model.goat_model import GoatModel

NEIGHBOURS = 8  # rest vertices blended per point (the 8th's weight is zero: the blend's edge)
INVERSE_STEPS = 4  # fixed-point steps of the inverse warp (each shrinks its error about tenfold)


@dataclasses.dataclass(eq=False)
class SkinningField:
    """One fit's warp between the canonical (rest) pose and its posed surface (metres).

    Attributes:
        rest: (N, 3) float, the canonical vertices (a window's reference shape, the model frame).
        posed: (N, 3) float, the same vertices posed by the fit (the world).
        rotations: (N, 3, 3) float, each vertex's skinning rotation, rest -> posed.
    """

    rest: np.ndarray
    posed: np.ndarray
    rotations: np.ndarray

    def __post_init__(self) -> None:
        self._rest_tree = cKDTree(self.rest)
        self._posed_tree = cKDTree(self.posed)

    def _blend(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The warp at canonical points ``q`` (M, 3): their posed places (M, 3) and blended rotations (M, 3, 3)."""
        d, idx = self._rest_tree.query(q, NEIGHBOURS)
        w = np.clip(1.0 - d / np.maximum(d[:, -1:], tol.ZERO), 0.0, None) ** 2
        w[:, 0] = np.maximum(w[:, 0], tol.DEGENERATE)  # a point on its nearest vertex
        w /= w.sum(axis=1, keepdims=True)
        rot = self.rotations[idx]  # (M, K, 3, 3)
        moved = self.posed[idx] + np.einsum("mkij,mkj->mki", rot, q[:, None] - self.rest[idx])
        return np.einsum("mk,mki->mi", w, moved), np.einsum("mk,mkij->mij", w, rot)

    def to_posed(self, q: np.ndarray) -> np.ndarray:
        """(M, 3) canonical points to the fit's pose, (M, 3) world."""
        q = np.asarray(q, dtype=np.float64).reshape(-1, 3)
        return self._blend(q)[0] if len(q) else q.copy()

    def to_canonical(self, p: np.ndarray, normals: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """(M, 3) posed (world) points, and optionally their (M, 3) unit normals, to the canonical pose.

        Returns:
            The (M, 3) canonical points and their (M, 3) unit normals (turned by the inverse of the
            blended rotation there), or ``None`` when no normals were given.
        """
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        if not len(p):
            return p.copy(), None if normals is None else np.zeros((0, 3))
        _, i = self._posed_tree.query(p)
        q = self.rest[i] + np.einsum("mji,mj->mi", self.rotations[i], p - self.posed[i])
        for _ in range(INVERSE_STEPS):
            at, rot = self._blend(q)
            q = q + np.einsum("mji,mj->mi", rot, p - at)
        if normals is None:
            return q, None
        rot = self._blend(q)[1]
        n = np.einsum("mji,mj->mi", rot, np.asarray(normals, dtype=np.float64))
        return q, n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), tol.ZERO)


def vertex_rotations(model: GoatModel, params: FitParams) -> np.ndarray:
    """(N, 3, 3) float: each vertex's skinning rotation (rest -> posed) at ``params``: its joints'
    rotations blended by its skinning weights, the nearest rotation to the blend (polar factor)."""
    with torch.no_grad():
        out = params.forward(model)
        rot = torch.einsum("nj,jab->nab", model.lbs_weights.to(out.transforms.dtype), out.transforms[0, :, :3, :3])
    u, _, vt = np.linalg.svd(rot.double().numpy())
    fix = np.ones((len(u), 3))
    fix[:, 2] = np.sign(np.linalg.det(u @ vt))
    return (u * fix[:, None, :]) @ vt


def skinning_field(model: GoatModel, params: FitParams, posed: np.ndarray, rest: np.ndarray) -> SkinningField:
    """The warp of a fit: ``posed`` (N, 3) its posed vertices (the world), ``rest`` (N, 3) the canonical
    vertices it is to share (a window's reference fit's ``rest_vertices``; the fit's own for one capture)."""
    return SkinningField(np.asarray(rest, np.float64), np.asarray(posed, np.float64), vertex_rotations(model, params))
