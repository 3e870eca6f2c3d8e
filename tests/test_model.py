"""The model class and its file: template identity, rigid root, dtypes, exact save/load, exports."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
import trimesh

from goatlab.io.errors import GoatlabInputError
from goatlab.io.meshes import save_mesh
from goatlab.model import GoatModel, ModelData, load_model, save_model
from goatlab.model.gltf import export_skinned_glb, read_skinned_glb
from goatlab.model.lbs import batch_rodrigues


@pytest.fixture(scope="module")
def gm(model_data: ModelData) -> GoatModel:
    return GoatModel(model_data, dtype=torch.float64)


def test_zero_pose_and_betas_give_the_template(gm: GoatModel, model_data: ModelData) -> None:
    out = gm(**gm.zero_params(2))
    np.testing.assert_allclose(out.vertices[1].numpy(), model_data.v_template, atol=1e-6)
    # Joints regressed from the template sit inside the body, and landmarks lie on the template's faces.
    assert out.joints.shape == (2, 41, 3) and out.landmarks.shape == (2, 32, 3)
    mesh = trimesh.Trimesh(model_data.v_template, model_data.f, process=False)
    assert mesh.contains(out.joints[0].numpy()).mean() > 0.9
    _, dist, _ = trimesh.proximity.closest_point(mesh, out.landmarks[0].numpy())
    assert dist.max() < 1e-5


def test_root_rotation_moves_mesh_rigidly(gm: GoatModel) -> None:
    p = gm.zero_params(1)
    p["pose"][0, 0] = torch.tensor([0.3, -0.5, 1.1], dtype=torch.float64)
    p["betas"][0, :3] = torch.tensor([1.0, -0.5, 0.7], dtype=torch.float64)
    rest = gm(betas=p["betas"])
    out = gm(**p)
    r = batch_rodrigues(p["pose"][0, 0])
    pelvis = rest.joints[0, 0]
    expected = (rest.vertices[0] - pelvis) @ r.T + pelvis
    # float32 weights sum to 1 within ~1e-7, hence a micrometre of tolerance.
    torch.testing.assert_close(out.vertices[0], expected, atol=1e-6, rtol=0)
    # Pairwise distances are kept.
    idx = torch.randint(0, out.vertices.shape[1], (200,))
    d0 = torch.cdist(rest.vertices[0, idx], rest.vertices[0, idx])
    d1 = torch.cdist(out.vertices[0, idx], out.vertices[0, idx])
    torch.testing.assert_close(d0, d1, atol=1e-6, rtol=0)


def test_scale_and_translation(gm: GoatModel) -> None:
    base = gm()
    out = gm(transl=torch.tensor([[1.0, 2.0, 3.0]], dtype=torch.float64), scale=torch.tensor([[1.1]], dtype=torch.float64))
    torch.testing.assert_close(out.vertices, base.vertices * 1.1 + torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))
    torch.testing.assert_close(out.landmarks, base.landmarks * 1.1 + torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes_batches_and_gradients(model_data: ModelData, dtype: torch.dtype) -> None:
    gm = GoatModel(model_data, dtype=dtype)
    betas = torch.randn(3, gm.num_betas, dtype=dtype, requires_grad=True)
    pose = (0.2 * torch.randn(3, 41, 3, dtype=dtype)).requires_grad_(True)
    out = gm(betas=betas, pose=pose)
    assert out.vertices.dtype == dtype and out.vertices.shape == (3, model_data.num_vertices, 3)
    (out.vertices.square().sum() + out.landmarks.sum()).backward()
    assert betas.grad is not None and torch.isfinite(betas.grad).all() and betas.grad.abs().sum() > 0
    assert pose.grad is not None and torch.isfinite(pose.grad).all() and pose.grad.abs().sum() > 0
    single = gm(betas=betas[1:2].detach(), pose=pose[1:2].detach())
    torch.testing.assert_close(single.vertices[0], out.vertices[1].detach(), atol=1e-5 if dtype == torch.float32 else 1e-10, rtol=0)


def test_betas_change_the_shape_by_their_std(gm: GoatModel, model_data: ModelData) -> None:
    betas = torch.zeros(1, gm.num_betas, dtype=torch.float64)
    betas[0, 0] = 1.0
    disp = (gm.forward_shape(betas)[0] - gm.v_template).numpy()
    rms = np.sqrt((disp**2).sum(1).mean())
    assert rms == pytest.approx(float(model_data.shape_std[0]), rel=1e-4)


def test_posedirs_are_optional_and_applied(model_data: ModelData) -> None:
    rng = np.random.default_rng(0)
    pd = (rng.standard_normal((model_data.num_vertices, 3, 9 * 40)) * 1e-3).astype(np.float32)
    with_pd = dataclasses.replace(model_data, posedirs=pd)
    pose = torch.zeros(1, 41, 3)
    pose[0, 5] = torch.tensor([0.0, 0.5, 0.0])
    a = GoatModel(with_pd)(pose=pose).vertices
    b = GoatModel(with_pd, use_posedirs=False)(pose=pose).vertices
    assert (a - b).abs().max() > 1e-4
    # In the rest pose the pose features vanish.
    torch.testing.assert_close(GoatModel(with_pd)().vertices, GoatModel(model_data)().vertices)


def test_model_file_round_trip_is_exact(model_data: ModelData, tmp_path) -> None:
    path = tmp_path / "m.npz"
    save_model(model_data, path)
    again = load_model(path)
    for k, v in model_data.to_arrays().items():
        np.testing.assert_array_equal(again.to_arrays()[k], v, err_msg=k)
    # Deterministic bytes, and the previous version is kept on overwrite.
    first = path.read_bytes()
    save_model(again, path)
    assert path.read_bytes() == first
    assert (tmp_path / "m.prev.npz").read_bytes() == first


def test_model_file_errors(tmp_path, model_data: ModelData) -> None:
    with pytest.raises(GoatlabInputError, match="not found"):
        load_model(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(GoatlabInputError, match="junk.npz"):
        load_model(tmp_path / "junk.npz")
    np.savez(tmp_path / "smpl.npz", v_template=np.zeros((3, 3)))
    with pytest.raises(GoatlabInputError, match="not a goatlab.model/1 file"):
        load_model(tmp_path / "smpl.npz")
    arrays = model_data.to_arrays()
    arrays["weights"] = arrays["weights"] * 2
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(GoatlabInputError, match="sum to 1"):
        load_model(tmp_path / "bad.npz")


def test_posed_mesh_exports_to_ply_and_obj(gm: GoatModel, tmp_path) -> None:
    pose = torch.zeros(1, 41, 3, dtype=torch.float64)
    pose[0, 7] = torch.tensor([0.0, 0.0, 0.5], dtype=torch.float64)
    v = gm(pose=pose).vertices[0].numpy()
    for suffix in (".ply", ".obj"):
        save_mesh(tmp_path / f"posed{suffix}", v, gm.faces.numpy())
        back = trimesh.load(tmp_path / f"posed{suffix}", process=False)
        np.testing.assert_allclose(back.vertices, v, atol=1e-6)
        np.testing.assert_array_equal(back.faces, gm.faces.numpy())


def test_template_exports_to_skinned_glb(model_data: ModelData, gm: GoatModel, tmp_path) -> None:
    joints = gm().joints[0].numpy()
    path = export_skinned_glb(tmp_path / "goat.glb", model_data.v_template, model_data.f, model_data.weights, joints,
                              model_data.parents, [str(n) for n in model_data.joint_names], model_data.part_labels)  # fmt: skip
    back = read_skinned_glb(path)
    assert list(back.joint_names) == [str(n) for n in model_data.joint_names]
    np.testing.assert_array_equal(back.parents, model_data.parents)
    np.testing.assert_allclose(back.joint_positions, joints, atol=1e-6)
    np.testing.assert_allclose(back.weights, model_data.weights, atol=1e-7)
    np.testing.assert_allclose(back.vertices, model_data.v_template, atol=1e-6)
    np.testing.assert_array_equal(back.part_labels, model_data.part_labels)
