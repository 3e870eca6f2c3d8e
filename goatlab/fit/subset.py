"""The goat model evaluated on a subset of its vertices: fast enough for live single-view tracking.

Linear blend skinning is per vertex, and the joints are linear in the shape coefficients, so a fit
that only looks at a few thousand vertices need not skin all of them. With the joint regressor folded
into the shape space (``J = J_template + J_dirs @ betas``, exact) and normals skinned with the
blended rotations (exact for a rigid part, a close approximation at the joints), one step costs about
a tenth of a full-mesh step on the 14,394-vertex template.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch import Tensor

from goatlab.fit.losses import vertex_normals
from goatlab.model import lbs as L
from goatlab.model.goat_model import GoatModel


@dataclasses.dataclass
class SubsetOutput:
    """Posed subset (metres, output frame): vertices, normals, joints, landmarks."""

    vertices: Tensor  # (B, n, 3)
    normals: Tensor  # (B, n, 3) unit
    joints: Tensor  # (B, J, 3)
    landmarks: Tensor  # (B, L, 3)


class SubsetGoat:
    """``model`` restricted to ``vertex_ids`` (plus the vertices its landmarks need).

    Args:
        model: the full goat model.
        vertex_ids: (n,) vertices to evaluate.
    """

    def __init__(self, model: GoatModel, vertex_ids: np.ndarray) -> None:
        self.model = model
        faces = model.faces.numpy()
        lm_vertices = faces[model.landmark_faces.numpy()]  # (L, 3)
        ids = np.unique(np.concatenate([np.asarray(vertex_ids), lm_vertices.ravel()]))
        self.vertex_ids = ids
        where = {int(v): i for i, v in enumerate(ids)}
        self._lm_local = torch.as_tensor(np.vectorize(where.get)(lm_vertices))
        self._lm_bary = model.landmark_bary
        idx = torch.as_tensor(ids)
        self.v_template = model.v_template[idx]
        self.shapedirs = model.shapedirs[idx]
        self.weights = model.lbs_weights[idx]
        self.rest_normals = vertex_normals(model.v_template, model.faces)[idx]
        self.j_template = model.J_regressor @ model.v_template  # (J, 3)
        self.j_dirs = torch.einsum("jn,nck->jck", model.J_regressor, model.shapedirs)  # (J, 3, K)
        self.parents = model.parents

    def __call__(self, betas: Tensor, pose: Tensor, transl: Tensor, scale: Tensor) -> SubsetOutput:
        """Like :meth:`GoatModel.forward` (betas (B, K'), pose (B, J, 3), transl (B, 3), scale (B, 1))."""
        k = betas.shape[1]
        v_shaped = self.v_template + L.blend_shapes(betas, self.shapedirs[:, :, :k])
        j_rest = self.j_template + torch.einsum("bk,jck->bjc", betas, self.j_dirs[:, :, :k])
        rot = L.batch_rodrigues(pose)
        joints, rel = L.batch_rigid_transform(rot, j_rest, self.parents)
        verts = L.skin_vertices(v_shaped, self.weights, rel)
        blended = torch.einsum("nj,bjxy->bnxy", self.weights, rel[:, :, :3, :3])
        normals = torch.nn.functional.normalize(torch.einsum("bnxy,ny->bnx", blended, self.rest_normals), dim=-1)
        s = scale.reshape(-1, 1, 1)
        t = transl.reshape(-1, 1, 3)
        verts, joints = verts * s + t, joints * s + t
        tri = verts[:, self._lm_local]  # (B, L, 3, 3)
        landmarks = (tri * self._lm_bary[None, :, :, None]).sum(dim=2)
        return SubsetOutput(verts, normals, joints, landmarks)




def spread_vertices(model: GoatModel, count: int, seed: int = 0) -> np.ndarray:
    """About ``count`` vertex ids spread evenly over the surface (farthest-point-like, by voxel grid)."""
    v = model.v_template.numpy().astype(float)
    area = float(np.prod(np.ptp(v, axis=0)[[0, 2]]))
    cell = np.sqrt(1.6 * area / count)
    keys = np.floor(v / cell).astype(np.int64)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(v))
    _, first = np.unique(keys[order], axis=0, return_index=True)
    return np.sort(order[first])
