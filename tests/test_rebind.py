"""Rebinding the rig after moving joints: the regressor follows, weights change only around the moved
joint and make it the new pivot, refusals, and versioned saving that never overwrites the model."""

from __future__ import annotations

import hashlib
import shutil

import numpy as np
import pytest
import torch

from goatlab.io.atomic import next_version_path
from goatlab.io.errors import GoatlabInputError
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, ModelData, load_model
from goatlab.model.skeleton import JOINT_INDEX
from goatlab.template.rebind import (
    EditHistory,
    max_influences,
    moved_joints,
    rebind,
    rest_joints,
    rest_position,
    save_versioned,
)

ELBOW = JOINT_INDEX["elbow_l"]


def _descends(parents: np.ndarray, j: int, ancestor: int) -> bool:
    while j >= 0 and j != ancestor:
        j = int(parents[j])
    return j == ancestor


@pytest.fixture(scope="module")
def raised_elbow(model_data: ModelData) -> tuple[np.ndarray, ModelData]:
    """The left elbow 3 cm higher, and the model rebound for it."""
    joints = rest_joints(model_data)
    joints[ELBOW] += [0.0, 0.0, 0.03]
    return joints, rebind(model_data, joints)


def test_unmoved_joints_change_nothing(model_data: ModelData) -> None:
    same = rebind(model_data, rest_joints(model_data))
    assert np.array_equal(same.J_regressor, model_data.J_regressor) and np.array_equal(same.weights, model_data.weights)
    assert len(moved_joints(model_data, rest_joints(model_data))) == 0


def test_regressor_follows_the_moved_joint_only(model_data: ModelData, raised_elbow) -> None:
    joints, rebound = raised_elbow
    assert moved_joints(model_data, joints).tolist() == [ELBOW]
    np.testing.assert_allclose(rest_joints(rebound), joints, atol=1e-3)
    others = np.arange(model_data.num_joints) != ELBOW
    assert np.array_equal(rebound.J_regressor[others], model_data.J_regressor[others])
    np.testing.assert_allclose(rebound.J_regressor.sum(axis=1), 1.0, atol=1e-5)
    rebound.validate("rebound")


def test_weights_change_around_the_moved_joint_and_make_it_the_pivot(model_data: ModelData, raised_elbow) -> None:
    joints, rebound = raised_elbow
    change = np.abs(rebound.weights - model_data.weights).max(axis=1)
    changed = change > 0
    assert 100 < changed.sum() < 0.15 * model_data.num_vertices
    distance = np.linalg.norm(model_data.v_template - joints[ELBOW], axis=1)
    # Only around the elbow: the heat step's blend spreads small changes a little farther.
    assert distance[changed].max() < 0.25 and distance[change > 0.05].max() < 0.12
    assert ((rebound.weights > 0).sum(axis=1) <= max_influences(model_data)).all()
    # Above the old elbow and below the new one the forearm's share grows: the boundary moved up.
    old_z, new_z = rest_joints(model_data)[ELBOW, 2], joints[ELBOW, 2]
    band = changed & (model_data.v_template[:, 2] > old_z) & (model_data.v_template[:, 2] < new_z)
    assert rebound.weights[band, ELBOW].mean() > model_data.weights[band, ELBOW].mean() + 0.05
    # Bending the elbow rotates what it carries about the joint's new place.
    pose = torch.zeros(1, model_data.num_joints, 3, dtype=torch.float64)
    pose[0, ELBOW, 1] = np.radians(60)
    out = GoatModel(rebound, dtype=torch.float64)(pose=pose)
    np.testing.assert_allclose(out.joints[0, ELBOW].numpy(), joints[ELBOW], atol=1e-3)
    # Vertices carried by the elbow and the joints below it turn rigidly about the elbow's new place.
    below = [j for j in range(model_data.num_joints) if _descends(model_data.parents, j, ELBOW)]
    rigid = rebound.weights[:, below].sum(axis=1) > 0.9999
    rest = np.linalg.norm(rebound.v_template[rigid] - joints[ELBOW], axis=1)
    posed = np.linalg.norm(out.vertices[0].numpy()[rigid] - out.joints[0, ELBOW].numpy(), axis=1)
    assert rigid.sum() > 100 and np.abs(posed - rest).max() < 1e-5


def test_rest_position_undoes_pose_and_shape(model_data: ModelData) -> None:
    goat = GoatModel(model_data, dtype=torch.float64)
    rng = np.random.default_rng(3)
    betas = rng.normal(size=model_data.num_betas)
    pose = rng.normal(scale=0.3, size=(model_data.num_joints, 3))
    out = goat(betas=torch.as_tensor(betas[None]), pose=torch.as_tensor(pose[None]))
    transforms, posed = out.transforms[0].numpy(), out.joints[0].numpy()
    rest = rest_joints(model_data)
    for j in (0, ELBOW, JOINT_INDEX["teat_r"], JOINT_INDEX["head"]):
        np.testing.assert_allclose(rest_position(model_data, j, posed[j], transforms, betas), rest[j], atol=1e-6)


def test_refuses_joints_outside_the_body_or_of_the_wrong_shape(model_data: ModelData) -> None:
    joints = rest_joints(model_data)
    joints[ELBOW] += [0.0, 0.3, 0.0]  # 30 cm to the goat's left: in the air
    with pytest.raises(GoatlabInputError, match="outside the body: elbow_l"):
        rebind(model_data, joints)
    with pytest.raises(GoatlabInputError, match="must be"):
        rebind(model_data, joints[:5])


def test_versioned_saving_never_overwrites_the_model_in_use(tmp_path, raised_elbow) -> None:
    _, rebound = raised_elbow
    model = tmp_path / "goat_model.npz"
    shutil.copy(DEFAULT_MODEL_PATH, model)
    digest = hashlib.sha256(model.read_bytes()).hexdigest()
    assert next_version_path(model) == tmp_path / "goat_model.v2.npz"
    first = save_versioned(rebound, model)
    second = save_versioned(rebound, model)
    assert (first.name, second.name) == ("goat_model.v2.npz", "goat_model.v3.npz")
    assert next_version_path(second) == tmp_path / "goat_model.v4.npz"
    assert hashlib.sha256(model.read_bytes()).hexdigest() == digest
    again = load_model(first)
    assert np.array_equal(again.weights, rebound.weights) and np.array_equal(again.J_regressor, rebound.J_regressor)


def test_edit_history_undoes_and_redoes_and_a_new_edit_clears_the_redo() -> None:
    h: EditHistory[int] = EditHistory(steps=2)
    assert h.undo(0) is None and h.redo(0) is None  # nothing yet
    for before in (1, 2, 3):  # three edits: 1 -> 2 -> 3 -> 4; two kept
        h.record(before)
    assert h.counts == (2, 0)
    assert h.undo(4) == 3 and h.undo(3) == 2 and h.undo(2) is None  # the oldest edit fell off
    assert h.redo(2) == 3 and h.counts == (1, 1)
    h.record(3)  # a new edit after an undo: what was undone cannot come back
    assert h.counts == (2, 0) and h.redo(5) is None
