"""Tests of the pure batched functions in :mod:`goatlab.model.lbs`.

References are independent: scipy for rotations, hand-derived results for a 3-joint chain, and a
plain numpy walk of the kinematic tree for random rigs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from goatlab.model import lbs as L

TOL = {torch.float32: 2e-6, torch.float64: 1e-12}


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def _random_tree(num_joints: int, rng: np.random.Generator) -> list[int]:
    """(J,) parents with ``parents[i] < i`` and -1 for the root."""
    return [-1] + [int(rng.integers(0, i)) for i in range(1, num_joints)]


def _tiny_model(rng: np.random.Generator, n: int = 6, j: int = 3, k: int = 2) -> dict[str, torch.Tensor]:
    """A random float64 model: template (n, 3), shapedirs (n, 3, k), regressor, weights, posedirs."""
    weights = rng.random((n, j))
    regressor = rng.random((j, n))
    return {
        "v_template": torch.tensor(rng.normal(size=(n, 3))),
        "shapedirs": torch.tensor(rng.normal(scale=0.1, size=(n, 3, k))),
        "j_regressor": torch.tensor(regressor / regressor.sum(1, keepdims=True)),
        "parents": _random_tree(j, rng),
        "weights": torch.tensor(weights / weights.sum(1, keepdims=True)),
        "posedirs": torch.tensor(rng.normal(scale=0.01, size=(n, 3, 9 * (j - 1)))),
    }


# ----------------------------------------------------------------------------------------------------
# batch_rodrigues


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("batch_shape", [(1,), (7,), (2, 3, 4)])
def test_rodrigues_matches_scipy(dtype: torch.dtype, batch_shape: tuple[int, ...]) -> None:
    rng = _rng(1)
    # Angles up to just below pi, plus a few tiny ones (the series branch and its neighbourhood).
    vecs = rng.normal(size=(*batch_shape, 3))
    vecs *= rng.uniform(0.0, math.pi - 1e-3, size=(*batch_shape, 1)) / np.linalg.norm(vecs, axis=-1, keepdims=True)
    vecs.reshape(-1, 3)[:1] *= 1e-9
    rot = L.batch_rodrigues(torch.tensor(vecs, dtype=dtype))
    assert rot.shape == (*batch_shape, 3, 3) and rot.dtype == dtype
    expected = Rotation.from_rotvec(vecs.reshape(-1, 3)).as_matrix().reshape(*batch_shape, 3, 3)
    np.testing.assert_allclose(rot.numpy(), expected, atol=TOL[dtype], rtol=0)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_rodrigues_exact_at_zero(dtype: torch.dtype) -> None:
    rot = L.batch_rodrigues(torch.zeros(4, 3, dtype=dtype))
    assert torch.equal(rot, torch.eye(3, dtype=dtype).expand(4, 3, 3))


def test_rodrigues_differentiable_at_zero() -> None:
    """At r = 0 the Jacobian dR/dr_k is the cross-product matrix of e_k; gradcheck there and nearby."""
    jac = torch.autograd.functional.jacobian(L.batch_rodrigues, torch.zeros(3, dtype=torch.float64))
    skew = torch.tensor(
        [[[0, 0, 0], [0, 0, -1], [0, 1, 0]], [[0, 0, 1], [0, 0, 0], [-1, 0, 0]], [[0, -1, 0], [1, 0, 0], [0, 0, 0]]],
        dtype=torch.float64,
    )  # skew[k] = [e_k]_x
    assert torch.equal(jac, skew.permute(1, 2, 0))
    for r in ([0.0, 0.0, 0.0], [1e-9, -2e-9, 0.5e-9], [0.3, -0.2, 0.1]):
        x = torch.tensor([r], dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(L.batch_rodrigues, (x,), eps=1e-6, atol=1e-6)


# ----------------------------------------------------------------------------------------------------
# Forward kinematics and skinning


def _rot_z(deg: float) -> torch.Tensor:
    return torch.tensor([0.0, 0.0, math.radians(deg)], dtype=torch.float64)


def test_chain_forward_kinematics_by_hand() -> None:
    """Joints (0,0,0), (1,0,0), (2,0,0); joints 0 and 1 turn 90 deg about z.

    Joint 1 goes to R0 (1,0,0) = (0,1,0); joint 2 to (0,1,0) + R0 R1 (1,0,0) = (-1,1,0); a point at
    (3,0,0) attached to joint 2 to (-1,1,0) + Rz(180) (1,0,0) = (-2,1,0).
    """
    joints = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]], dtype=torch.float64)
    rot = L.batch_rodrigues(torch.stack([_rot_z(90), _rot_z(90), _rot_z(0)]))[None]
    posed, rel = L.batch_rigid_transform(rot, joints, [-1, 0, 1])
    expected = torch.tensor([[[0.0, 0, 0], [0, 1, 0], [-1, 1, 0]]], dtype=torch.float64)
    torch.testing.assert_close(posed, expected, atol=1e-12, rtol=0)
    rz180 = torch.tensor([[-1.0, 0, 0], [0, -1, 0], [0, 0, 1]], dtype=torch.float64)
    torch.testing.assert_close(rel[0, 2, :3, :3], rz180, atol=1e-12, rtol=0)
    torch.testing.assert_close(rel[0, 2, :3, 3], torch.tensor([1.0, 1, 0], dtype=torch.float64), atol=1e-12, rtol=0)
    point = L.skin_vertices(torch.tensor([[[3.0, 0, 0]]], dtype=torch.float64), torch.tensor([[0.0, 0, 1]]), rel)
    torch.testing.assert_close(point[0, 0], torch.tensor([-2.0, 1, 0], dtype=torch.float64), atol=1e-12, rtol=0)


def test_root_rotates_about_its_own_position() -> None:
    """Moving the whole rest skeleton by c moves the posed joints by c (rotations are about joints)."""
    rng = _rng(2)
    parents = _random_tree(5, rng)
    joints = torch.tensor(rng.normal(size=(1, 5, 3)))
    rot = L.batch_rodrigues(torch.tensor(rng.normal(size=(1, 5, 3))))
    c = torch.tensor([3.0, -1.0, 2.0], dtype=torch.float64)
    posed, _ = L.batch_rigid_transform(rot, joints, parents)
    shifted, _ = L.batch_rigid_transform(rot, joints + c, parents)
    torch.testing.assert_close(shifted, posed + c, atol=1e-12, rtol=0)


def _reference_fk(rot: np.ndarray, joints: np.ndarray, parents: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Plain walk of the tree: world rotations (J, 3, 3) and posed joints (J, 3)."""
    world_rot, posed = np.zeros_like(rot), np.zeros_like(joints)
    for i, p in enumerate(parents):
        if p < 0:
            world_rot[i], posed[i] = rot[i], joints[i]
        else:
            world_rot[i] = world_rot[p] @ rot[i]
            posed[i] = posed[p] + world_rot[p] @ (joints[i] - joints[p])
    return world_rot, posed


