"""The parametric goat: an ``nn.Module`` around the pure functions of :mod:`goatlab.model.lbs`.

Every input is explicit (no hidden parameters), which is what an optimiser wants; the arrays of the
model file are registered buffers, so ``.to(dtype)`` and ``.to(device)`` move them together.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from goatlab.model import lbs as L
from goatlab.model.detail_basis import DetailBasis, build_detail_basis
from goatlab.model.model_file import ModelData, load_model
from goatlab.model.pca import ShapePrior

DEFAULT_MODEL_PATH = Path(__file__).resolve().parent.parent / "data" / "goat_model.npz"


@dataclasses.dataclass
class GoatOutput:
    """What :meth:`GoatModel.forward` returns (metres, in the model frame after scale and translation).

    Dict-style access works too: ``out["vertices"]``.
    """

    vertices: Tensor  # (B, N, 3) posed surface
    joints: Tensor  # (B, J, 3) posed joints
    landmarks: Tensor  # (B, 32, 3) annotation landmarks on the posed surface
    keypoints: Tensor  # (B, P, 3) measurement keypoints on the posed surface
    v_shaped: Tensor  # (B, N, 3) shaped surface in the rest pose (before scale and translation)
    transforms: Tensor  # (B, J, 4, 4) skinning transforms (before scale and translation)

    def __getitem__(self, key: str) -> Tensor:
        return getattr(self, key)

    def keys(self) -> Iterator[str]:
        return iter(f.name for f in dataclasses.fields(self))


class GoatModel(nn.Module):
    """SMAL-style goat model: template + shape blend shapes + linear blend skinning.

    Args:
        data: the model arrays (see :class:`goatlab.model.model_file.ModelData`).
        dtype: float32 or float64.
        use_posedirs: apply pose blend shapes when the model file has them.
        breed: fit with this breed's shape prior (the model file's ``breed_*`` fields; refused in one
            line if the file has none of that name); None: the population's, N(0, I).
        shape_prior: a ready prior instead (a goat's own, :mod:`goatlab.herd.goat_prior`); not with
            ``breed``. Its mean and covariance must cover the model's K components.
    """

    def __init__(self, data: ModelData, dtype: torch.dtype = torch.float32, use_posedirs: bool = True,
                 breed: str | None = None, shape_prior: ShapePrior | None = None) -> None:  # fmt: skip
        super().__init__()
        self.data = data
        if shape_prior is not None and breed is not None:
            raise ValueError("give a breed or a ready shape prior, not both")
        self.shape_prior = ShapePrior.of_model(data, breed) if shape_prior is None else shape_prior
        self.shape_prior.check_covers(data.num_betas)
        self.joint_names: tuple[str, ...] = tuple(str(n) for n in data.joint_names)
        self.landmark_names: tuple[str, ...] = tuple(str(n) for n in data.landmark_names)
        self.keypoint_names: tuple[str, ...] = tuple(str(n) for n in data.keypoint_names)
        self.parents: tuple[int, ...] = tuple(int(p) for p in data.parents)

        def buf(name: str, arr: np.ndarray, float_: bool = True) -> None:
            t = torch.as_tensor(np.ascontiguousarray(arr))
            self.register_buffer(name, t.to(dtype) if float_ else t.long(), persistent=False)

        buf("v_template", data.v_template)
        buf("faces", data.f, float_=False)
        buf("shapedirs", data.shapedirs)
        buf("shape_std", data.shape_std)
        buf("J_regressor", data.J_regressor)
        buf("lbs_weights", data.weights)
        buf("landmark_faces", data.landmark_faces, float_=False)
        buf("landmark_bary", data.landmark_bary)
        buf("keypoint_faces", data.keypoint_faces, float_=False)
        buf("keypoint_bary", data.keypoint_bary)
        self._detail: DetailBasis | None = None  # built on first use (detail_basis)
        self._detail_dirs: Tensor | None = None
        self.posedirs: Tensor | None
        if use_posedirs and data.posedirs is not None:
            buf("posedirs", data.posedirs)
        else:
            self.posedirs = None

    @classmethod
    def load(cls, path: str | os.PathLike | None = None, **kwargs) -> GoatModel:
        """Load a model file (the shipped template when ``path`` is None)."""
        return cls(load_model(DEFAULT_MODEL_PATH if path is None else path), **kwargs)

    def with_shape_prior(self, prior: ShapePrior) -> GoatModel:
        """The same model (its arrays, dtype and pose blend shapes, and its detail basis once built)
        under another shape prior."""
        model = GoatModel(self.data, self.v_template.dtype, self.posedirs is not None, shape_prior=prior)
        model._detail = self._detail  # the template's, whatever the prior: not built twice
        return model

    @property
    def detail_basis(self) -> DetailBasis:
        """The template's detail basis (:mod:`goatlab.model.detail_basis`), built on first use (about
        half a second) and kept."""
        if self._detail is None:
            self._detail = build_detail_basis(self.data)
        return self._detail

    @property
    def detail_dirs(self) -> Tensor:
        """(N, 3, M) metres per unit detail coefficient: the detail fields along the template's normals,
        in the model's dtype (blend shapes of the detail coefficients, as ``shapedirs`` of the betas)."""
        t = self.v_template
        if self._detail_dirs is None or self._detail_dirs.dtype != t.dtype or self._detail_dirs.device != t.device:
            b = self.detail_basis
            dirs = b.fields[:, None, :] * b.normals[:, :, None]
            self._detail_dirs = torch.as_tensor(dirs, dtype=t.dtype, device=t.device)
        return self._detail_dirs

    @property
    def num_detail(self) -> int:
        """M, the detail basis's fields (builds the basis: :attr:`detail_basis`)."""
        return self.detail_basis.modes

    def detail_displacements(self, detail: Tensor) -> Tensor:
        """(B, N, 3) metres: the rest-pose displacement of detail coefficients (B, M)."""
        return L.blend_shapes(detail.to(self.v_template.dtype), self.detail_dirs)

    @property
    def num_betas(self) -> int:
        return int(self.shapedirs.shape[2])

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def zero_params(self, batch_size: int = 1) -> dict[str, Tensor]:
        """Rest-pose, mean-shape parameters for ``forward``."""
        z = self.v_template.new_zeros
        return {
            "betas": z(batch_size, self.num_betas),
            "pose": z(batch_size, self.num_joints, 3),
            "transl": z(batch_size, 3),
            "scale": self.v_template.new_ones(batch_size, 1),
        }

    def forward_shape(self, betas: Tensor) -> Tensor:
        """Shaped rest-pose vertices, (B, N, 3), from betas (B, K') with K' <= K."""
        k = betas.shape[1]
        return self.v_template + L.blend_shapes(betas, self.shapedirs[:, :, :k])

    def forward(
        self,
        betas: Tensor | None = None,
        pose: Tensor | None = None,
        transl: Tensor | None = None,
        scale: Tensor | None = None,
        displacements: Tensor | None = None,
    ) -> GoatOutput:
        """Pose and shape the goat.

        Args:
            betas: (B, K') shape coefficients, standard normal under the shape prior (K' <= K).
            pose: (B, J, 3) or (B, 3 J) axis-angle per joint relative to its parent; joint 0 (pelvis)
                is the global orientation, about the pelvis joint.
            transl: (B, 3) translation, metres.
            scale: (B, 1) or (B,) uniform scale about the origin, applied before translation.
            displacements: (B, N, 3) per-vertex rest-pose offsets (metres), moving the surface but
                not the joints; ``v_shaped`` then is the displaced rest surface.

        Returns:
            :class:`GoatOutput`.
        """
        given = [t for t in (betas, pose, transl, scale) if t is not None]
        b = given[0].shape[0] if given else 1
        dtype = self.v_template.dtype
        if betas is None:
            betas = self.v_template.new_zeros(b, self.num_betas)
        if pose is None:
            pose = self.v_template.new_zeros(b, self.num_joints, 3)
        pose = pose.reshape(b, self.num_joints, 3).to(dtype)
        betas = betas.to(dtype)
        k = betas.shape[1]
        verts, joints, v_shaped, transforms = L.lbs(
            betas, pose, self.v_template, self.shapedirs[:, :, :k], self.J_regressor, self.parents,
            self.lbs_weights, self.posedirs, displacements,
        )  # fmt: skip
        if scale is not None:
            s = scale.reshape(b, 1, 1).to(dtype)
            verts, joints = verts * s, joints * s
        if transl is not None:
            t = transl.reshape(b, 1, 3).to(dtype)
            verts, joints = verts + t, joints + t
        landmarks = L.vertices2landmarks(verts, self.faces, self.landmark_faces, self.landmark_bary)
        keypoints = L.vertices2landmarks(verts, self.faces, self.keypoint_faces, self.keypoint_bary)
        return GoatOutput(verts, joints, landmarks, keypoints, v_shaped, transforms)
