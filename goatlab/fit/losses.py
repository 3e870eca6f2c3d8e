"""Data and regularisation terms shared by scan registration and single-view fitting.

Nearest neighbours come from scipy's cKDTree on detached positions (refreshed every few steps);
the loss is then a torch function of the gathered pairs. This is about 60x faster on CPU than a
dense ``torch.cdist`` over scan x mesh and needs no GPU.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import torch
from scipy.spatial import cKDTree
from torch import Tensor

from goatlab import tolerances as tol


def face_normals(vertices: Tensor, faces: Tensor) -> Tensor:
    """Unit face normals (F, 3) of a mesh (N, 3)."""
    v0, v1, v2 = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    return torch.nn.functional.normalize(torch.cross(v1 - v0, v2 - v0, dim=1), dim=1)


def vertex_normals(vertices: Tensor, faces: Tensor) -> Tensor:
    """Area-weighted unit vertex normals (N, 3) of a mesh (N, 3)."""
    v0, v1, v2 = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    fn = torch.cross(v1 - v0, v2 - v0, dim=1)
    n = torch.zeros_like(vertices).index_add_(0, faces[:, 0], fn).index_add_(0, faces[:, 1], fn)
    return torch.nn.functional.normalize(n.index_add_(0, faces[:, 2], fn), dim=1)


def geman_mcclure(r2: Tensor | np.ndarray, sigma: float) -> Tensor | np.ndarray:
    """Robust kernel of squared residuals (metres^2): ~r^2 near 0, saturating at sigma^2 beyond sigma
    (torch tensors, or numpy arrays for :mod:`goatlab.fit.pose_energy`)."""
    s2 = sigma * sigma
    return s2 * r2 / (r2 + s2)


@dataclasses.dataclass
class Pairs:
    """Matched pairs: model vertices (indices) against fixed target points with their normals."""

    vertex: np.ndarray  # (P,) model vertex index
    target: Tensor  # (P, 3) fixed positions, metres
    normal: Tensor  # (P, 3) fixed unit normals

    @classmethod
    def of(cls, vertex: np.ndarray, target: np.ndarray, normal: np.ndarray, dtype: torch.dtype) -> Pairs:
        return cls(vertex, torch.as_tensor(target, dtype=dtype), torch.as_tensor(normal, dtype=dtype))


def nearest_pairs(
    query: np.ndarray, query_normals: np.ndarray, tree: cKDTree, tree_normals: np.ndarray,
    max_distance: float, min_cos: float = 0.3,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Each query point's nearest tree point, kept when near and facing the same way.

    Args:
        query, query_normals: (Q, 3) positions and unit normals.
        tree: cKDTree over T points with unit ``tree_normals`` (T, 3).
        max_distance: pairs further apart are dropped (holes, outliers), metres.
        min_cos: pairs whose normals disagree more than this are dropped (the far side of a leg).

    Returns:
        (P,) query indices and (P,) tree indices of the kept pairs.
    """
    dist, idx = tree.query(query, distance_upper_bound=max_distance, workers=1)
    ok = np.isfinite(dist)
    idx = np.where(ok, idx, 0)
    ok &= (query_normals * tree_normals[idx]).sum(axis=1) >= min_cos
    keep = np.flatnonzero(ok)
    return keep, idx[keep]


TANGENTIAL = 0.1  # pair_loss's share of the in-plane offset


def pair_loss(vertices: Tensor, pairs: Pairs, sigma: float, tangential: float = TANGENTIAL) -> Tensor:
    """Robust point-to-plane distance of matched pairs (model vertices (N, 3) gathered by ``pairs``).

    The residual is along the fixed normal, plus ``tangential`` times the in-plane offset so pairs
    cannot slide freely; the mean of the Geman-McClure kernel (metres^2), 0 when nothing matched.
    """
    if len(pairs.vertex) == 0:
        return vertices.new_zeros(())
    d = vertices[torch.as_tensor(pairs.vertex)] - pairs.target
    along = (d * pairs.normal).sum(dim=1)
    r2 = along**2 + tangential * ((d**2).sum(dim=1) - along**2)
    return geman_mcclure(r2, sigma).mean()


def landmark_loss(predicted: Tensor, target: Tensor, weights: Tensor) -> Tensor:
    """Weighted mean squared distance (metres^2) of landmarks (B, L, 3) to targets (L, 3)."""
    r2 = ((predicted - target) ** 2).sum(dim=-1)
    return (r2 * weights).sum(dim=-1).mean() / weights.sum().clamp_min(tol.ZERO)


@dataclasses.dataclass
class MeshRegulariser:
    """Smoothness of a displacement field on a fixed topology: Laplacian, edge length, normals.

    Built once per topology (sparse uniform Laplacian, edge list and adjacent face pairs).
    """

    laplacian: Tensor  # sparse (N, N): x - mean of neighbours
    edges: Tensor  # (E, 2)
    face_pairs: Tensor  # (P, 2) faces sharing an edge

    @classmethod
    def build(cls, faces: np.ndarray, num_vertices: int, dtype: torch.dtype = torch.float32) -> MeshRegulariser:
        """From faces (F, 3) of a mesh with ``num_vertices`` vertices."""
        e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        e = np.unique(np.sort(e, axis=1), axis=0)
        adj = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                            shape=(num_vertices, num_vertices)).tocsr()  # fmt: skip
        deg = np.asarray(adj.sum(axis=1)).ravel()
        lap = (sp.eye(num_vertices) - sp.diags(1.0 / np.maximum(deg, 1)) @ adj).tocoo()
        lap_t = torch.sparse_coo_tensor(np.vstack([lap.row, lap.col]), lap.data, lap.shape, dtype=dtype, check_invariants=False).coalesce()
        # Faces sharing an edge: sort the directed half-edges by their undirected key.
        half = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        key = np.sort(half, axis=1)
        fid = np.tile(np.arange(len(faces)), 3)
        order = np.lexsort((key[:, 1], key[:, 0]))
        k, f = key[order], fid[order]
        same = np.all(k[1:] == k[:-1], axis=1)
        pairs = np.stack([f[:-1][same], f[1:][same]], axis=1)
        return cls(lap_t, torch.as_tensor(e), torch.as_tensor(pairs))

    def laplacian_loss(self, displacement: Tensor, stiffness: Tensor | None = None) -> Tensor:
        """Mean squared Laplacian (metres^2) of a displacement field (N, 3), each vertex's weighted
        by ``stiffness`` (N, 1) when given (stiffer legs, ears and tail)."""
        lap2 = torch.sparse.mm(self.laplacian, displacement) ** 2
        return (lap2 if stiffness is None else stiffness * lap2).sum(dim=1).mean()

    def edge_loss(self, vertices: Tensor, reference: Tensor) -> Tensor:
        """Mean squared change of edge lengths (metres^2) from ``reference`` (N, 3) to ``vertices``."""
        a, b = self.edges[:, 0], self.edges[:, 1]
        return (((vertices[a] - vertices[b]).norm(dim=1) - (reference[a] - reference[b]).norm(dim=1)) ** 2).mean()

    def normal_loss(self, vertices: Tensor, faces: Tensor, reference: Tensor) -> Tensor:
        """Mean change of the dihedral cosine between adjacent faces from ``reference`` to ``vertices``."""
        def bend(v: Tensor) -> Tensor:
            n = face_normals(v, faces)
            return (n[self.face_pairs[:, 0]] * n[self.face_pairs[:, 1]]).sum(dim=1)

        return torch.relu(bend(reference).detach() - bend(vertices)).mean()
