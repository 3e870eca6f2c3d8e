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

The gradient is the exact one of the stage's whole loss (autograd, every term). The curvature is the
Gauss-Newton matrix of the terms written out here (:func:`curvature`): the robust depth pairs both
ways, the outline, the silhouette, the floor and collisions (IRLS: each residual's Geman-McClure
weight), the pose norm and the joint limits; the normals' and keypoints' terms have none. With
Levenberg-Marquardt damping, each joint's turn capped, and a step that does not lower the loss (its
correspondences held) retried with more damping, a term the curvature misses cannot make the fit
worse. Without the collisions' curvature the far hind leg and the udder took steps of half a radian
that every retry refused: the curvature must cover every term whose gradient is large.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from goatlab import tolerances as tol
from goatlab.fit.frame_terms import GROUND_SIGMA, SUPPORT_M, FrameTerms, ViewTerms
from goatlab.fit.losses import TANGENTIAL, Pairs
from goatlab.fit.optimise import UNIT, Callback, FitParams, StageLog
from goatlab.fit.stages import GAUSS_NEWTON_PARAMETERS, Stage
from goatlab.fit.subset import SubsetGoat, SubsetOutput
from goatlab.threads import blas_threads

DAMPING_START = 1e-3  # Levenberg-Marquardt damping, relative to the curvature's diagonal
DAMPING_UP, DAMPING_DOWN = 10.0, 0.3
MAX_TURN_RAD, MAX_MOVE_M = 0.15, 0.05  # a step longer than this (any joint, any axis) is shortened to it
# A stage stops once its loss is under this: a fit within about 5 mm of the points (the shipped
# walk's tracked frames end at 0.54-0.68 after one step; a goat that moved far ends its first step
# at 2-10 and gains from more).
SETTLED_LOSS = 1.0
RETRIES = 4  # rejected steps (more damping each) before an iteration gives up


@functools.lru_cache(maxsize=8)
def ancestry(parents: tuple[int, ...]) -> np.ndarray:
    """(J, J) float: ``[k, j]`` is 1 where joint ``j`` is ``k`` or one of its ancestors."""
    n = len(parents)
    anc = np.zeros((n, n))
    for k in range(n):
        j = k
        while j >= 0:
            anc[k, j] = 1.0
            j = parents[j]
    return anc


def vertex_jacobian(goat: SubsetGoat, out: SubsetOutput, params: FitParams, ids: np.ndarray) -> np.ndarray:
    """(m, 3, 3 + 3J) d vertex (metres) / d step (translation (3), world rotation of each joint (J, 3))
    of the posed subset's vertices ``ids`` (m,), from its forward pass ``out`` at ``params`` (batch of
    one, with its ``rest`` and ``transforms``)."""
    a_rel = out.transforms[0].detach().double().numpy()  # (J, 4, 4)
    rest = out.rest[0, ids].detach().double().numpy()  # (m, 3)
    s = float(params.scale()[0, 0])
    t = params.transl[0].detach().double().numpy()
    joints = out.joints[0].detach().double().numpy()  # (J, 3) posed, output frame
    w = goat.weights[ids].double().numpy()  # (m, J)
    m, nj = w.shape
    # Each vertex as each bone carries it, in the output frame: y_k = s (A_k x) + t (one matmul:
    # numpy's einsum took 40 times as long).
    rot = a_rel[:, :3, :3].transpose(2, 0, 1).reshape(3, 3 * nj)  # [b, 3k + a] = R_k[a, b]
    y = s * ((rest @ rot).reshape(m, nj, 3) + a_rel[None, :, :3, 3]) + t  # (m, J, 3)
    anc = ancestry(tuple(int(p) for p in goat.parents))
    # a_j = sum_k w_k anc[k, j] y_k - (sum_k w_k anc[k, j]) p_j
    wy = (w[:, :, None] * y).transpose(0, 2, 1)  # (m, 3, J)
    a = (wy @ anc).transpose(0, 2, 1) - (w @ anc)[:, :, None] * joints[None]  # (m, J, 3)
    return skew_jacobian(a)


def pose_jacobian(params: FitParams, transforms: np.ndarray, parents) -> np.ndarray:
    """(J, 3, 3) d theta_j / d delta_j = J_l^-1(theta_j) R_parent^T, the local axis-angle's change
    per world rotation of the step (the root's parent: the output frame); ``transforms`` (J, 4, 4)
    the skinning transforms (their rotations: the joints' world rotations)."""
    theta = params.full_pose()[0].detach().double().numpy()  # (J, 3)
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


