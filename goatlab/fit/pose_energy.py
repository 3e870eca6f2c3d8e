"""The single-view energy of a pose-only stage in numpy: the goat posed with her shape held, and each
term's value, exact gradient per vertex and Gauss-Newton curvature, from one pass.

A Gauss-Newton tracking step (:mod:`goatlab.fit.gauss_newton`) needs the loss, its gradient and the
terms' curvature at every iteration, and the loss again at each trial step. Through autograd that was
a forward pass of the subset goat and :class:`goatlab.fit.frame_terms.FrameTerms`'s terms, then a
backward pass: about a thousand small tensor operations, PyTorch's per-operation cost and not
arithmetic on a 2-core CPU (the shipped walk fitted every third frame, line profile: forward and terms
7.7 ms, backward 3.9, the trial's forward and terms 3.4 of an iteration's 24). Here the pose is a
handful of numpy array operations on the 2,000-vertex subset (the shape, betas, scale and detail,
is held, so the shaped rest surface is computed once a stage), and each term's gradient is written out
beside the curvature the step already needed (benchmarks/bench_live.py has the time it saves).

Every term of :class:`~goatlab.fit.frame_terms.FrameTerms` is here with the same value, and the
gradient is the exact one (``tests/test_pose_energy.py`` checks both against autograd's); the terms
that do not depend on the pose (shape, scale_to_one, the detail's) are constants of the stage. The
curvature is Gauss-Newton's (IRLS: each robust residual's Geman-McClure weight, the kernel's second
derivative left out) for the depth pairs, the outline, the silhouette, the floor, the collisions and
the pose priors; the normals' and keypoints' terms have none (the step's damping covers them).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from goatlab import tolerances as tol
from goatlab.fit.frame_terms import GROUND_SIGMA, IMAGE_TERMS, SUPPORT_M, FrameTerms, ViewTerms
from goatlab.fit.losses import TANGENTIAL, Pairs, geman_mcclure
from goatlab.fit.optimise import UNIT, FitParams
from goatlab.fit.priors import detail_terms
from goatlab.fit.stages import Stage
from goatlab.fit.subset import SubsetGoat
from goatlab.model import lbs as L

# The terms that do not move with the pose: their values are the stage's constants.
CONSTANT_TERMS = ("scale_to_one", "shape", "detail_size", "detail_smooth")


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


@dataclasses.dataclass(frozen=True)
class SubsetArrays:
    """A :class:`SubsetGoat`'s skinning arrays in float64 numpy (made once per subset)."""

    weights: np.ndarray  # (n, J)
    rest_normals: np.ndarray  # (n, 3) unit, the template's
    parents: tuple[int, ...]
    parent: np.ndarray  # (J,) each joint's parent, the root its own
    is_child: np.ndarray  # (J,) bool: not the root
    levels: list[np.ndarray]  # the non-root joints by depth in the tree, shallowest first
    landmark_faces: np.ndarray  # (L, 3) subset vertex ids
    landmark_bary: np.ndarray  # (L, 3)


@functools.lru_cache(maxsize=4)
def subset_arrays(goat: SubsetGoat) -> SubsetArrays:
    parents = tuple(int(p) for p in goat.parents)
    return SubsetArrays(goat.weights.double().numpy(), goat.rest_normals.double().numpy(), parents,
                        np.array([max(p, 0) for p in parents]), np.asarray(parents) >= 0,
                        [idx.numpy() for _, idx in L._tree_levels(parents)[1:]], goat.landmark_faces.numpy(),
                        goat.landmark_bary.double().numpy())  # fmt: skip


@dataclasses.dataclass
class Posed:
    """The subset goat in one pose (fit frame, metres), and what its skinning started from."""

    vertices: np.ndarray  # (n, 3)
    normals: np.ndarray  # (n, 3) unit
    joints: np.ndarray  # (J, 3)
    landmarks: np.ndarray  # (L, 3)
    rest: np.ndarray  # (n, 3) the shaped rest surface, before scale and translation
    transforms: np.ndarray  # (J, 4, 4) the skinning transforms (of rest points; rotations: the bones' world ones)
    normal_length: np.ndarray  # (n,) the length of each blended rotation's rest normal, before normalising
    scale: float
    transl: np.ndarray  # (3,)
    theta: np.ndarray  # (J, 3) the local axis-angles, the root first


