"""Levenberg-Marquardt steps for the pose: what lets single-view tracking keep up with the sensor.

A tracking step frees the pose alone (the root's rotation and translation, every joint's rotation;
the shape stays the cold fit's). Adam needed ten iterations to follow a walking goat, and an
iteration costs about a thousand small tensor operations (PyTorch's per-operation overhead, not
arithmetic, on a 2-core CPU). A Gauss-Newton step solves for all 126 pose parameters at once from
the terms' curvature: on the shipped walk one step leaves a lower loss and chamfer than Adam's ten,
and a tracking step takes one to three (``goatlab.fit.stages.TRACK_STAGE``, ``benchmarks/bench_live.py``).

The step is parametrised by small world-frame rotations: ``delta_j`` turns joint ``j``'s subtree
about the joint's posed position (the root's: the whole goat about the pelvis), and ``delta_t``
moves the goat. In those coordinates the skinned vertices' Jacobian is closed-form
(:func:`vertex_jacobian`): a vertex ``x = sum_k w_k y_k`` (``y_k`` the vertex carried by bone ``k``)
moves by ``delta_j x a_j`` with ``a_j = sum_{k under j} w_k (y_k - p_j)``; a joint moves the same way
(:func:`joint_jacobian`). The local axis-angle pose is updated as
``theta_j <- log(exp(R_parent^T delta_j) exp(theta_j))`` (:func:`apply_step`).

The loss, its exact gradient and the terms' curvature come from :mod:`goatlab.fit.pose_energy` (numpy,
every term written out; autograd's forward and backward were half an iteration's time), and are
turned into the step's coordinates here (:func:`step_system`): the curvature is the Gauss-Newton
matrix of the robust depth pairs both ways, the outline, the silhouette, the floor and collisions
(IRLS: each residual's Geman-McClure weight), the pose norm and the joint limits; the normals' and
keypoints' terms have none. With
Levenberg-Marquardt damping, each joint's turn capped, and a step that does not lower the loss (its
correspondences held) retried with more damping, a term the curvature misses cannot make the fit
worse. Without the collisions' curvature the far hind leg and the udder took steps of half a radian
that every retry refused: the curvature must cover every term whose gradient is large.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from goatlab import tolerances as tol
from goatlab.fit.frame_terms import FrameTerms
from goatlab.fit.optimise import UNIT, Callback, FitParams, StageLog
from goatlab.fit.pose_energy import (Contacts, Evaluation, PoseModel, Posed, ancestry, constant_terms, evaluate,
                                     subset_arrays)  # fmt: skip
from goatlab.fit.stages import GAUSS_NEWTON_PARAMETERS, Stage
from goatlab.fit.subset import SubsetGoat
from goatlab.threads import blas_threads

DAMPING_START = 1e-3  # Levenberg-Marquardt damping, relative to the curvature's diagonal
DAMPING_UP, DAMPING_DOWN = 10.0, 0.3
MAX_TURN_RAD, MAX_MOVE_M = 0.15, 0.05  # a step longer than this (any joint, any axis) is shortened to it
# A stage stops once its loss is under this: a fit within about 5 mm of the points (the shipped
# walk's tracked frames end at 0.54-0.68 after one step; a goat that moved far ends its first step
# at 2-10 and gains from more).
SETTLED_LOSS = 1.0
RETRIES = 4  # rejected steps (more damping each) before an iteration gives up


def vertex_jacobian(goat: SubsetGoat, posed: Posed, ids: np.ndarray) -> np.ndarray:
    """(m, 3, 3 + 3J) d vertex (metres) / d step (translation (3), world rotation of each joint (J, 3))
    of the posed subset's vertices ``ids`` (m,)."""
    a_rel = posed.transforms  # (J, 4, 4)
    rest = posed.rest[ids]  # (m, 3)
    w = subset_arrays(goat).weights[ids]  # (m, J)
    m, nj = w.shape
    # Each vertex as each bone carries it, in the output frame: y_k = s (A_k x) + t (one matmul:
    # numpy's einsum took 40 times as long).
    rot = a_rel[:, :3, :3].transpose(2, 0, 1).reshape(3, 3 * nj)  # [b, 3k + a] = R_k[a, b]
    y = posed.scale * ((rest @ rot).reshape(m, nj, 3) + a_rel[None, :, :3, 3]) + posed.transl  # (m, J, 3)
    anc = ancestry(subset_arrays(goat).parents)
    # a_j = sum_k w_k anc[k, j] y_k - (sum_k w_k anc[k, j]) p_j
    wy = (w[:, :, None] * y).transpose(0, 2, 1).reshape(3 * m, nj)  # (3m, J): one product, not m small ones
    a = (wy @ anc).reshape(m, 3, nj).transpose(0, 2, 1) - (w @ anc)[:, :, None] * posed.joints[None]  # (m, J, 3)
    return skew_jacobian(a)