def pair_curvature(vertices: np.ndarray, pairs: Pairs, sigma: float, weight: float) -> tuple[np.ndarray, np.ndarray]:
    """The Gauss-Newton curvature of ``weight * pair_loss(vertices, pairs, sigma) / UNIT^2`` per pair:
    the pairs' vertex ids (P,) and their (P, 3, 3) matrices d^2 loss / d vertex^2 (IRLS: each pair's
    Geman-McClure weight at its residual, the kernel's second derivative left out)."""
    if not len(pairs.vertex):
        return pairs.vertex, np.zeros((0, 3, 3))
    normal = pairs.normal.double().numpy()
    d = vertices[pairs.vertex] - pairs.target.double().numpy()
    along = (d * normal).sum(axis=1)
    r2 = along**2 + TANGENTIAL * ((d**2).sum(axis=1) - along**2)
    c = 2 * weight * robust_weight(r2, sigma) / (len(pairs.vertex) * UNIT**2)
    m = (1 - TANGENTIAL) * normal[:, :, None] * normal[:, None, :] + TANGENTIAL * np.eye(3)
    return pairs.vertex, c[:, None, None] * m


def robust_weight(r2: np.ndarray, sigma: float) -> np.ndarray:
    """d geman_mcclure(r2, sigma) / d r2: the IRLS weight of squared residuals ``r2``."""
    s2 = sigma * sigma
    return s2 * s2 / (r2 + s2) ** 2