class PoseModel:
    """The subset goat with the shape of ``params`` held (betas, scale, detail), posed in numpy as
    :class:`SubsetGoat` poses it (the same linear blend skinning and skinned normals).

    Args:
        goat: the subset.
        params: the fit's parameters (their shape is held; :meth:`pose` takes any pose).
        num_betas: the shape coefficients the stage uses (None: all).
    """

    def __init__(self, goat: SubsetGoat, params: FitParams, num_betas: int | None = None) -> None:
        self.goat, self.arrays = goat, subset_arrays(goat)
        k = goat.model.num_betas if num_betas is None else num_betas
        with torch.no_grad():
            detail = params.detail if params.uses_detail() else None
            rest, joints = goat.rest_shape(params.betas[:, :k], detail)
        self.rest = rest[0].double().numpy()  # (n, 3)
        self.j_rest = joints[0].double().numpy()  # (J, 3)
        self.scale = float(params.scale()[0, 0])

    def pose(self, params: FitParams) -> Posed:
        """The subset at ``params``'s pose and translation (its shape: the held one)."""
        theta = params.full_pose()[0].detach().double().numpy()
        transl = params.transl[0].detach().double().numpy()
        a = self.arrays
        local = np.zeros((len(theta), 4, 4))
        local[:, :3, :3] = Rotation.from_rotvec(theta).as_matrix()
        local[:, 3, 3] = 1.0
        local[:, :3, 3] = self.j_rest - a.is_child[:, None] * self.j_rest[a.parent]
        world = local
        for idx in a.levels:  # as lbs.batch_rigid_transform: a level's parents are posed before it
            world[idx] = world[a.parent[idx]] @ local[idx]
        rel = world.copy()
        rel[:, :3, 3] -= np.einsum("jab,jb->ja", world[:, :3, :3], self.j_rest)
        blend = (a.weights @ rel[:, :3, :].reshape(len(theta), 12)).reshape(-1, 3, 4)  # (n, 3, 4)
        skinned = np.einsum("nab,nb->na", blend[:, :, :3], self.rest) + blend[:, :, 3]
        turned = np.einsum("nab,nb->na", blend[:, :, :3], a.rest_normals)
        length = np.linalg.norm(turned, axis=1)
        vertices = self.scale * skinned + transl
        landmarks = np.einsum("lk,lkc->lc", a.landmark_bary, vertices[a.landmark_faces])
        return Posed(vertices, turned / np.maximum(length, tol.ZERO)[:, None], self.scale * world[:, :3, 3] + transl,
                     landmarks, self.rest, rel, length, self.scale, transl, theta)  # fmt: skip


def robust_weight(r2: np.ndarray, sigma: float) -> np.ndarray:
    """d geman_mcclure(r2, sigma) / d r2: the IRLS weight of squared residuals ``r2``."""
    s2 = sigma * sigma
    return s2 * s2 / (r2 + s2) ** 2


@dataclasses.dataclass
class Part:
    """One term (unweighted, as :class:`FrameTerms` gives it) at a pose: its value, and with the
    derivatives its gradient at some vertices (``ids`` (m,), ``grad`` (m, 3) per metre) and those
    vertices' Gauss-Newton matrices (``hess`` (m, 3, 3); None: the term has none)."""

    value: float
    ids: np.ndarray | None = None
    grad: np.ndarray | None = None
    hess: np.ndarray | None = None


