"""The numpy energy of a pose-only stage (:mod:`goatlab.fit.pose_energy`) against autograd's: the same
posed subset, the same value of every term, and the same gradient in the Gauss-Newton step's
coordinates, on a real frame of the sample sequence with the goat posed off the points (every term
active: depth pairs, normals, outline, silhouette, keypoints, floor, collisions, limits)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from goatlab.capture.sources import open_source
from goatlab.fit import gauss_newton as G
from goatlab.fit.frame_terms import FrameTerms, subset_forward
from goatlab.fit.keypoints2d import Keypoints2D
from goatlab.fit.observation import observe
from goatlab.fit.pose_energy import PoseModel, constant_terms, evaluate
from goatlab.fit.stages import TRACK_STAGE
from goatlab.fit.start import initial_params
from goatlab.fit.subset import SubsetGoat, spread_vertices
from goatlab.model import GoatModel
from goatlab.ui.live_source import SAMPLE_SEQUENCE

# Every single-view term that moves with the pose, and two that do not (constants of the stage).
STAGE = dataclasses.replace(TRACK_STAGE, weights={**TRACK_STAGE.weights, "keypoints": 0.5, "scale_to_one": 0.1,
                                                  "pose_limits": 100.0})  # fmt: skip


@pytest.fixture(scope="module")
def case():
    """A double-precision subset goat placed on the sample sequence's first frame, her legs and neck
    turned off it (hind legs crossed into each other), with keypoints a few pixels off her landmarks."""
    if SAMPLE_SEQUENCE is None or not SAMPLE_SEQUENCE.is_dir():
        pytest.skip("no sample sequence in this install")
    with open_source(str(SAMPLE_SEQUENCE)) as source:
        frame = next(iter(source)).frame
    model = GoatModel.load(None, dtype=torch.float64)
    goat = SubsetGoat(model, spread_vertices(model, 800))
    obs = observe(frame)
    p = initial_params(model, obs, 0.0)
    rng = np.random.default_rng(5)
    p.pose[:] = torch.as_tensor(rng.normal(0, 0.25, p.pose.shape))
    p.betas[:] = torch.as_tensor(rng.normal(0, 0.5, p.betas.shape))  # a shape of her own, held
    p.log_scale[:] = 0.03
    for name, roll in (("hip_l", -0.6), ("hip_r", 0.6)):  # the hind legs swung into each other
        p.pose[0, model.joint_names.index(name) - 1, 0] = roll
    with torch.no_grad():
        out = subset_forward(goat)(p, STAGE)
        k = obs.intrinsics
        lm = out.landmarks[0].numpy()
        uv = lm[:, :2] / lm[:, 2:] * [k.fx, k.fy] + [k.cx, k.cy] + rng.normal(0, 4, (len(lm), 2))
    obs.keypoints = Keypoints2D(tuple(model.landmark_names), uv, rng.uniform(0.3, 1.0, len(lm)))
    terms = FrameTerms(goat, obs)
    terms.refresh(out, STAGE)
    return goat, p, terms


def autograd_step_gradient(goat, p, terms) -> tuple[dict[str, float], float, np.ndarray]:
    """The stage's terms (weighted), loss and gradient in the step's coordinates, through autograd."""
    q = p.copy()
    for t in (q.orient, q.pose, q.transl):
        t.requires_grad_(True)
    out = subset_forward(goat)(q, STAGE)
    values = terms(out, q, STAGE, False)
    loss = sum(STAGE.weight(k) * v for k, v in values.items())
    loss.backward()
    theta = q.full_pose()[0].detach().numpy()
    dtheta = G.pose_jacobian(theta, out.transforms[0].detach().numpy(), tuple(int(j) for j in goat.parents))
    g_theta = np.concatenate([q.orient.grad.numpy(), q.pose.grad[0].numpy()])
    grad = np.concatenate([q.transl.grad[0].numpy(), np.einsum("jab,ja->jb", dtheta, g_theta).ravel()])
    return {k: float(STAGE.weight(k) * v.detach()) for k, v in values.items()}, float(loss.detach()), grad


def test_the_posed_subset_is_the_torch_one(case) -> None:
    goat, p, _ = case
    posed = PoseModel(goat, p).pose(p)
    with torch.no_grad():
        out = subset_forward(goat)(p, STAGE)
    np.testing.assert_allclose(posed.vertices, out.vertices[0].numpy(), atol=1e-12)
    np.testing.assert_allclose(posed.normals, out.normals[0].numpy(), atol=1e-12)
    np.testing.assert_allclose(posed.joints, out.joints[0].numpy(), atol=1e-12)
    np.testing.assert_allclose(posed.landmarks, out.landmarks[0].numpy(), atol=1e-12)


def test_every_term_and_the_gradient_match_autograd(case) -> None:
    goat, p, terms = case
    expected, loss, grad = autograd_step_gradient(goat, p, terms)
    posed = PoseModel(goat, p).pose(p)
    ev = evaluate(terms, STAGE, posed, constant_terms(terms, p, STAGE), derivatives=True)
    active = {k for k, v in expected.items() if v > 0}
    assert {"depth", "model_to_depth", "depth_normal", "silhouette", "coverage", "keypoints", "ground",
            "collision", "pose_limits", "pose_l2", "shape", "scale_to_one"} <= active  # fmt: skip
    assert ev.terms.keys() == expected.keys()
    for key, value in expected.items():
        assert ev.terms[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    assert ev.loss == pytest.approx(loss, rel=1e-9)
    dtheta = G.pose_jacobian(posed.theta, posed.transforms, tuple(int(j) for j in goat.parents))
    mine, hess = G.step_system(goat, posed, ev, dtheta, STAGE)
    np.testing.assert_allclose(mine, grad, rtol=1e-6, atol=1e-6 * np.abs(grad).max())
    assert np.allclose(hess, hess.T) and np.linalg.eigvalsh(hess).min() > -1e-6 * np.abs(hess).max()


def test_a_value_only_evaluation_is_the_same_loss(case) -> None:
    goat, p, terms = case
    posed = PoseModel(goat, p).pose(p)
    constants = constant_terms(terms, p, STAGE)
    full = evaluate(terms, STAGE, posed, constants, derivatives=True)
    value = evaluate(terms, STAGE, posed, constants, derivatives=False)
    assert value.loss == full.loss and value.grad_vertices is None