def test_point_on_one_joint_moves_rigidly_with_it() -> None:
    """A vertex with all its weight on joint j follows j's rigid motion: p' = J'_j + R_j (p - J_j)."""
    rng = _rng(3)
    j, n = 6, 20
    parents = _random_tree(j, rng)
    joints = rng.normal(size=(j, 3))
    pose = rng.normal(size=(j, 3))
    owner = rng.integers(0, j, size=n)
    points = rng.normal(size=(n, 3))
    rot = L.batch_rodrigues(torch.tensor(pose)[None])
    posed_joints, rel = L.batch_rigid_transform(rot, torch.tensor(joints)[None], parents)
    skinned = L.skin_vertices(torch.tensor(points)[None], torch.eye(j, dtype=torch.float64)[owner], rel)[0].numpy()
    world_rot, ref_joints = _reference_fk(rot[0].numpy(), joints, parents)
    expected = ref_joints[owner] + np.einsum("nij,nj->ni", world_rot[owner], points - joints[owner])
    np.testing.assert_allclose(posed_joints[0].numpy(), ref_joints, atol=1e-12)
    np.testing.assert_allclose(skinned, expected, atol=1e-12)


def test_skinning_is_the_weighted_blend_of_joint_transforms() -> None:
    rng = _rng(4)
    transforms = torch.tensor(rng.normal(size=(2, 3, 4, 4)))
    weights = torch.tensor(rng.dirichlet(np.ones(3), size=5))
    verts = torch.tensor(rng.normal(size=(2, 5, 3)))
    homo = torch.cat([verts, torch.ones(2, 5, 1, dtype=torch.float64)], dim=-1)
    expected = torch.einsum("nj,bjpq,bnq->bnp", weights, transforms, homo)[..., :3]
    torch.testing.assert_close(L.skin_vertices(verts, weights, transforms), expected, atol=1e-12, rtol=0)


def test_lbs_rest_pose_is_the_shaped_template() -> None:
    model = _tiny_model(_rng(5))
    betas = torch.tensor([[0.5, -1.0]], dtype=torch.float64)
    verts, joints, v_shaped, _ = L.lbs(betas, torch.zeros(1, 3, 3, dtype=torch.float64), **model)
    torch.testing.assert_close(verts, v_shaped, atol=1e-12, rtol=0)
    torch.testing.assert_close(joints, L.vertices2joints(model["j_regressor"], v_shaped), atol=1e-12, rtol=0)