def pair_part(vertices: np.ndarray, pairs: Pairs, sigma: float, derivatives: bool) -> Part:
    """:func:`goatlab.fit.losses.pair_loss` / UNIT^2: robust point-to-plane distances of matched pairs."""
    if not len(pairs.vertex):
        return Part(0.0, pairs.vertex, np.zeros((0, 3)), np.zeros((0, 3, 3)))
    normal = pairs.normal.double().numpy()
    d = vertices[pairs.vertex] - pairs.target.double().numpy()
    along = (d * normal).sum(axis=1)
    r2 = along**2 + TANGENTIAL * ((d**2).sum(axis=1) - along**2)
    n = len(r2)
    value = float(geman_mcclure(r2, sigma).mean()) / UNIT**2
    if not derivatives:
        return Part(value)
    c = robust_weight(r2, sigma) / (n * UNIT**2)
    grad = 2 * c[:, None] * ((1 - TANGENTIAL) * along[:, None] * normal + TANGENTIAL * d)
    m = (1 - TANGENTIAL) * normal[:, :, None] * normal[:, None, :] + TANGENTIAL * np.eye(3)
    return Part(value, pairs.vertex, grad, 2 * c[:, None, None] * m)


def ground_part(vertices: np.ndarray, terms: FrameTerms, derivatives: bool) -> Part:
    """The floor term: no vertex below the floor, each supporting hoof's lowest sole vertex drawn to it."""
    up = terms.n_up.double().numpy()
    h = vertices @ up + float(terms.obs.ground.offset)
    lowest = np.array([ids[np.argmin(h[ids])] for ids in terms.soles])
    soles = h[lowest]
    support = lowest[soles <= soles.min() + SUPPORT_M]
    below = np.flatnonzero(h < 0)
    value = (float((h[below] ** 2).sum()) / len(h) + float(geman_mcclure(h[support] ** 2, GROUND_SIGMA).mean())) / UNIT**2
    if not derivatives:
        return Part(value)
    c_below = np.full(len(below), 1.0 / (len(h) * UNIT**2))
    c_sole = robust_weight(h[support] ** 2, GROUND_SIGMA) / (len(support) * UNIT**2)
    ids = np.concatenate([below, support])
    c = np.concatenate([c_below, c_sole])
    return Part(value, ids, 2 * (c * h[ids])[:, None] * up, 2 * c[:, None, None] * (up[:, None] * up[None, :]))


def projection_jacobian(x: np.ndarray, view: ViewTerms) -> tuple[np.ndarray, np.ndarray]:
    """(m, 2) pixels of camera points ``x`` (m, 3) as :meth:`ViewTerms.project` gives them, and
    their (m, 2, 3) Jacobian d pixel / d point."""
    f = view.f.double().numpy()
    z = np.maximum(x[:, 2], 0.1)
    uv = x[:, :2] / z[:, None] * f + view.c.double().numpy()
    duv = np.zeros((len(x), 2, 3))
    duv[:, 0, 0], duv[:, 1, 1] = f[0] / z, f[1] / z
    duv[:, 0, 2], duv[:, 1, 2] = -f[0] * x[:, 0] / z**2, -f[1] * x[:, 1] / z**2
    return uv, duv


def coverage_part(cam: np.ndarray, view: ViewTerms, sigma: float, derivatives: bool) -> Part | None:
    """One view's outline term (``coverage``), camera frame: the rim vertices that an outline pixel
    lies beyond, pulled outward in the image; None where the view has no outline pairs."""
    cp = view.contour_pairs
    if cp is None:
        return None
    f_mean = float(view.f.double().mean())
    uv, duv = projection_jacobian(cam[cp.vertex], view)
    outward, depth = cp.outward.double().numpy(), cp.depth.double().numpy()
    beyond = np.maximum(((cp.pixel.double().numpy() - uv) * outward).sum(axis=1), 0.0)
    r = beyond * depth / f_mean
    value = float(geman_mcclure(r**2, sigma).mean()) / UNIT**2
    if not derivatives:
        return Part(value)
    keep = np.flatnonzero(beyond > 0)
    dr = -(depth[keep] / f_mean)[:, None] * np.einsum("pa,pab->pb", outward[keep], duv[keep])  # d r / d x
    c = robust_weight(r[keep] ** 2, sigma) / (len(r) * UNIT**2)
    return Part(value, cp.vertex[keep], 2 * (c * r[keep])[:, None] * dr, 2 * c[:, None, None] * dr[:, :, None] * dr[:, None, :])