def ground_curvature(vertices: np.ndarray, terms: FrameTerms, weight: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex ids and (m, 3, 3) curvature of the floor term (:class:`goatlab.fit.frame_terms.FrameTerms`'s
    ``ground``): the vertices below the floor, and each supporting hoof's lowest sole vertex."""
    up = terms.n_up.double().numpy()
    h = vertices @ up + float(terms.obs.ground.offset)
    nn = up[:, None] * up[None, :]
    below = np.flatnonzero(h < 0)
    lowest = np.array([ids[np.argmin(h[ids])] for ids in terms.soles])
    soles = h[lowest]
    support = lowest[soles <= soles.min() + SUPPORT_M]
    c_sole = 2 * weight * robust_weight(h[support] ** 2, GROUND_SIGMA) / (len(support) * UNIT**2)
    ids = np.concatenate([below, support])
    c = np.concatenate([np.full(len(below), 2 * weight / (len(vertices) * UNIT**2)), c_sole])
    return ids, c[:, None, None] * nn


def projection_jacobian(x: np.ndarray, terms: ViewTerms) -> tuple[np.ndarray, np.ndarray]:
    """(m, 2) pixels of camera points ``x`` (m, 3) as :meth:`ViewTerms.project` gives them, and
    their (m, 2, 3) Jacobian d pixel / d point."""
    f = terms.f.double().numpy()
    z = np.maximum(x[:, 2], 0.1)
    uv = x[:, :2] / z[:, None] * f + terms.c.double().numpy()
    duv = np.zeros((len(x), 2, 3))
    duv[:, 0, 0], duv[:, 1, 1] = f[0] / z, f[1] / z
    duv[:, 0, 2], duv[:, 1, 2] = -f[0] * x[:, 0] / z**2, -f[1] * x[:, 1] / z**2
    return uv, duv


def in_fit_frame(view: ViewTerms, ids: np.ndarray, h_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertex ids and their (m, 3, 3) curvature in the fit's frame, from the view's camera frame
    (``R^T H R``; as it is for a single view)."""
    if view.rotation is None:
        return ids, h_cam
    r = view.rotation
    return ids, np.einsum("ba,mbc,cd->mad", r, h_cam, r)


def coverage_curvature(vertices: np.ndarray, terms: ViewTerms, sigma: float, weight: float
                       ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Vertex ids and (m, 3, 3) curvature (camera frame) of one view's outline term (``coverage``):
    the rim vertices that an outline pixel lies beyond, pulled outward in the image; ``vertices``
    (n, 3) in the view's camera frame."""
    cp = terms.contour_pairs
    if cp is None:
        return np.zeros(0, int), np.zeros((0, 3, 3))
    f_mean = float(terms.f.mean())
    uv, duv = projection_jacobian(vertices[cp.vertex], terms)
    outward, depth = cp.outward.double().numpy(), cp.depth.double().numpy()
    beyond = ((cp.pixel.double().numpy() - uv) * outward).sum(axis=1)
    active = beyond > 0
    r = beyond * depth / f_mean
    dr = -(depth / f_mean)[:, None] * np.einsum("pa,pab->pb", outward, duv)  # d r / d x
    c = 2 * weight * robust_weight(r**2, sigma) / (len(uv) * UNIT**2)
    keep = np.flatnonzero(active)
    return cp.vertex[keep], c[keep, None, None] * dr[keep, :, None] * dr[keep, None, :]


def silhouette_curvature(vertices: np.ndarray, terms: ViewTerms, weight: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex ids and (m, 3, 3) curvature (camera frame) of one view's silhouette term: the vertices
    over background, drawn toward where the goat may be along the distance image's gradient
    (bilinear, as the term's ``grid_sample``); ``vertices`` (n, 3) in the view's camera frame."""
    bg = terms.background.double().numpy() if terms.background is not None else np.zeros(len(vertices))
    ids = np.flatnonzero(bg > 0)
    if not len(ids):
        return ids, np.zeros((0, 3, 3))
    x = vertices[ids]
    uv, duv = projection_jacobian(x, terms)
    image = terms.outside[0, 0].double().numpy()
    h, w = image.shape
    u0, v0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    fu, fv = uv[:, 0] - u0, uv[:, 1] - v0

    def at(du: int, dv: int) -> np.ndarray:  # zero outside the image, as grid_sample's padding
        uu, vv = u0 + du, v0 + dv
        ok = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
        return np.where(ok, image[np.clip(vv, 0, h - 1), np.clip(uu, 0, w - 1)], 0.0)

    d00, d10, d01, d11 = at(0, 0), at(1, 0), at(0, 1), at(1, 1)
    dist = (d00 * (1 - fu) + d10 * fu) * (1 - fv) + (d01 * (1 - fu) + d11 * fu) * fv
    grad_uv = np.stack([(d10 - d00) * (1 - fv) + (d11 - d01) * fv, (d01 - d00) * (1 - fu) + (d11 - d10) * fu], 1)
    f_mean = float(terms.f.mean())
    z = np.maximum(x[:, 2], 0.1)
    dr = (z / f_mean)[:, None] * np.einsum("pa,pab->pb", grad_uv, duv)
    dr[:, 2] += dist / f_mean
    c = 2 * weight * bg[ids] / (max(bg.sum(), 1.0) * UNIT**2)
    return ids, c[:, None, None] * dr[:, :, None] * dr[:, None, :]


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


def joint_jacobian(goat: SubsetGoat, out: SubsetOutput) -> np.ndarray:
    """(J, 3, 3 + 3J) d posed joint / d step: joint ``k`` turns about each of its ancestors."""
    p = out.joints[0].detach().double().numpy()
    anc = ancestry(tuple(int(q) for q in goat.parents))
    return skew_jacobian(anc[:, :, None] * (p[:, None, :] - p[None, :, :]))


@dataclasses.dataclass
class Contacts:
    """The collision term's active entries: vertices inside a capsule (the term's ``relu`` above 0)."""

    vertex: np.ndarray  # (E,) subset vertex ids
    outward: np.ndarray  # (E, 3) unit, from the capsule's axis to the vertex
    along: np.ndarray  # (E,) where on the capsule's segment the nearest point lies, 0 (bone a) to 1 (b)
    bone_a: np.ndarray  # (E,) the segment's joints
    bone_b: np.ndarray
    weight: np.ndarray  # (E,) the entry's weight in the term


def contacts(out: SubsetOutput, terms: FrameTerms) -> Contacts:
    """The vertices inside the priors' capsules at ``out`` (as :meth:`CollisionModel.loss` finds them)."""
    col = terms.priors.collision
    vid, cap, per = col.entries()
    v = out.vertices[0].detach().double().numpy()[vid]
    joints = out.joints[0].detach().double().numpy()
    pa, pb = joints[col.bone_a[cap]], joints[col.bone_b[cap]]
    ab = pb - pa
    t = np.clip(((v - pa) * ab).sum(1) / np.maximum((ab**2).sum(1), tol.ZERO), 0, 1)
    off = v - (pa + t[:, None] * ab)
    d = np.linalg.norm(off, axis=1)
    on = np.flatnonzero(col.radius[cap] > d)
    return Contacts(vid[on], off[on] / np.maximum(d[on], tol.ZERO)[:, None], t[on], col.bone_a[cap[on]],
                    col.bone_b[cap[on]], per[on])  # fmt: skip


def collision_curvature(c: Contacts, jac_v: np.ndarray, jac_j: np.ndarray, weight: float) -> np.ndarray:
    """(3 + 3J, 3 + 3J) Gauss-Newton matrix of the collision term: each vertex inside a capsule pushed
    out of it, the capsule's two joints moving with the step too. ``jac_v`` (E, 3, P): the contacts'
    vertex Jacobians; ``jac_j`` (J, 3, P): the joints'."""
    t = c.along[:, None, None]
    jq = (1 - t) * jac_j[c.bone_a] + t * jac_j[c.bone_b]  # the capsule axis's nearest point
    rows = np.einsum("ea,eap->ep", c.outward, jac_v - jq) * np.sqrt(2 * weight * c.weight / UNIT**2)[:, None]
    return rows.T @ rows


def curvature(
    goat: SubsetGoat, dtheta: np.ndarray, out: SubsetOutput, params: FitParams, terms: FrameTerms, stage: Stage
) -> np.ndarray:
    """(3 + 3J, 3 + 3J) Gauss-Newton matrix of the stage's terms: the depth pairs (both ways), the
    outline, the silhouette, the floor, collisions, the pose norm and the
    joint limits (the normals' and keypoints' terms are left to the damping)."""
    vertices = out.vertices[0].detach().double().numpy()
    n = len(vertices)
    per_vertex = np.zeros((n, 3, 3))
    parts = []
    for pairs, term in ((terms.s2m, "depth"), (terms.m2s, "model_to_depth")):
        if pairs is not None and stage.weight(term):
            parts.append(pair_curvature(vertices, pairs, stage.sigma, stage.weight(term)))
    if stage.weight("ground"):
        parts.append(ground_curvature(vertices, terms, stage.weight("ground")))
    share = terms.view_share
    for view in terms.views:
        cam = view.to_camera_np(vertices)
        if stage.weight("coverage"):
            parts.append(in_fit_frame(view, *coverage_curvature(cam, view, stage.sigma, share * stage.weight("coverage"))))
        if stage.weight("silhouette"):
            parts.append(in_fit_frame(view, *silhouette_curvature(cam, view, share * stage.weight("silhouette"))))
    for ids, h in parts:
        np.add.at(per_vertex, ids, h)
    used = np.flatnonzero(per_vertex.any(axis=(1, 2)))
    touch = contacts(out, terms) if stage.weight("collision") else None
    ids = used if touch is None else np.union1d(used, touch.vertex)
    jac = vertex_jacobian(goat, out, params, ids)  # (m, 3, P), one for both
    jj = jac[np.searchsorted(ids, used)]
    hj = per_vertex[used] @ jj
    big = jj.reshape(-1, jj.shape[2]).T @ hj.reshape(-1, jj.shape[2])
    if touch is not None and len(touch.vertex):
        big += collision_curvature(touch, jac[np.searchsorted(ids, touch.vertex)], joint_jacobian(goat, out),
                                   stage.weight("collision"))  # fmt: skip
    # The pose priors, diagonal in the local axis-angles (non-root joints): the norm everywhere, the
    # limits where a joint is past one.
    theta = params.full_pose()[0].detach().double().numpy()
    h_theta = np.zeros_like(theta)
    h_theta[1:] += 2 * stage.weight("pose_l2")
    if stage.weight("pose_limits"):
        lo, hi = terms.priors.lower.double().numpy(), terms.priors.upper.double().numpy()
        past = (theta > hi) | (theta < lo)
        past[0] = False
        h_theta += 2 * stage.weight("pose_limits") * past
    blocks = np.einsum("jab,ja,jac->jbc", dtheta, h_theta, dtheta)
    for j, b in enumerate(blocks):
        big[3 + 3 * j:6 + 3 * j, 3 + 3 * j:6 + 3 * j] += b
    return big


def step_gradient(params: FitParams, dtheta: np.ndarray) -> np.ndarray:
    """(3 + 3J,) the loss's gradient in the step's coordinates, from autograd's in the parameters'."""
    g_theta = np.concatenate([params.orient.grad.double().numpy(), params.pose.grad[0].double().numpy()])  # (J, 3)
    g_rot = np.einsum("jab,ja->jb", dtheta, g_theta)  # (d theta / d delta)^T g
    return np.concatenate([params.transl.grad[0].double().numpy(), g_rot.ravel()])


def run_gauss_newton(
    goat: SubsetGoat, forward, params: FitParams, stage: Stage, terms_fn: FrameTerms,
    callback: Callback | None = None,
) -> StageLog:  # fmt: skip
    """:func:`gauss_newton_steps` with numpy's BLAS on one thread for the while: its products are
    small (126 parameters), and on a loaded 2-core machine OpenBLAS's threads made them 4x slower
    (the curvature's product 9.2 against 2.3 ms)."""
    with blas_threads(1):
        return gauss_newton_steps(goat, forward, params, stage, terms_fn, callback)


def gauss_newton_steps(
    goat: SubsetGoat, forward, params: FitParams, stage: Stage, terms_fn: FrameTerms,
    callback: Callback | None = None,
) -> StageLog:  # fmt: skip
    """Optimise the pose (``stage.free`` within :data:`goatlab.fit.stages.GAUSS_NEWTON_PARAMETERS`) in place by Levenberg-Marquardt.

    Each of ``stage.max_iters`` iterations refreshes the correspondences (every
    ``stage.match_every``-th), takes the loss's gradient and curvature, and steps; a step that does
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
    parents = tuple(int(p) for p in goat.parents)
    fixed = np.zeros(3 + 3 * len(parents), bool)  # the step's coordinates held (not in stage.free)
    fixed[:3] = "transl" not in stage.free
    fixed[3:6] = "orient" not in stage.free
    fixed[6:] = "pose" not in stage.free
    damping, history, converged, it = DAMPING_START, [], False, 0
    loss = torch.zeros(())
    terms: dict[str, torch.Tensor] = {}

    def evaluate(p: FitParams, refresh: bool) -> tuple[SubsetOutput, dict[str, torch.Tensor], torch.Tensor]:
        out = forward(p, stage)
        values = terms_fn(out, p, stage, refresh)
        return out, values, sum(stage.weight(k) * v for k, v in values.items())

    for it in range(1, stage.max_iters + 1):
        for t in (params.orient, params.pose, params.transl):
            t.requires_grad_(True)
            t.grad = None
        out, terms, loss = evaluate(params, (it - 1) % stage.match_every == 0)
        loss.backward()
        for t in (params.orient, params.pose, params.transl):
            t.requires_grad_(False)
        value = float(loss.detach())
        history.append(value)
        transforms = out.transforms[0].detach().double().numpy()
        dtheta = pose_jacobian(params, transforms, parents)
        grad = step_gradient(params, dtheta)
        hess = curvature(goat, dtheta, out, params, terms_fn, stage)
        keep = np.flatnonzero(~fixed)
        h, g = hess[np.ix_(keep, keep)], grad[keep]
        diag = np.diag(h).copy()
        floor = tol.DEGENERATE * max(float(diag.max()), tol.ZERO)
        for _ in range(RETRIES + 1):
            step = np.zeros_like(grad)
            step[keep] = np.linalg.solve(h + np.diag(damping * diag + floor), -g)
            turn = step[3:].reshape(-1, 3)  # each joint's turn, and the move, shortened to the caps
            turn *= np.minimum(1.0, MAX_TURN_RAD / np.maximum(np.linalg.norm(turn, axis=1), tol.ZERO))[:, None]
            step[:3] *= min(1.0, MAX_MOVE_M / max(float(np.linalg.norm(step[:3])), tol.ZERO))
            trial = apply_step(params, step, transforms, parents)
            with torch.no_grad():
                _, trial_terms, trial_loss = evaluate(trial, False)
            if float(trial_loss) < value:
                break
            damping *= DAMPING_UP
        else:
            converged = True  # no step lowers the loss: at a minimum of this linearisation
            break
        for name in ("orient", "pose", "transl"):
            getattr(params, name).copy_(getattr(trial, name))
        loss, terms = trial_loss, trial_terms
        damping = max(damping * DAMPING_DOWN, tol.DEGENERATE)
        if callback is not None:
            callback(stage.name, it, params)
        if value - float(trial_loss) < stage.tol * value or float(trial_loss) < SETTLED_LOSS:
            converged = True
            break
    return StageLog(stage.name, it, converged, time.perf_counter() - t0, float(loss.detach()),
                    {k: float(stage.weight(k) * v.detach()) for k, v in terms.items()}, history, stage)  # fmt: skip
