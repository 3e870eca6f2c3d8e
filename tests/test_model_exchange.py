"""The modeler's round trip: the model out to a skinned glTF, edited there as Blender would edit it
(done here with pygltflib, a third-party glTF library, on the file's own JSON and binary data), and
the rig back into a model file; the refusals of edits that cannot come back."""

from __future__ import annotations

import json

import numpy as np
import pytest
from glb_edit import GlbEdit

from goatlab.cli import main
from goatlab.io.errors import GoatlabInputError
from goatlab.model import ModelData
from goatlab.model.gltf import read_skinned_glb
from goatlab.template.gltf_exchange import LANDMARK_PREFIX, export_model_glb, import_model_glb
from goatlab.template.rebind import rest_joints

@pytest.fixture(scope="module")
def exported(model_data: ModelData, tmp_path_factory):
    return export_model_glb(model_data, tmp_path_factory.mktemp("glb") / "goat.glb")


def test_export_holds_the_rig_landmarks_and_shape_space(model_data: ModelData, exported) -> None:
    mesh = read_skinned_glb(exported)
    assert mesh.joint_names == tuple(str(n) for n in model_data.joint_names)
    np.testing.assert_allclose(mesh.joint_positions, rest_joints(model_data), atol=1e-6)
    np.testing.assert_allclose(mesh.weights, model_data.weights, atol=1e-7)
    assert mesh.morph_targets.shape == (model_data.num_betas, model_data.num_vertices, 3)
    np.testing.assert_allclose(mesh.morph_targets[2], model_data.shapedirs[:, :, 2], atol=1e-6)
    assert mesh.target_names[0] == "shape_00"
    landmarks = model_data.landmark_positions(model_data.v_template.astype(np.float64))
    assert sorted(mesh.markers) == sorted(f"{LANDMARK_PREFIX}{n}" for n in model_data.landmark_names)
    first = f"{LANDMARK_PREFIX}{model_data.landmark_names[0]}"
    np.testing.assert_allclose(mesh.markers[first], landmarks[0], atol=1e-9)


def test_an_unedited_file_comes_back_unchanged(model_data: ModelData, exported) -> None:
    back = import_model_glb(exported, model_data)
    assert back.moved == () and back.repainted == 0
    assert np.array_equal(back.model.weights, model_data.weights)
    assert np.array_equal(back.model.J_regressor, model_data.J_regressor)


def test_a_moved_joint_and_repainted_weights_come_back(model_data: ModelData, exported, tmp_path) -> None:
    edit = GlbEdit(exported)
    delta = np.array([0.006, 0.0, -0.004])  # 7 mm, inside the body
    edit.move_joint("elbow_l", delta)
    weights0 = edit.attribute("WEIGHTS_0")
    joints0 = edit.attribute("JOINTS_0")
    painted = np.arange(100, 160)
    weights0[painted] = [1.0, 0.0, 0.0, 0.0]  # each painted fully to its heaviest joint
    for k in range(1, 4):
        if getattr(edit.gltf.meshes[0].primitives[0].attributes, f"WEIGHTS_{k}", None) is not None:
            edit.attribute(f"WEIGHTS_{k}")[painted] = 0.0
    edit.save(tmp_path / "edited.glb")

    back = import_model_glb(tmp_path / "edited.glb", model_data)
    elbow = list(model_data.joint_names).index("elbow_l")
    assert back.moved == ("elbow_l",) and back.repainted == len(painted) and not back.rebound
    joints = rest_joints(back.model)
    np.testing.assert_allclose(joints[elbow], rest_joints(model_data)[elbow] + delta, atol=1e-5)
    others = np.delete(np.arange(model_data.num_joints), elbow)
    np.testing.assert_allclose(joints[others], rest_joints(model_data)[others], atol=1e-6)
    owner = joints0[painted, 0].astype(int)
    assert np.array_equal(back.model.weights[painted, owner], np.ones(len(painted), np.float32))
    assert (back.model.weights[painted].sum(1) == 1.0).all()
    unpainted = np.setdiff1d(np.arange(model_data.num_vertices), painted)
    assert np.array_equal(back.model.weights[unpainted], model_data.weights[unpainted])
    back.model.validate("round trip")