def silhouette_part(cam: np.ndarray, view: ViewTerms, derivatives: bool) -> Part:
    """One view's silhouette term, camera frame: the vertices over background pay their distance to
    the mask (the distance image sampled bilinearly, zero outside it, as the term's ``grid_sample``)."""
    bg = view.background.double().numpy()
    ids = np.flatnonzero(bg > 0)
    norm = max(float(bg.sum()), 1.0) * UNIT**2
    if not len(ids):
        return Part(0.0, ids, np.zeros((0, 3)), np.zeros((0, 3, 3)))
    x = cam[ids]
    uv, duv = projection_jacobian(x, view)
    image = view.outside[0, 0].numpy()
    h, w = image.shape
    u0, v0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    fu, fv = uv[:, 0] - u0, uv[:, 1] - v0

    def at(du: int, dv: int) -> np.ndarray:  # zero outside the image, as grid_sample's padding
        uu, vv = u0 + du, v0 + dv
        ok = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
        return np.where(ok, image[np.clip(vv, 0, h - 1), np.clip(uu, 0, w - 1)], 0.0).astype(float)

    d00, d10, d01, d11 = at(0, 0), at(1, 0), at(0, 1), at(1, 1)
    dist = (d00 * (1 - fu) + d10 * fu) * (1 - fv) + (d01 * (1 - fu) + d11 * fu) * fv  # pixels
    f_mean = float(view.f.double().mean())
    dist_m = dist * x[:, 2] / f_mean
    value = float((bg[ids] * dist_m**2).sum()) / norm
    if not derivatives:
        return Part(value)
    grad_uv = np.stack([(d10 - d00) * (1 - fv) + (d11 - d01) * fv, (d01 - d00) * (1 - fu) + (d11 - d10) * fu], 1)
    dr = (x[:, 2] / f_mean)[:, None] * np.einsum("pa,pab->pb", grad_uv, duv)  # d dist_m / d x
    dr[:, 2] += dist / f_mean
    c = bg[ids] / norm
    return Part(value, ids, 2 * (c * dist_m)[:, None] * dr, 2 * c[:, None, None] * dr[:, :, None] * dr[:, None, :])


def keypoint_part(landmarks_cam: np.ndarray, view: ViewTerms, sigma: float, derivatives: bool) -> Part | None:
    """One view's 2D keypoint term, camera frame, with its gradient at the landmarks (``ids`` index
    the landmarks, not vertices; no curvature); None without keypoints."""
    if view.obs.keypoints is None or not len(view.kp_model):
        return None
    ids = np.asarray(view.kp_model)
    x = landmarks_cam[ids]
    uv, duv = projection_jacobian(x, view)
    f_mean = float(view.f.double().mean())
    e = uv - view.kp_uv.double().numpy()
    e2 = (e**2).sum(axis=1)
    z = x[:, 2]
    r2 = e2 * z**2 / f_mean**2
    conf = view.kp_conf.double().numpy()
    norm = max(float(conf.sum()), tol.UNIT) * UNIT**2
    value = float((conf * geman_mcclure(r2, 2 * sigma)).sum()) / norm
    if not derivatives:
        return Part(value)
    dr2 = 2 * (z**2 / f_mean**2)[:, None] * np.einsum("pa,pab->pb", e, duv)
    dr2[:, 2] += 2 * e2 * z / f_mean**2
    return Part(value, ids, (conf * robust_weight(r2, 2 * sigma) / norm)[:, None] * dr2)


def to_fit_frame(view: ViewTerms, part: Part) -> Part:
    """A camera-frame part's gradient and curvature in the fit's frame (``R^T g``, ``R^T H R``)."""
    if view.rotation is None or part.ids is None:
        return part
    r = view.rotation
    hess = None if part.hess is None else np.einsum("ba,mbc,cd->mad", r, part.hess, r)
    return Part(part.value, part.ids, part.grad @ r, hess)