def test_lbs_gradcheck_betas_and_pose() -> None:
    model = _tiny_model(_rng(6))
    rng = _rng(7)
    betas = torch.tensor(rng.normal(size=(2, 2)), requires_grad=True)
    pose = torch.tensor(rng.normal(scale=0.7, size=(2, 3, 3)), requires_grad=True)

    def f(b: torch.Tensor, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        verts, joints, _, _ = L.lbs(b, p, **model)
        return verts, joints

    assert torch.autograd.gradcheck(f, (betas, pose), eps=1e-6, atol=1e-6)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_batch_items_are_independent(dtype: torch.dtype) -> None:
    """A batch of 5 gives, item by item, what 5 batches of 1 give."""
    model = _tiny_model(_rng(8), n=10, j=4, k=3)
    model = {k: v.to(dtype) if isinstance(v, torch.Tensor) else v for k, v in model.items()}
    rng = _rng(9)
    betas = torch.tensor(rng.normal(size=(5, 3)), dtype=dtype)
    pose = torch.tensor(rng.normal(size=(5, 4, 3)), dtype=dtype)
    batched = L.lbs(betas, pose, **model)
    for i in range(5):
        single = L.lbs(betas[i : i + 1], pose[i : i + 1], **model)
        for whole, one in zip(batched, single):
            assert whole.dtype == dtype
            torch.testing.assert_close(whole[i : i + 1], one, atol=10 * TOL[dtype], rtol=0)


def test_vertices2landmarks_barycentric() -> None:
    rng = _rng(10)
    verts = torch.tensor(rng.normal(size=(2, 4, 3)))
    faces = torch.tensor([[0, 1, 2], [1, 2, 3]])
    bary = torch.tensor([[1.0, 0.0, 0.0], [1 / 3, 1 / 3, 1 / 3]], dtype=torch.float64)
    lmk = L.vertices2landmarks(verts, faces, torch.tensor([1, 0]), bary)
    torch.testing.assert_close(lmk[:, 0], verts[:, 1], atol=1e-12, rtol=0)
    torch.testing.assert_close(lmk[:, 1], verts[:, :3].mean(1), atol=1e-12, rtol=0)


def test_surface_points_is_the_numpy_twin_of_vertices2landmarks() -> None:
    rng = _rng(11)
    verts = rng.normal(size=(6, 3))
    faces = np.array([[0, 1, 2], [1, 2, 3], [3, 4, 5]])
    which, bary = np.array([2, 0, 1, 2]), rng.dirichlet(np.ones(3), size=4)
    torch_points = L.vertices2landmarks(torch.tensor(verts)[None], torch.tensor(faces), torch.tensor(which),
                                        torch.tensor(bary))[0]  # fmt: skip
    np.testing.assert_allclose(L.surface_points(verts, faces, which, bary), torch_points.numpy(), atol=1e-12, rtol=0)


def test_lbs_with_the_folded_joint_regressor_on_a_vertex_subset() -> None:
    """The regressor folded into the shape space gives the same joints, and a vertex subset of the
    arrays (posedirs included) the same vertices as the whole mesh."""
    model = _tiny_model(_rng(12), n=8, j=4, k=3)
    rng = _rng(13)
    betas = torch.tensor(rng.normal(size=(2, 3)))
    pose = torch.tensor(rng.normal(scale=0.5, size=(2, 4, 3)))
    whole = L.lbs(betas, pose, **model)
    folded = L.fold_joint_regressor(model["j_regressor"], model["v_template"], model["shapedirs"])
    ids = torch.tensor([1, 4, 6])
    subset = {k: (v[ids] if k in ("v_template", "shapedirs", "weights", "posedirs") else v) for k, v in model.items()}
    verts, joints, v_shaped, transforms = L.lbs(betas, pose, **{**subset, "j_regressor": folded})
    torch.testing.assert_close(joints, whole[1], atol=1e-12, rtol=0)
    torch.testing.assert_close(verts, whole[0][:, ids], atol=1e-12, rtol=0)
    torch.testing.assert_close(v_shaped, whole[2][:, ids], atol=1e-12, rtol=0)
    torch.testing.assert_close(transforms, whole[3], atol=1e-12, rtol=0)


def test_skinned_normals_turn_with_a_rigid_part() -> None:
    rot = torch.tensor(Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix())
    transforms = L.transform_mat(rot, torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))[None, None]  # (1, 1, 4, 4)
    normals = torch.nn.functional.normalize(torch.tensor(_rng(14).normal(size=(5, 3))), dim=-1)
    skinned = L.skin_normals(normals, torch.ones(5, 1, dtype=torch.float64), transforms)
    torch.testing.assert_close(skinned[0], normals @ rot.T, atol=1e-12, rtol=0)
