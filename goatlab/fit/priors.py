"""Priors of a fit: anatomical joint limits, the shape prior and a collision term between body parts.

Joint rotations are axis-angle in the parent's frame; the model frame is +X to the head, +Y to the
left, +Z up, so the Y component is flexion / extension of the legs and the neck's nodding, X the roll
(abduction of a leg) and Z the yaw. The limits are generous ranges of a walking, grazing doe (looser
than anatomy allows, so a fit is only pushed back when it is clearly wrong).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor

from goatlab import tolerances as tol
from goatlab.fit.optimise import UNIT
from goatlab.fit.stages import Stage
from goatlab.model.pca import ShapePrior
from goatlab.model.skeleton import JOINT_NAMES

if TYPE_CHECKING:
    from goatlab.model.model_file import ModelData

# (x, y, z) half ranges or (low, high) per component, radians.
_SPINE = ((-0.15, 0.15), (-0.25, 0.25), (-0.2, 0.2))
_LIMITS: dict[str, tuple[tuple[float, float], ...]] = {
    "spine_lumbar": _SPINE,
    "spine_thoracic": _SPINE,
    "withers": _SPINE,
    "belly": ((-0.1, 0.1), (-0.15, 0.15), (-0.1, 0.1)),
    "neck_base": ((-0.35, 0.35), (-0.9, 0.8), (-0.7, 0.7)),
    "neck_mid": ((-0.35, 0.35), (-0.9, 0.8), (-0.7, 0.7)),
    "head": ((-0.5, 0.5), (-0.9, 0.9), (-0.7, 0.7)),
    "jaw": ((-0.05, 0.05), (-0.3, 0.1), (-0.05, 0.05)),
    "ear": ((-0.9, 0.9), (-0.9, 0.9), (-0.9, 0.9)),
    "tail": ((-0.8, 0.8), (-0.9, 0.9), (-0.8, 0.8)),
    "scapula": ((-0.12, 0.12), (-0.4, 0.4), (-0.12, 0.12)),
    "shoulder": ((-0.25, 0.25), (-0.9, 0.9), (-0.25, 0.25)),
    "elbow": ((-0.12, 0.12), (-1.3, 0.3), (-0.12, 0.12)),
    "carpus": ((-0.12, 0.12), (-0.15, 2.0), (-0.12, 0.12)),
    "fore_fetlock": ((-0.12, 0.12), (-0.6, 1.6), (-0.12, 0.12)),
    "fore_hoof": ((-0.2, 0.2), (-0.7, 0.7), (-0.2, 0.2)),
    "hip": ((-0.3, 0.3), (-0.9, 0.9), (-0.25, 0.25)),
    "stifle": ((-0.12, 0.12), (-0.3, 1.3), (-0.12, 0.12)),
    "hock": ((-0.12, 0.12), (-1.3, 0.3), (-0.12, 0.12)),
    "hind_fetlock": ((-0.12, 0.12), (-0.6, 1.6), (-0.12, 0.12)),
    "hind_hoof": ((-0.2, 0.2), (-0.7, 0.7), (-0.2, 0.2)),
    "udder": ((-0.2, 0.2), (-0.25, 0.25), (-0.15, 0.15)),
    "udder_half": ((-0.2, 0.2), (-0.2, 0.2), (-0.15, 0.15)),
    "teat": ((-0.5, 0.5), (-0.5, 0.5), (-0.3, 0.3)),
}


def _limit_key(name: str) -> str:
    base = name[:-2] if name.endswith(("_l", "_r")) else name
    return "tail" if base.startswith("tail") else base


def joint_limits(joint_names: tuple[str, ...] = JOINT_NAMES) -> tuple[np.ndarray, np.ndarray]:
    """(J, 3) lower and upper axis-angle limits per joint (radians); the root is free (+-inf)."""
    lo = np.full((len(joint_names), 3), -np.inf)
    hi = np.full((len(joint_names), 3), np.inf)
    for j, name in enumerate(joint_names):
        key = _limit_key(name)
        if key in _LIMITS:
            lim = np.asarray(_LIMITS[key], float)
            if name.endswith("_r"):  # mirror: roll and yaw change sign on the right side
                lim[[0, 2]] = -lim[[0, 2]][:, ::-1]
            lo[j], hi[j] = lim[:, 0], lim[:, 1]
    return lo, hi


def joint_limit_loss(pose: Tensor, lower: Tensor, upper: Tensor) -> Tensor:
    """Squared excess of ``pose`` (B, J, 3) beyond the limits (J, 3), summed over joints, mean over B."""
    body = pose[:, 1:]
    excess = torch.relu(body - upper[1:]) + torch.relu(lower[1:] - body)
    return (excess**2).sum(dim=(1, 2)).mean()


def pose_l2(pose: Tensor) -> Tensor:
    """Squared norm of the non-root joint rotations (B, J, 3), mean over B: stay near the rest pose."""
    return (pose[:, 1:] ** 2).sum(dim=(1, 2)).mean()


# Leg chains whose vertices must stay out of the other legs and the udder.
_CHAINS = {
    "fore_l": ("shoulder_l", "elbow_l", "carpus_l", "fore_fetlock_l", "fore_hoof_l"),
    "fore_r": ("shoulder_r", "elbow_r", "carpus_r", "fore_fetlock_r", "fore_hoof_r"),
    "hind_l": ("stifle_l", "hock_l", "hind_fetlock_l", "hind_hoof_l"),
    "hind_r": ("stifle_r", "hock_r", "hind_fetlock_r", "hind_hoof_r"),
    "udder": ("udder", "udder_half_l", "udder_half_r"),
}
_COLLIDING = (("fore_l", "fore_r"), ("hind_l", "hind_r"), ("udder", "hind_l"), ("udder", "hind_r"))


@dataclasses.dataclass
class CollisionModel:
    """Capsules of the leg bones and the udder, and the vertices that must stay out of them.

    Each capsule is a bone (joint a -> joint b) with a radius: the median distance of the bone's
    vertices from it in the rest pose, scaled by ``shrink`` so touching skin is not a collision.
    """

    bone_a: np.ndarray  # (C,) joint index of the capsule's start
    bone_b: np.ndarray  # (C,) joint index of its end
    radius: np.ndarray  # (C,) metres
    group: np.ndarray  # (C,) index into groups
    vertex_ids: list[np.ndarray]  # per group, (n_g,) vertices of the group
    pairs: tuple[tuple[int, int], ...]  # (vertex group, capsule group)
    # entries(), made once (a tracking step asks for them at every evaluation); a model with other
    # vertex groups is a new one (dataclasses.replace), which makes its own
    _entries: tuple[np.ndarray, np.ndarray, np.ndarray] | None = dataclasses.field(
        default=None, init=False, repr=False, compare=False)

    @classmethod
    def build(
        cls, v_rest: np.ndarray, joints_rest: np.ndarray, weights: np.ndarray, parents: np.ndarray,
        joint_names: tuple[str, ...] = JOINT_NAMES, shrink: float = 0.85,
    ) -> CollisionModel:  # fmt: skip
        """From the rest surface (N, 3), rest joints (J, 3) and skinning weights (N, J)."""
        index = {n: i for i, n in enumerate(joint_names)}
        dominant = weights.argmax(axis=1)
        groups = list(_CHAINS)
        a, b, r, g, vids = [], [], [], [], []
        for gi, name in enumerate(groups):
            chain = [index[j] for j in _CHAINS[name]]
            vids.append(np.flatnonzero(np.isin(dominant, chain)))
            for j in chain:
                pa = int(parents[j])
                own = np.flatnonzero(dominant == pa) if pa in chain else np.flatnonzero(dominant == j)
                if len(own) == 0:
                    continue
                d = _segment_distance(v_rest[own], joints_rest[pa], joints_rest[j])
                a.append(pa)
                b.append(j)
                r.append(float(np.median(d)) * shrink)
                g.append(gi)
        pairs = []
        for x, y in _COLLIDING:
            pairs += [(groups.index(x), groups.index(y)), (groups.index(y), groups.index(x))]
        return cls(np.array(a), np.array(b), np.array(r), np.array(g), vids, tuple(pairs))

    @classmethod
    def of_model(cls, data: ModelData) -> CollisionModel:
        """The capsules of a model file's rest pose (its template, joints, weights and names)."""
        names = tuple(str(n) for n in data.joint_names)
        return cls.build(data.v_template, data.J_regressor @ data.v_template, data.weights, data.parents, names)

    def loss(self, vertices: Tensor, joints: Tensor) -> Tensor:
        """Mean squared penetration depth (m^2) of vertices (B, N, 3) into capsules (joints (B, J, 3)):
        per (vertex group, capsule group) pair, the penetrations summed over its vertices and capsules
        and divided by its vertex count; summed over the pairs, averaged over the batch. Every pair in
        one batched gather (a live tracking step pays per operation, not per vertex)."""
        vid, cap, per_vertex = self.entries()
        v = vertices[:, vid]  # (B, E, 3), one entry per (vertex, capsule) of a colliding pair
        pa, pb = joints[:, self.bone_a[cap]], joints[:, self.bone_b[cap]]
        ab = pb - pa
        t = ((v - pa) * ab).sum(-1) / (ab**2).sum(-1).clamp_min(tol.ZERO)
        d = (v - (pa + t.clamp(0, 1)[..., None] * ab)).norm(dim=-1)  # (B, E)
        rad = torch.as_tensor(self.radius[cap], dtype=vertices.dtype)
        weight = torch.as_tensor(per_vertex, dtype=vertices.dtype)
        return ((torch.relu(rad - d) ** 2) * weight).sum(dim=1).mean()

    def entries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(E,) vertex ids, capsule ids and weights (1 / the pair's vertex count) of every (vertex,
        capsule) combination of :attr:`pairs` (computed on the first call)."""
        if self._entries is not None:
            return self._entries
        vid, cap, weight = [], [], []
        for vg, cg in self.pairs:
            caps = np.flatnonzero(self.group == cg)
            ids = self.vertex_ids[vg]
            vid.append(np.repeat(ids, len(caps)))
            cap.append(np.tile(caps, len(ids)))
            weight.append(np.full(len(ids) * len(caps), 1.0 / max(len(ids), 1)))
        self._entries = (np.concatenate(vid).astype(np.int64), np.concatenate(cap).astype(np.int64),
                         np.concatenate(weight))  # fmt: skip
        return self._entries


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (N,) of points (N, 3) from the segment a-b."""
    ab = b - a
    t = np.clip((points - a) @ ab / max(float(ab @ ab), tol.ZERO), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


@dataclasses.dataclass
class Priors:
    """The prior terms both fitters share: joint limits, pose norm, shape prior and leg collisions."""

    lower: Tensor  # (J, 3) joint limits, radians
    upper: Tensor  # (J, 3)
    collision: CollisionModel  # its vertex ids index the vertices that :meth:`terms` is given
    shape: ShapePrior  # the shape coefficients' Gaussian (the model's: population or breed)

    @classmethod
    def build(cls, joint_names: tuple[str, ...], collision: CollisionModel, dtype: torch.dtype,
              shape: ShapePrior) -> Priors:  # fmt: skip
        lo, hi = joint_limits(joint_names)
        return cls(torch.as_tensor(lo, dtype=dtype), torch.as_tensor(hi, dtype=dtype), collision, shape)

    def terms(self, stage: Stage, pose: Tensor, betas: Tensor, vertices: Tensor, joints: Tensor) -> dict[str, Tensor]:
        """The unweighted prior terms (units of :mod:`goatlab.fit.stages`) whose weight in ``stage`` is
        not zero, in a fixed order: collision, pose_limits, pose_l2, shape.

        Args:
            pose: (B, J, 3) axis-angle, the root first.
            betas: (B, K) shape coefficients.
            vertices: (B, N, 3) posed vertices, metres; joints (B, J, 3) posed joints.
        """
        w = stage.weight
        terms: dict[str, Tensor] = {}
        if w("collision"):
            terms["collision"] = self.collision.loss(vertices, joints) / UNIT**2
        if w("pose_limits"):
            terms["pose_limits"] = joint_limit_loss(pose, self.lower, self.upper)
        if w("pose_l2"):
            terms["pose_l2"] = pose_l2(pose)
        if w("shape"):
            terms["shape"] = self.shape.loss(betas)
        return terms


def detail_terms(detail: Tensor, eigenvalues: np.ndarray) -> dict[str, Tensor]:
    """The detail coefficients' priors (dimensionless, as every term: cm^2 of displacement):
    ``detail_size``, the displacement's mean square over the detail region (each field is 1 cm RMS,
    the fields orthogonal: ``sum c_i^2``), and ``detail_smooth``, its mean squared gradient in units of
    the smoothest field's (``sum (lambda_i / lambda_1) c_i^2``): together a Gaussian prior whose
    variance falls with each field's roughness (:mod:`goatlab.model.detail_basis`).

    Args:
        detail: (B, M) coefficients.
        eigenvalues: (M,) 1/m^2, ascending, the fields' (:attr:`goatlab.model.detail_basis.DetailBasis.eigenvalues`).
    """
    rough = torch.as_tensor(eigenvalues / eigenvalues[0], dtype=detail.dtype)
    c2 = detail**2
    return {"detail_size": c2.sum(dim=1).mean(), "detail_smooth": (rough * c2).sum(dim=1).mean()}
