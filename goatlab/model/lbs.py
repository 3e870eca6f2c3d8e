"""Pure, batched torch functions of the parametric model (SMPL/SMAL style).

No state, no I/O: every function takes its arrays explicitly, works for float32 and float64 and any
batch size B, and is differentiable. Shapes use B (batch), N (vertices), J (joints), K (shape
components), L (landmarks). Lengths are in metres, angles in radians (axis-angle vectors).

:func:`lbs` is the one forward pass: :class:`goatlab.model.GoatModel` calls it on the whole mesh and
:class:`goatlab.fit.subset.SubsetGoat` on a vertex subset (with the joint regressor folded into the
shape space, :func:`fold_joint_regressor`). :func:`surface_points` is the numpy twin of
:func:`vertices2landmarks`, for one mesh as numpy arrays (the model file, the template build).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from goatlab import tolerances as tol


def batch_rodrigues(rot_vecs: Tensor, eps: float = tol.ANGLE) -> Tensor:
    """Axis-angle vectors to rotation matrices (Rodrigues' formula).

    Args:
        rot_vecs: (..., 3) axis-angle vectors, radians.
        eps: below this angle the rotation is taken to first order (exact gradient at zero).

    Returns:
        (..., 3, 3) rotation matrices.
    """
    shape = rot_vecs.shape[:-1]
    r = rot_vecs.reshape(-1, 3)
    theta2 = (r * r).sum(-1, keepdim=True)
    small = theta2 < eps * eps
    # sin(t)/t and (1-cos t)/t^2 with safe values at t -> 0 (Taylor series there).
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta2), theta2))
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    # (1 - cos t) / t^2 written as 2 sin^2(t/2) / t^2: no cancellation in float32 at small angles.
    b = torch.where(small, 0.5 - theta2 / 24.0, 2.0 * torch.sin(0.5 * theta) ** 2 / (theta * theta))
    zeros = torch.zeros_like(r[:, 0])
    kx, ky, kz = r[:, 0], r[:, 1], r[:, 2]
    k = torch.stack([zeros, -kz, ky, kz, zeros, -kx, -ky, kx, zeros], dim=-1).reshape(-1, 3, 3)
    eye = torch.eye(3, dtype=r.dtype, device=r.device).expand_as(k)
    rot = eye + a[..., None] * k + b[..., None] * (k @ k)
    return rot.reshape(*shape, 3, 3)


def transform_mat(rot: Tensor, t: Tensor) -> Tensor:
    """Stack rotations and translations into homogeneous matrices.

    Args:
        rot: (..., 3, 3) rotations.
        t: (..., 3) translations.

    Returns:
        (..., 4, 4) rigid transforms.
    """
    top = torch.cat([rot, t[..., None]], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


@functools.lru_cache(maxsize=32)
def _tree_levels(parents: tuple[int, ...]) -> list[tuple[int, Tensor]]:
    """Joint indices grouped by depth in the tree (roots at depth 0), shallowest first."""
    depth: list[int] = []
    for p in parents:
        depth.append(0 if p < 0 else depth[p] + 1)
    d = np.asarray(depth)
    return [(k, torch.as_tensor(np.flatnonzero(d == k))) for k in range(int(d.max()) + 1)]


def batch_rigid_transform(
    rot_mats: Tensor, joints: Tensor, parents: Sequence[int] | Tensor
) -> tuple[Tensor, Tensor]:
    """Forward kinematics over the kinematic tree.

    Each joint rotates about its own rest position; ``parents[i] < i`` for every non-root joint.

    Args:
        rot_mats: (B, J, 3, 3) local rotation of each joint relative to its parent.
        joints: (B, J, 3) rest-pose joint positions, metres.
        parents: (J,) parent index of each joint, -1 for the root.

    Returns:
        posed_joints: (B, J, 3) joint positions after posing.
        rel_transforms: (B, J, 4, 4) transforms that take a rest-pose point rigidly attached to joint
            j to its posed position (the skinning transforms).
    """
    parents = [int(p) for p in parents]
    par = torch.as_tensor([max(p, 0) for p in parents])
    is_child = torch.as_tensor([p >= 0 for p in parents], dtype=joints.dtype)[None, :, None]
    rel_joints = joints - is_child * joints[:, par]
    local = transform_mat(rot_mats, rel_joints)
    # Compose the chain one tree level at a time (all joints of a depth in one batched matmul):
    # about 10 matmuls for the goat's 41 joints instead of 41, which is what a live fit spends.
    world = local
    for _, idx in _tree_levels(tuple(parents))[1:]:
        world = world.index_copy(1, idx, world[:, par[idx]] @ local[:, idx])
    posed_joints = world[:, :, :3, 3]
    # Remove the rest position: rel = world @ [I, -j_rest; 0, 1].
    offset = (world[:, :, :3, :3] @ joints[..., None])[..., 0]
    rel = world.clone()
    rel[:, :, :3, 3] = world[:, :, :3, 3] - offset
    return posed_joints, rel


def blend_shapes(betas: Tensor, shape_disps: Tensor) -> Tensor:
    """Per-vertex displacement from shape coefficients.

    Args:
        betas: (B, K) shape coefficients.
        shape_disps: (N, 3, K) blend shapes, metres per unit coefficient.

    Returns:
        (B, N, 3) displacements, metres.
    """
    return torch.einsum("bk,nck->bnc", betas, shape_disps)


def vertices2joints(j_regressor: Tensor, vertices: Tensor) -> Tensor:
    """Regress joint positions from vertices.

    Args:
        j_regressor: (J, N) regressor; rows sum to 1.
        vertices: (B, N, 3).

    Returns:
        (B, J, 3) joints.
    """
    return torch.einsum("bnc,jn->bjc", vertices, j_regressor)


def fold_joint_regressor(j_regressor: Tensor, v_template: Tensor, shapedirs: Tensor) -> tuple[Tensor, Tensor]:
    """The joint regressor folded into the shape space (exact: the joints are linear in the betas).

    ``vertices2joints(j_regressor, v_template + blend_shapes(betas, shapedirs))`` equals
    ``j_template + blend_shapes(betas, j_dirs)``; the folded form needs no vertex outside a subset.

    Args:
        j_regressor: (J, N) regressor.
        v_template: (N, 3) rest-pose template.
        shapedirs: (N, 3, K) shape blend shapes.

    Returns:
        j_template: (J, 3) joints of the template.
        j_dirs: (J, 3, K) joint displacement per unit shape coefficient.
    """
    return j_regressor @ v_template, torch.einsum("jn,nck->jck", j_regressor, shapedirs)


def vertices2landmarks(vertices: Tensor, faces: Tensor, lmk_faces: Tensor, lmk_bary: Tensor) -> Tensor:
    """Surface points given as a face and barycentric coordinates.

    Args:
        vertices: (B, N, 3).
        faces: (F, 3) int64 vertex indices.
        lmk_faces: (L,) int64 face index of each landmark.
        lmk_bary: (L, 3) barycentric weights (rows sum to 1).

    Returns:
        (B, L, 3) landmark positions.
    """
    tri = vertices[:, faces[lmk_faces]]  # (B, L, 3, 3)
    return (tri * lmk_bary[None, :, :, None].to(vertices.dtype)).sum(dim=2)


def surface_points(vertices: np.ndarray, faces: np.ndarray, point_faces: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Surface points given as a face and barycentric coordinates, on one numpy mesh (float64).

    The numpy twin of :func:`vertices2landmarks` (unbatched).

    Args:
        vertices: (N, 3).
        faces: (F, 3) int vertex indices.
        point_faces: (P,) int face index of each point.
        bary: (P, 3) barycentric weights (rows sum to 1).

    Returns:
        (P, 3) float64 positions.
    """
    tri = np.asarray(vertices, dtype=np.float64)[faces[point_faces]]  # (P, 3, 3)
    return np.einsum("pk,pkc->pc", np.asarray(bary, dtype=np.float64), tri)


def blend_transforms(weights: Tensor, transforms: Tensor) -> Tensor:
    """Per-vertex blend of per-joint transforms: ``T_n = sum_j w_nj T_j``.

    Args:
        weights: (N, J) skinning weights (rows sum to 1).
        transforms: (B, J, P, Q) per-joint transforms (4 x 4 rigid transforms, or their 3 x 3 rotations).

    Returns:
        (B, N, P, Q) blended transforms.
    """
    return torch.einsum("nj,bjpq->bnpq", weights.to(transforms.dtype), transforms)


def skin_vertices(vertices: Tensor, weights: Tensor, transforms: Tensor) -> Tensor:
    """Linear blend skinning: ``v' = sum_j w_j T_j [v, 1]``.

    Args:
        vertices: (B, N, 3) rest-pose vertices.
        weights: (N, J) skinning weights (rows sum to 1).
        transforms: (B, J, 4, 4) per-joint transforms of rest-pose points.

    Returns:
        (B, N, 3) skinned vertices.
    """
    t = blend_transforms(weights, transforms)  # (B, N, 4, 4)
    return (t[..., :3, :3] @ vertices[..., None])[..., 0] + t[..., :3, 3]


def skin_normals(normals: Tensor, weights: Tensor, transforms: Tensor) -> Tensor:
    """Rest-pose unit normals turned by the rotation part of the blended skinning transforms.

    The rotations of :func:`skin_vertices`'s blend (blended from the joints' rotations alone, which
    is the same blend): exact on a rigid part, a close approximation where joints mix.

    Args:
        normals: (N, 3) rest-pose unit normals.
        weights: (N, J) skinning weights.
        transforms: (B, J, 4, 4) per-joint transforms of rest-pose points.

    Returns:
        (B, N, 3) unit normals.
    """
    rot = blend_transforms(weights, transforms[:, :, :3, :3])  # (B, N, 3, 3)
    return torch.nn.functional.normalize(torch.einsum("bnxy,ny->bnx", rot, normals), dim=-1)


def pose_feature(rot_mats: Tensor) -> Tensor:
    """Pose-corrective features: the non-root rotations minus identity, flattened.

    Args:
        rot_mats: (B, J, 3, 3).

    Returns:
        (B, 9 (J - 1)) features (zero in the rest pose).
    """
    eye = torch.eye(3, dtype=rot_mats.dtype, device=rot_mats.device)
    return (rot_mats[:, 1:] - eye).reshape(rot_mats.shape[0], -1)


def lbs(
    betas: Tensor,
    pose: Tensor,
    v_template: Tensor,
    shapedirs: Tensor,
    j_regressor: Tensor | tuple[Tensor, Tensor],
    parents: Sequence[int] | Tensor,
    weights: Tensor,
    posedirs: Tensor | None = None,
    displacements: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Shape, then pose, a template mesh.

    Args:
        betas: (B, K) shape coefficients.
        pose: (B, J, 3) axis-angle rotation of each joint relative to its parent (joint 0: global).
        v_template: (N, 3) rest-pose template, metres.
        shapedirs: (N, 3, K) shape blend shapes.
        j_regressor: (J, N) joint regressor of the shaped vertices, or the regressor folded into the
            shape space, ``(j_template (J, 3), j_dirs (J, 3, K))`` (:func:`fold_joint_regressor`;
            what a vertex subset needs, where ``v_template`` holds only some of the vertices).
        parents: (J,) parent indices, -1 for the root.
        weights: (N, J) skinning weights.
        posedirs: optional (N, 3, 9 (J - 1)) pose blend shapes.
        displacements: optional (B, N, 3) free per-vertex offsets in the rest pose (metres), added
            after the joints are regressed, so they move the surface but not the skeleton (SMPL+D).

    Returns:
        vertices: (B, N, 3) posed vertices.
        joints: (B, J, 3) posed joints.
        v_shaped: (B, N, 3) shaped rest-pose vertices, displacements included.
        rel_transforms: (B, J, 4, 4) skinning transforms.
    """
    v_shaped = v_template[None].to(betas.dtype) + blend_shapes(betas, shapedirs.to(betas.dtype))
    if isinstance(j_regressor, Tensor):
        j_rest = vertices2joints(j_regressor.to(betas.dtype), v_shaped)
    else:
        j_template, j_dirs = j_regressor
        j_rest = j_template[None].to(betas.dtype) + blend_shapes(betas, j_dirs.to(betas.dtype))
    if displacements is not None:
        v_shaped = v_shaped + displacements
    rot_mats = batch_rodrigues(pose)
    v_posed = v_shaped
    if posedirs is not None:
        v_posed = v_shaped + torch.einsum("bp,ncp->bnc", pose_feature(rot_mats), posedirs.to(betas.dtype))
    joints, rel = batch_rigid_transform(rot_mats, j_rest, parents)
    vertices = skin_vertices(v_posed, weights, rel)
    return vertices, joints, v_shaped, rel