@dataclasses.dataclass
class Contacts:
    """The collision term's active entries: vertices inside a capsule (the term's ``relu`` above 0)."""

    vertex: np.ndarray  # (E,) subset vertex ids
    outward: np.ndarray  # (E, 3) unit, from the capsule's axis to the vertex
    along: np.ndarray  # (E,) where on the capsule's segment the nearest point lies, 0 (bone a) to 1 (b)
    bone_a: np.ndarray  # (E,) the segment's joints
    bone_b: np.ndarray
    weight: np.ndarray  # (E,) the entry's weight in the term
    depth: np.ndarray  # (E,) metres inside the capsule


def contacts(posed: Posed, terms: FrameTerms) -> Contacts:
    """The vertices inside the priors' capsules at ``posed`` (as :meth:`CollisionModel.loss` finds them)."""
    col = terms.priors.collision
    vid, cap, per = col.entries()
    v = posed.vertices[vid]
    pa, pb = posed.joints[col.bone_a[cap]], posed.joints[col.bone_b[cap]]
    ab = pb - pa
    t = np.clip(((v - pa) * ab).sum(1) / np.maximum((ab**2).sum(1), tol.ZERO), 0, 1)
    off = v - (pa + t[:, None] * ab)
    d = np.linalg.norm(off, axis=1)
    on = np.flatnonzero(col.radius[cap] > d)
    return Contacts(vid[on], off[on] / np.maximum(d[on], tol.ZERO)[:, None], t[on], col.bone_a[cap[on]],
                    col.bone_b[cap[on]], per[on], col.radius[cap[on]] - d[on])  # fmt: skip


@dataclasses.dataclass
class Evaluation:
    """The stage's loss at a pose; with the derivatives, its gradient and curvature per vertex, per
    normal, per joint and per local axis-angle (every array weighted: the loss's own)."""

    loss: float
    terms: dict[str, float]  # each term's weighted value (a StageLog's ``terms``)
    grad_vertices: np.ndarray | None = None  # (n, 3)
    hess_vertices: np.ndarray | None = None  # (n, 3, 3)
    grad_normals: np.ndarray | None = None  # (n, 3) d loss / d unit normal
    grad_joints: np.ndarray | None = None  # (J, 3)
    grad_pose: np.ndarray | None = None  # (J, 3) d loss / d local axis-angle
    hess_pose: np.ndarray | None = None  # (J, 3) the pose priors' curvature, diagonal in the axis-angles
    touch: Contacts | None = None  # the collisions' active entries (their curvature needs the joints' Jacobian)


def constant_terms(terms: FrameTerms, params: FitParams, stage: Stage) -> dict[str, float]:
    """The unweighted terms of ``stage`` that do not move with the pose (:data:`CONSTANT_TERMS`), as
    :class:`FrameTerms` gives them."""
    w = stage.weight
    out: dict[str, float] = {}
    with torch.no_grad():
        if w("scale_to_one"):
            out["scale_to_one"] = float((params.log_scale**2).sum()) / UNIT**2
        if w("shape"):
            out["shape"] = float(terms.priors.shape.loss(params.betas))
        if (w("detail_size") or w("detail_smooth")) and params.detail.shape[1]:
            out.update({k: float(v) for k, v in detail_terms(params.detail, terms.goat.model.detail_basis.eigenvalues).items()})
    return out


