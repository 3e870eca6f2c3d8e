"""The Gauss-Newton pose step: its closed-form Jacobians against finite differences, and the stage files
that choose it (its gradient against autograd's: test_pose_energy.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from goatlab.fit import gauss_newton as G
from goatlab.fit.optimise import FitParams
from goatlab.fit.pose_energy import PoseModel
from goatlab.fit.stages import SINGLE_VIEW_PARAMETERS, SINGLE_VIEW_TERMS, SOLVERS, STAGES_FORMAT, Stage, read_stage_file
from goatlab.fit.subset import SubsetGoat, spread_vertices
from goatlab.io.errors import GoatlabInputError
from goatlab.model import GoatModel


@pytest.fixture(scope="module")
def posed():
    """A double-precision subset goat in a random pose, placed and scaled, and its forward pass."""
    model = GoatModel.load(None, dtype=torch.float64)
    goat = SubsetGoat(model, spread_vertices(model, 300))
    rng = np.random.default_rng(3)
    p = FitParams.zeros(model)
    p.pose[:] = torch.as_tensor(rng.normal(0, 0.3, p.pose.shape))
    p.orient[:] = torch.tensor([[0.3, -1.0, 0.5]])
    p.transl[:] = torch.tensor([[0.1, 0.2, 2.0]])
    p.log_scale[:] = 0.1
    return goat, p, forward(goat, p)


def forward(goat: SubsetGoat, p: FitParams):
    with torch.no_grad():
        return goat(p.betas, p.full_pose(), p.transl, p.scale())


def test_jacobians_match_finite_differences(posed):
    """Vertices, joints and the local axis-angles moved by a small step, against the closed forms."""
    goat, p, out = posed
    parents = tuple(int(q) for q in goat.parents)
    transforms = out.transforms[0].numpy()
    ids = np.arange(len(goat.vertex_ids))
    posed = PoseModel(goat, p).pose(p)
    jac_v = G.vertex_jacobian(goat, posed, ids)
    jac_j = G.joint_jacobian(posed, parents)
    dtheta = G.pose_jacobian(posed.theta, transforms, parents)
    step = np.random.default_rng(0).normal(0, 1e-6, jac_v.shape[2])
    moved = forward(goat, G.apply_step(p, step, transforms, parents))
    dv = (moved.vertices - out.vertices)[0].numpy()
    dj = (moved.joints - out.joints)[0].numpy()
    np.testing.assert_allclose(jac_v @ step, dv, atol=1e-3 * np.abs(dv).max())
    np.testing.assert_allclose(jac_j @ step, dj, atol=1e-3 * np.abs(dj).max())
    turned = (G.apply_step(p, step, transforms, parents).full_pose() - p.full_pose())[0].numpy()
    np.testing.assert_allclose(np.einsum("jab,jb->ja", dtheta, step[3:].reshape(-1, 3)), turned,
                               atol=1e-3 * np.abs(turned).max())  # fmt: skip


def test_the_root_turns_about_the_pelvis(posed):
    """A step of the root's rotation alone leaves the pelvis joint where it was."""
    goat, p, out = posed
    step = np.zeros(3 + 3 * len(goat.parents))
    step[3:6] = [0.2, -0.1, 0.3]
    moved = forward(goat, G.apply_step(p, step, out.transforms[0].numpy(), tuple(int(q) for q in goat.parents)))
    np.testing.assert_allclose(moved.joints[0, 0].numpy(), out.joints[0, 0].numpy(), atol=1e-9)
    assert np.abs((moved.vertices - out.vertices).numpy()).max() > 0.05


def test_inverse_left_jacobian_near_zero_and_far():
    theta = np.array([[0.0, 0.0, 0.0], [1e-6, 0.0, 0.0], [0.4, -1.2, 0.7]])
    inv = G.inverse_left_jacobian(theta)
    np.testing.assert_allclose(inv[0], np.eye(3))
    np.testing.assert_allclose(inv[1], np.eye(3), atol=1e-5)
    from scipy.spatial.transform import Rotation

    phi = np.array([1e-6, -2e-6, 1.5e-6])
    composed = (Rotation.from_rotvec(phi) * Rotation.from_rotvec(theta[2])).as_rotvec()
    np.testing.assert_allclose(composed - theta[2], inv[2] @ phi, atol=1e-11)


def write_stages(path, stage: dict) -> str:
    path.write_text(json.dumps({"format": STAGES_FORMAT, "stages": [stage]}))
    return str(path)


def test_stage_files_choose_the_solver(tmp_path):
    good = {"name": "track", "free": ["orient", "transl", "pose"], "weights": {"depth": 1.0}, "solver": "gauss_newton"}
    path = write_stages(tmp_path / "s.json", good)
    (stage,) = read_stage_file(path, SINGLE_VIEW_TERMS, SINGLE_VIEW_PARAMETERS, SOLVERS)
    assert stage.solver == "gauss_newton"
    assert Stage.from_json(stage.to_json(), "s", SINGLE_VIEW_TERMS, SINGLE_VIEW_PARAMETERS, SOLVERS) == stage
    with pytest.raises(GoatlabInputError, match=r"s.json: stage 1 'track': 'solver' must be adam in this fit"):
        read_stage_file(path, SINGLE_VIEW_TERMS, SINGLE_VIEW_PARAMETERS, ("adam",))  # as a registration reads it
    bad = write_stages(tmp_path / "b.json", {**good, "solver": "newton"})
    with pytest.raises(GoatlabInputError, match=r"b.json.*'solver' must be adam or gauss_newton.*'newton'"):
        read_stage_file(bad, SINGLE_VIEW_TERMS, SINGLE_VIEW_PARAMETERS, SOLVERS)
    shape = write_stages(tmp_path / "c.json", {**good, "free": ["pose", "betas"]})
    with pytest.raises(GoatlabInputError, match=r"c.json.*gauss_newton stage frees orient, transl, pose only.*'betas'"):
        read_stage_file(shape, SINGLE_VIEW_TERMS, SINGLE_VIEW_PARAMETERS, SOLVERS)


def test_blas_threads_is_scoped():
    """The steps' BLAS thread count holds inside the block only (nothing leaks to the process)."""
    from threadpoolctl import threadpool_info

    from goatlab.threads import blas_threads

    def counts() -> list[int]:
        return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]

    before = counts()
    with blas_threads(1):
        assert counts() and all(n == 1 for n in counts())
    assert counts() == before