def test_a_reordered_file_comes_back_in_the_model_order(model_data: ModelData, exported, tmp_path) -> None:
    edit = GlbEdit(exported)
    edit.reorder_vertices(seed=4)
    edit.save(tmp_path / "shuffled.glb")
    assert not np.allclose(read_skinned_glb(tmp_path / "shuffled.glb").vertices[:10], model_data.v_template[:10])
    back = import_model_glb(tmp_path / "shuffled.glb", model_data)
    assert back.moved == () and back.repainted == 0
    assert np.array_equal(back.model.weights, model_data.weights)


def test_a_moved_joint_alone_rebinds_the_weights(model_data: ModelData, exported, tmp_path) -> None:
    edit = GlbEdit(exported)
    edit.move_joint("stifle_r", np.array([0.0, 0.0, 0.01]))
    edit.save(tmp_path / "moved.glb")
    back = import_model_glb(tmp_path / "moved.glb", model_data)
    assert back.moved == ("stifle_r",) and back.rebound and back.repainted == 0
    assert not np.array_equal(back.model.weights, model_data.weights)  # rebound around the moved knee
    np.testing.assert_allclose(back.model.weights.sum(1), 1.0, atol=1e-5)


@pytest.mark.parametrize("fault", ["outside", "weights", "surface", "renamed"])
def test_edits_that_cannot_come_back_are_refused_in_one_line(model_data: ModelData, exported, tmp_path, fault) -> None:
    edit = GlbEdit(exported)
    if fault == "outside":
        edit.move_joint("withers", np.array([0.0, 0.0, 0.4]))  # 40 cm above the back
    elif fault == "weights":
        edit.attribute("WEIGHTS_0")[7] *= 0.5
    elif fault == "surface":
        edit.attribute("POSITION")[5] += [0.0, 0.01, 0.0]
    else:
        edit.gltf.nodes[edit.node("elbow_l")].name = "elbow_left"
    path = tmp_path / f"{fault}.glb"
    edit.save(path)
    with pytest.raises(GoatlabInputError) as e:
        import_model_glb(path, model_data)
    message = str(e.value)
    assert message.startswith(str(path)) and "\n" not in message
    assert {"outside": "outside the body", "weights": "sum to one", "surface": "surface changed",
            "renamed": "skeleton changed"}[fault] in message  # fmt: skip


def test_the_command_round_trip_shows_the_edit_in_info(model_data: ModelData, tmp_path, capsys) -> None:
    assert main(["model", "export", "--glb", str(tmp_path / "goat.glb")]) == 0
    edit = GlbEdit(tmp_path / "goat.glb")
    edit.move_joint("hock_l", np.array([0.0, 0.0, 0.008]))
    edit.save(tmp_path / "edited.glb")
    assert main(["model", "import", str(tmp_path / "edited.glb"), "--out", str(tmp_path / "edited.npz")]) == 0
    assert "moved joints: hock_l" in capsys.readouterr().out
    assert main(["info", "--model", str(tmp_path / "edited.npz"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    hock = list(model_data.joint_names).index("hock_l")
    moved = np.array(info["rest_joints_m"]["hock_l"]) - rest_joints(model_data)[hock]
    np.testing.assert_allclose(moved, [0.0, 0.0, 0.008], atol=2e-6)
    assert main(["model", "import", str(tmp_path / "goat.glb"), "--base", str(tmp_path / "missing.npz"),
                 "--out", str(tmp_path / "x.npz")]) == 2  # fmt: skip
    assert "missing.npz: model file not found" in capsys.readouterr().err