def evaluate(terms: FrameTerms, stage: Stage, posed: Posed, constants: dict[str, float], derivatives: bool) -> Evaluation:
    """The stage's loss at ``posed`` with ``terms``'s correspondences as they are (the same value as
    :class:`FrameTerms` gives; ``constants`` from :func:`constant_terms`); with ``derivatives`` its
    gradient and curvature too."""
    w = stage.weight
    v = posed.vertices
    n, nj = len(v), len(posed.joints)
    values: dict[str, float] = {}
    ev = Evaluation(0.0, {})
    if derivatives:
        ev.grad_vertices, ev.hess_vertices = np.zeros((n, 3)), np.zeros((n, 3, 3))
        ev.grad_normals, ev.grad_joints = np.zeros((n, 3)), np.zeros((nj, 3))
        ev.grad_pose, ev.hess_pose = np.zeros((nj, 3)), np.zeros((nj, 3))

    def add(name: str, part: Part, share: float = 1.0) -> None:
        values[name] = values.get(name, 0.0) + share * part.value
        if derivatives and part.ids is not None and w(name):
            c = share * w(name)
            np.add.at(ev.grad_vertices, part.ids, c * part.grad)
            if part.hess is not None:
                np.add.at(ev.hess_vertices, part.ids, c * part.hess)

    add("depth", pair_part(v, terms.s2m, stage.sigma, derivatives))
    add("model_to_depth", pair_part(v, terms.m2s, stage.sigma, derivatives))
    if w("depth_normal") and len(terms.s2m.vertex):
        target = terms.s2m.normal.double().numpy()
        ids = terms.s2m.vertex
        values["depth_normal"] = float((1 - (posed.normals[ids] * target).sum(axis=1)).mean())
        if derivatives:
            np.add.at(ev.grad_normals, ids, -w("depth_normal") / len(ids) * target)
    per_view: dict[str, list[tuple[ViewTerms, Part]]] = {key: [] for key in IMAGE_TERMS}
    for view in terms.views:
        cam = view.to_camera_np(v)
        if w("silhouette"):
            per_view["silhouette"].append((view, silhouette_part(cam, view, derivatives)))
        if w("coverage"):
            per_view["coverage"].append((view, coverage_part(cam, view, stage.sigma, derivatives)))
        if w("keypoints"):
            per_view["keypoints"].append((view, keypoint_part(view.to_camera_np(posed.landmarks), view,
                                                             stage.sigma, derivatives)))  # fmt: skip
    for key in IMAGE_TERMS:  # each image term: the mean over the views that have it
        seen = [(view, part) for view, part in per_view[key] if part is not None]
        for view, part in seen:
            part = to_fit_frame(view, part)
            if key == "keypoints":  # a landmark's gradient goes to its triangle's vertices
                values[key] = values.get(key, 0.0) + part.value / len(seen)
                if derivatives:
                    a = subset_arrays(terms.goat)
                    g = (a.landmark_bary[part.ids][:, :, None] * part.grad[:, None, :]) * (w(key) / len(seen))
                    np.add.at(ev.grad_vertices, a.landmark_faces[part.ids].ravel(), g.reshape(-1, 3))
            else:
                add(key, part, 1.0 / len(seen))
    if w("ground"):
        add("ground", ground_part(v, terms, derivatives))
    if w("collision"):
        touch = contacts(posed, terms)
        values["collision"] = float((touch.depth**2 * touch.weight).sum()) / UNIT**2
        if derivatives:
            ev.touch = touch
            g = (2 * w("collision") / UNIT**2 * touch.depth * touch.weight)[:, None] * touch.outward  # -d loss / d depth
            np.add.at(ev.grad_vertices, touch.vertex, -g)
            np.add.at(ev.grad_joints, touch.bone_a, (1 - touch.along)[:, None] * g)
            np.add.at(ev.grad_joints, touch.bone_b, touch.along[:, None] * g)
    theta = posed.theta
    if w("pose_limits"):
        lo, hi = terms.priors.lower.double().numpy(), terms.priors.upper.double().numpy()
        excess = np.maximum(theta - hi, 0) - np.maximum(lo - theta, 0)
        excess[0] = 0.0  # the root is free
        values["pose_limits"] = float((excess**2).sum())
        if derivatives:
            ev.grad_pose += 2 * w("pose_limits") * excess
            ev.hess_pose += 2 * w("pose_limits") * (excess != 0)
    if w("pose_l2"):
        values["pose_l2"] = float((theta[1:] ** 2).sum())
        if derivatives:
            ev.grad_pose[1:] += 2 * w("pose_l2") * theta[1:]
            ev.hess_pose[1:] += 2 * w("pose_l2")
    values.update(constants)
    ev.terms = {k: w(k) * x for k, x in values.items()}
    ev.loss = float(sum(ev.terms.values()))
    return ev