def bone_moments(goat: SubsetGoat, posed: Posed, ids: np.ndarray, points: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """(J, 3) per bone ``k``, the sum over the vertices ``ids`` (m,) of ``w_k (R_k p) x q``: each
    rest-frame ``points`` (m, 3) turned by the bone's skinning rotation, crossed with ``vectors``
    (m, 3), weighted by the vertex's skinning weight (the components written out: np.cross and
    einsum over (m, J, 3) took 6 ms)."""
    a = subset_arrays(goat)
    nj = len(a.parents)
    rot = posed.transforms[:, :3, :3].transpose(2, 0, 1).reshape(3, 3 * nj)
    c = (points @ rot).reshape(len(ids), nj, 3)  # R_k p
    w = a.weights[ids]
    qx, qy, qz = vectors[:, 0, None], vectors[:, 1, None], vectors[:, 2, None]
    return np.stack([((c[:, :, 1] * qz - c[:, :, 2] * qy) * w).sum(axis=0),
                     ((c[:, :, 2] * qx - c[:, :, 0] * qz) * w).sum(axis=0),
                     ((c[:, :, 0] * qy - c[:, :, 1] * qx) * w).sum(axis=0)], axis=1)  # fmt: skip


def vertex_gradient(goat: SubsetGoat, posed: Posed, grad_vertices: np.ndarray) -> np.ndarray:
    """(3 + 3J,) the step's gradient of a loss whose gradient per vertex is ``grad_vertices`` (n, 3),
    without the vertices' Jacobian: ``sum_v J_v^T g_v`` is ``sum g_v`` for the move and, for joint
    ``j``'s turn, ``sum_v a_vj x g_v = sum_{k under j} (s M_k + (s t_k + T) x G_k) - p_j x sum_{k under
    j} G_k`` with ``M_k = sum_v w_vk (R_k x_v) x g_v`` and ``G_k = sum_v w_vk g_v`` (a tenth of the
    Jacobian's time)."""
    a = subset_arrays(goat)
    ids = np.flatnonzero(grad_vertices.any(axis=1))
    g = grad_vertices[ids]
    anc = ancestry(a.parents)
    moments = bone_moments(goat, posed, ids, posed.rest[ids], g)
    pull = a.weights[ids].T @ g  # (J, 3) G_k
    carried = posed.scale * posed.transforms[:, :3, 3] + posed.transl  # s t_k + T
    per_bone = posed.scale * moments + np.cross(carried, pull)
    out = np.zeros(3 + 3 * len(a.parents))
    out[:3] = g.sum(axis=0)
    out[3:] = (anc.T @ per_bone - np.cross(posed.joints, anc.T @ pull)).ravel()
    return out


def normal_gradient(goat: SubsetGoat, posed: Posed, grad_normals: np.ndarray) -> np.ndarray:
    """(3 + 3J,) the step's gradient of a loss whose gradient per unit normal is ``grad_normals``
    (n, 3): a turn ``delta_j`` of joint ``j`` turns the blended normal ``m = sum_k w_k R_k n0`` by
    ``delta_j x b_j`` (``b_j`` the part of ``m`` carried by ``j``'s subtree), and the unit normal by
    its component across ``n`` over ``|m|``."""
    a = subset_arrays(goat)
    ids = np.flatnonzero(grad_normals.any(axis=1))
    out = np.zeros(3 + 3 * len(a.parents))
    if not len(ids):
        return out
    n, g = posed.normals[ids], grad_normals[ids]
    q = (g - (g * n).sum(axis=1, keepdims=True) * n) / posed.normal_length[ids, None]  # (m, 3)
    out[3:] = (ancestry(a.parents).T @ bone_moments(goat, posed, ids, a.rest_normals[ids], q)).ravel()
    return out


def pose_jacobian(theta: np.ndarray, transforms: np.ndarray, parents) -> np.ndarray:
    """(J, 3, 3) d theta_j / d delta_j = J_l^-1(theta_j) R_parent^T, the local axis-angle's change
    per world rotation of the step (the root's parent: the output frame) at the local axis-angles
    ``theta`` (J, 3); ``transforms`` (J, 4, 4) the skinning transforms (their rotations: the joints'
    world rotations)."""
    r_parent = np.stack([np.eye(3) if p < 0 else transforms[p, :3, :3] for p in parents])
    return np.einsum("jab,jcb->jac", inverse_left_jacobian(theta), r_parent)


def inverse_left_jacobian(theta: np.ndarray) -> np.ndarray:
    """(J, 3, 3) the inverse left Jacobian of SO(3) at axis-angles (J, 3):
    ``log(exp(phi) exp(theta)) = theta + J_l^-1(theta) phi`` to first order in ``phi``."""
    angle = np.linalg.norm(theta, axis=1)
    k = np.zeros((len(theta), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -theta[:, 2], theta[:, 1], -theta[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = theta[:, 2], -theta[:, 1], theta[:, 0]
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    coef = np.where(small, 1.0 / 12.0, 1.0 / safe**2 - (1 + np.cos(safe)) / (2 * safe * np.sin(safe)))
    return np.eye(3) - 0.5 * k + coef[:, None, None] * (k @ k)


def apply_step(params: FitParams, step: np.ndarray, transforms: np.ndarray, parents) -> FitParams:
    """A copy of ``params`` moved by ``step`` (3 + 3J: translation, world rotation per joint)."""
    p = params.copy()
    theta = p.full_pose()[0].double().numpy()
    turn = step[3:].reshape(-1, 3)
    r_parent = np.stack([np.eye(3) if q < 0 else transforms[q, :3, :3] for q in parents])
    local_turn = np.einsum("jba,jb->ja", r_parent, turn)  # R_parent^T delta_j
    new = (Rotation.from_rotvec(local_turn) * Rotation.from_rotvec(theta)).as_rotvec()
    p.orient[0] = torch.as_tensor(new[0], dtype=p.orient.dtype)
    p.pose[0] = torch.as_tensor(new[1:], dtype=p.pose.dtype)
    p.transl[0] += torch.as_tensor(step[:3], dtype=p.transl.dtype)
    return p


def skew_jacobian(a: np.ndarray) -> np.ndarray:
    """(m, 3, 3 + 3J) d point / d step for points whose lever arm about each joint is ``a`` (m, J, 3)
    (zero where the joint does not carry the point): ``d x = delta_t + sum_j delta_j x a_j``."""
    m, nj, _ = a.shape
    jac = np.zeros((m, 3, 3 + 3 * nj))
    jac[:, :, :3] = np.eye(3)
    turn = jac[:, :, 3:].reshape(m, 3, nj, 3)
    # delta x a = -[a]x delta
    turn[:, 0, :, 1], turn[:, 0, :, 2] = a[:, :, 2], -a[:, :, 1]
    turn[:, 1, :, 0], turn[:, 1, :, 2] = -a[:, :, 2], a[:, :, 0]
    turn[:, 2, :, 0], turn[:, 2, :, 1] = a[:, :, 1], -a[:, :, 0]
    return jac


def joint_jacobian(posed: Posed, parents: tuple[int, ...]) -> np.ndarray:
    """(J, 3, 3 + 3J) d posed joint / d step: joint ``k`` turns about each of its ancestors."""
    p = posed.joints
    return skew_jacobian(ancestry(parents)[:, :, None] * (p[:, None, :] - p[None, :, :]))


def collision_curvature(c: Contacts, jac_v: np.ndarray, jac_j: np.ndarray, weight: float) -> np.ndarray:
    """(3 + 3J, 3 + 3J) Gauss-Newton matrix of the collision term: each vertex inside a capsule pushed
    out of it, the capsule's two joints moving with the step too. ``jac_v`` (E, 3, P): the contacts'
    vertex Jacobians; ``jac_j`` (J, 3, P): the joints'."""
    t = c.along[:, None, None]
    jq = (1 - t) * jac_j[c.bone_a] + t * jac_j[c.bone_b]  # the capsule axis's nearest point
    rows = np.einsum("ea,eap->ep", c.outward, jac_v - jq) * np.sqrt(2 * weight * c.weight / UNIT**2)[:, None]
    return rows.T @ rows


def step_system(goat: SubsetGoat, posed: Posed, ev: Evaluation, dtheta: np.ndarray, stage: Stage
                ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The loss's gradient (3 + 3J,) and Gauss-Newton matrix (3 + 3J, 3 + 3J) in the step's
    coordinates, from ``stage``'s :class:`~goatlab.fit.pose_energy.Evaluation` with its derivatives at
    ``posed``; ``dtheta`` (J, 3, 3) the local axis-angles' change per step (:func:`pose_jacobian`)."""
    parents = subset_arrays(goat).parents
    grad = vertex_gradient(goat, posed, ev.grad_vertices) + normal_gradient(goat, posed, ev.grad_normals)
    touch = ev.touch
    jac_j = joint_jacobian(posed, parents) if touch is not None else None
    if jac_j is not None:
        grad += jac_j.reshape(-1, jac_j.shape[2]).T @ ev.grad_joints.ravel()
    grad[3:] += np.einsum("jab,ja->jb", dtheta, ev.grad_pose).ravel()  # (d theta / d delta)^T g
    curved = np.flatnonzero(ev.hess_vertices.any(axis=(1, 2)))
    ids = curved if touch is None else np.union1d(curved, touch.vertex)
    jac = vertex_jacobian(goat, posed, ids)  # (m, 3, P): the curvature's (the gradient needs none)
    p = jac.shape[2]
    jc = jac[np.searchsorted(ids, curved)]
    hj = ev.hess_vertices[curved] @ jc
    hess = jc.reshape(-1, p).T @ hj.reshape(-1, p)
    if touch is not None and len(touch.vertex):
        hess += collision_curvature(touch, jac[np.searchsorted(ids, touch.vertex)], jac_j, stage.weight("collision"))
    blocks = np.einsum("jab,ja,jac->jbc", dtheta, ev.hess_pose, dtheta)  # the pose priors, diagonal in theta
    for j, b in enumerate(blocks):
        hess[3 + 3 * j:6 + 3 * j, 3 + 3 * j:6 + 3 * j] += b
    return grad, hess


def run_gauss_newton(goat: SubsetGoat, params: FitParams, stage: Stage, terms: FrameTerms,
                     callback: Callback | None = None) -> StageLog:  # fmt: skip
    """:func:`gauss_newton_steps` with numpy's BLAS on one thread for the while: its products are
    small (126 parameters), and on a loaded 2-core machine OpenBLAS's threads made them 4x slower
    (the curvature's product 9.2 against 2.3 ms)."""
    with blas_threads(1):
        return gauss_newton_steps(goat, params, stage, terms, callback)


def gauss_newton_steps(goat: SubsetGoat, params: FitParams, stage: Stage, terms: FrameTerms,
                       callback: Callback | None = None) -> StageLog:  # fmt: skip
    """Optimise the pose (``stage.free`` within :data:`goatlab.fit.stages.GAUSS_NEWTON_PARAMETERS`) in place by Levenberg-Marquardt.

    Each of ``stage.max_iters`` iterations refreshes the correspondences (every
    ``stage.match_every``-th), takes the loss's gradient and curvature
    (:func:`goatlab.fit.pose_energy.evaluate`, :func:`step_system`), and steps; a step that does
    not lower the loss at the same correspondences is retried with ten times the damping, up to
    :data:`RETRIES` times. It stops early (``converged``) when a step lowers the loss by less than
    ``stage.tol`` (relative). The log's loss is that of the parameters left.

    Raises:
        ValueError: the stage frees a parameter outside :data:`goatlab.fit.stages.GAUSS_NEWTON_PARAMETERS`.
    """
    extra = [p for p in stage.free if p not in GAUSS_NEWTON_PARAMETERS]
    if extra:
        raise ValueError(f"stage {stage.name!r}: a Gauss-Newton stage frees the pose alone, not {extra}")
    t0 = time.perf_counter()
    model = PoseModel(goat, params, stage.num_betas)
    constants = constant_terms(terms, params, stage)
    parents = subset_arrays(goat).parents
    fixed = np.zeros(3 + 3 * len(parents), bool)  # the step's coordinates held (not in stage.free)
    fixed[:3] = "transl" not in stage.free
    fixed[3:6] = "orient" not in stage.free
    fixed[6:] = "pose" not in stage.free
    keep = np.flatnonzero(~fixed)
    damping, history, converged, it = DAMPING_START, [], False, 0
    ev = None
    posed = model.pose(params)
    for it in range(1, stage.max_iters + 1):
        if (it - 1) % stage.match_every == 0 or terms.s2m is None:
            terms.refresh_at(posed.vertices, posed.normals, stage)
        ev = evaluate(terms, stage, posed, constants, derivatives=True)
        value = ev.loss
        history.append(value)
        dtheta = pose_jacobian(posed.theta, posed.transforms, parents)
        grad, hess = step_system(goat, posed, ev, dtheta, stage)
        h, g = hess[np.ix_(keep, keep)], grad[keep]
        diag = np.diag(h).copy()
        floor = tol.DEGENERATE * max(float(diag.max()), tol.ZERO)
        for _ in range(RETRIES + 1):
            step = np.zeros_like(grad)
            step[keep] = np.linalg.solve(h + np.diag(damping * diag + floor), -g)
            turn = step[3:].reshape(-1, 3)  # each joint's turn, and the move, shortened to the caps
            turn *= np.minimum(1.0, MAX_TURN_RAD / np.maximum(np.linalg.norm(turn, axis=1), tol.ZERO))[:, None]
            step[:3] *= min(1.0, MAX_MOVE_M / max(float(np.linalg.norm(step[:3])), tol.ZERO))
            trial = apply_step(params, step, posed.transforms, parents)
            trial_posed = model.pose(trial)
            trial_ev = evaluate(terms, stage, trial_posed, constants, derivatives=False)
            if trial_ev.loss < value:
                break
            damping *= DAMPING_UP
        else:
            converged = True  # no step lowers the loss: at a minimum of this linearisation
            break
        for name in ("orient", "pose", "transl"):
            getattr(params, name).copy_(getattr(trial, name))
        ev, posed = trial_ev, trial_posed  # the next iteration starts where this one stepped to
        damping = max(damping * DAMPING_DOWN, tol.DEGENERATE)
        if callback is not None:
            callback(stage.name, it, params)
        if value - trial_ev.loss < stage.tol * value or trial_ev.loss < SETTLED_LOSS:
            converged = True
            break
    loss, logged = (ev.loss, ev.terms) if ev is not None else (float("nan"), {})
    return StageLog(stage.name, it, converged, time.perf_counter() - t0, loss, logged, history, stage)
