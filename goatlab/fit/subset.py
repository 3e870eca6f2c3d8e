"""The goat model evaluated on a subset of its vertices: fast enough for live single-view tracking.

Linear blend skinning is per vertex, and the joints are linear in the shape coefficients, so a fit
that only looks at a few thousand vertices need not skin all of them. :class:`SubsetGoat` slices the
model's arrays (template, shape and pose blend shapes, skinning weights) to the subset, folds the
joint regressor into the shape space (``J = J_template + J_dirs @ betas``, exact) and calls the same
:func:`goatlab.model.lbs.lbs` as :class:`goatlab.model.GoatModel`, so the subset's vertices are the
full model's. Normals are skinned with the blended rotations (exact for a rigid part, a close
approximation at the joints). One step costs about a tenth of a full-mesh step on the 14,394-vertex
template.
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
    """Posed subset (metres, output frame): vertices, normals, joints, landmarks; and what the
    skinning started from, for a Gauss-Newton step's Jacobians (:mod:`goatlab.fit.gauss_newton`)."""

    vertices: Tensor  # (B, n, 3)
    normals: Tensor  # (B, n, 3) unit
    joints: Tensor  # (B, J, 3)
    landmarks: Tensor  # (B, L, 3)
    rest: Tensor | None = None  # (B, n, 3) the shaped rest-pose vertices, before scale and translation
    transforms: Tensor | None = None  # (B, J, 4, 4) the skinning transforms (of rest-pose points)


class SubsetGoat:
    """``model`` restricted to ``vertex_ids`` (plus the vertices its landmarks need).

    Args:
        model: the full goat model (its pose blend shapes too, when it has them).
        vertex_ids: (n,) vertices to evaluate.
    """

    def __init__(self, model: GoatModel, vertex_ids: np.ndarray) -> None:
        self.model = model
        faces = model.faces.numpy()
        lm_vertices = faces[model.landmark_faces.numpy()]  # (L, 3)
        ids = np.unique(np.concatenate([np.asarray(vertex_ids), lm_vertices.ravel()]))
        self.vertex_ids = ids
        # The landmarks' triangles in subset numbering: landmark l lies on "face" l of this table.
        local = np.searchsorted(ids, lm_vertices)
        self.landmark_faces = torch.as_tensor(local, dtype=torch.int64)  # (L, 3)
        self.landmark_index = torch.arange(len(local))  # (L,)
        self.landmark_bary = model.landmark_bary  # (L, 3)
        idx = torch.as_tensor(ids)
        self.v_template = model.v_template[idx]  # (n, 3)
        self.shapedirs = model.shapedirs[idx]  # (n, 3, K)
        self.posedirs = None if model.posedirs is None else model.posedirs[idx]  # (n, 3, 9 (J - 1))
        self.weights = model.lbs_weights[idx]  # (n, J)
        self.rest_normals = vertex_normals(model.v_template, model.faces)[idx]  # (n, 3)
        self.j_template, self.j_dirs = L.fold_joint_regressor(model.J_regressor, model.v_template, model.shapedirs)
        self.parents = model.parents
        self._detail_dirs: Tensor | None = None  # the detail basis on the subset, sliced on first use

    @property
    def detail_dirs(self) -> Tensor:
        """(n, 3, M) the model's detail blend shapes (:attr:`GoatModel.detail_dirs`) on the subset."""
        if self._detail_dirs is None:
            self._detail_dirs = self.model.detail_dirs[torch.as_tensor(self.vertex_ids)]
        return self._detail_dirs

    def rest_shape(self, betas: Tensor, detail: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """(B, n, 3) the shaped rest surface (the detail's offsets in) and (B, J, 3) the rest joints, as
        :func:`goatlab.model.lbs.lbs` shapes them before posing (betas (B, K'), ``detail`` (B, M))."""
        k = betas.shape[1]
        rest = self.v_template[None].to(betas.dtype) + L.blend_shapes(betas, self.shapedirs[:, :, :k].to(betas.dtype))
        joints = self.j_template[None].to(betas.dtype) + L.blend_shapes(betas, self.j_dirs[:, :, :k].to(betas.dtype))
        if detail is not None:
            rest = rest + L.blend_shapes(detail.to(betas.dtype), self.detail_dirs.to(betas.dtype))
        return rest, joints

    def __call__(self, betas: Tensor, pose: Tensor, transl: Tensor, scale: Tensor,
                 detail: Tensor | None = None) -> SubsetOutput:  # fmt: skip
        """Like :meth:`GoatModel.forward` (betas (B, K'), pose (B, J, 3), transl (B, 3), scale (B, 1));
        ``detail`` (B, M) the detail coefficients (:mod:`goatlab.model.detail_basis`), None: none."""
        k = betas.shape[1]
        offsets = None if detail is None else L.blend_shapes(detail.to(betas.dtype), self.detail_dirs.to(betas.dtype))
        verts, joints, rest, rel = L.lbs(
            betas, pose, self.v_template, self.shapedirs[:, :, :k], (self.j_template, self.j_dirs[:, :, :k]),
            self.parents, self.weights, self.posedirs, offsets,
        )  # fmt: skip
        normals = L.skin_normals(self.rest_normals, self.weights, rel)
        s = scale.reshape(-1, 1, 1)
        t = transl.reshape(-1, 1, 3)
        verts, joints = verts * s + t, joints * s + t
        landmarks = L.vertices2landmarks(verts, self.landmark_faces, self.landmark_index, self.landmark_bary)
        return SubsetOutput(verts, normals, joints, landmarks, rest, rel)


HOOVES = ("fore_hoof_l", "fore_hoof_r", "hind_hoof_l", "hind_hoof_r")
HOOF_BOTTOM_M = 0.02  # a hoof's vertices this close to its lowest point in the rest pose: sole, toe, heel


def spread_vertices(model: GoatModel, count: int, seed: int = 0) -> np.ndarray:
    """About ``count`` vertex ids spread evenly over the surface (farthest-point-like, by voxel grid),
    and every vertex of each hoof's bottom (:func:`hoof_bottoms`): a hoof turned in a fit puts its
    toe or heel lowest, and the floor must see it (with the soles alone, fits stood their hind toes
    14 mm into the floor and measured the withers 10-16 mm high)."""
    v = model.v_template.numpy().astype(float)
    area = float(np.prod(np.ptp(v, axis=0)[[0, 2]]))
    cell = np.sqrt(1.6 * area / count)
    keys = np.floor(v / cell).astype(np.int64)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(v))
    _, first = np.unique(keys[order], axis=0, return_index=True)
    return np.union1d(order[first], np.concatenate(hoof_bottoms(model)))


def hoof_bottoms(model: GoatModel) -> list[np.ndarray]:
    """Per hoof of :data:`HOOVES`, the ids of its vertices (dominant skinning joint) within
    :data:`HOOF_BOTTOM_M` of its lowest point in the rest pose: the sole, the toe and the heel."""
    dominant = model.lbs_weights.argmax(dim=1).numpy()
    z = model.v_template[:, 2].numpy()
    out = []
    for name in HOOVES:
        ids = np.flatnonzero(dominant == model.joint_names.index(name))
        out.append(ids[z[ids] <= z[ids].min() + HOOF_BOTTOM_M])
    return out
