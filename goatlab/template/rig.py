"""Rigging the template: skinning weights, the joint regressor, part labels, surface points.

Weights start from the body plan itself: every vertex belongs to the primitives it is made of (a
softmax of their distances), each primitive to its bone(s); an implicit heat step over the surface then blends
them across the joints, and the 4 largest influences per vertex are kept (game-engine and glTF
friendly, and exact in the exported ``.glb``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.optimize import nnls
from scipy.sparse.linalg import splu

from goatlab.model.skeleton import JOINT_INDEX, NUM_JOINTS, PART_NAMES
from goatlab.template.primitives import Primitive
from goatlab.template.surface import primitive_distances

MAX_INFLUENCES = 4


def primitive_membership(primitives: list[Primitive], points: np.ndarray, tau: float = 0.006) -> np.ndarray:
    """(P, Q) soft membership of points in primitives: softmax of -distance / tau (rows sum to 1)."""
    d = primitive_distances(primitives, points)
    z = -(d - d.min(axis=1, keepdims=True)) / tau
    e = np.exp(np.maximum(z, -60.0))
    return e / e.sum(axis=1, keepdims=True)


def _heat_operator(vertices: np.ndarray, faces: np.ndarray, blend: float):
    """Factorised implicit heat step ``(I + t L)^-1`` on the surface graph, ``t = blend^2``.

    ``L`` weighs each edge by 1 / length^2, so the blend spreads over about ``blend`` metres whatever
    the tessellation. Returns a solver for (N, k) right-hand sides.
    """
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    e, length = mesh.edges_unique, mesh.edges_unique_length
    w = 1.0 / length**2
    n = len(vertices)
    adj = sp.coo_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
    lap = sp.diags(np.asarray(adj.sum(axis=1)).ravel()) - adj
    return splu((sp.eye(n) + blend**2 * lap).tocsc()).solve


def keep_largest(weights: np.ndarray, k: int = MAX_INFLUENCES) -> np.ndarray:
    """Zero all but the ``k`` largest weights of each row and renormalise. (N, J) -> (N, J)."""
    idx = np.argsort(-weights, axis=1)[:, k:]
    w = weights.copy()
    np.put_along_axis(w, idx, 0.0, axis=1)
    return w / w.sum(axis=1, keepdims=True)


# Blend length of the skinning weights across a joint (metres). Exceptions: teats are shorter than
# the default blend and would be washed out by their udder; the udder's attachment is a wide soft
# skin fold, so the udder blends into the belly over a longer distance.
BLEND_LENGTH = 0.032
JOINT_BLEND = {"teat_l": 0.01, "teat_r": 0.01, "udder": 0.06}


def skinning_weights(primitives: list[Primitive], vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Smooth skinning weights from the body plan.

    Each vertex's rigid bone assignment (its primitives' bones, by membership) is diffused over the
    surface by an implicit heat step of :data:`BLEND_LENGTH` (:data:`JOINT_BLEND` for the bones
    named there), then the largest :data:`MAX_INFLUENCES` are kept.

    Args:
        primitives: the body plan's primitives (each names its bone or bones).
        vertices: (N, 3) surface, metres.
        faces: (F, 3).

    Returns:
        (N, 41) weights, at most :data:`MAX_INFLUENCES` non-zero per row, rows summing to 1.
    """
    member = primitive_membership(primitives, vertices)
    w = np.zeros((len(vertices), NUM_JOINTS))
    for q, prim in enumerate(primitives):
        for bone, bw in prim.bone_weights(vertices).items():
            w[:, JOINT_INDEX[bone]] += member[:, q] * bw
    special = [JOINT_INDEX[n] for n in JOINT_BLEND]
    rest = [j for j in range(NUM_JOINTS) if j not in special]
    w[:, rest] = _heat_operator(vertices, faces, BLEND_LENGTH)(w[:, rest])
    for name, j in zip(JOINT_BLEND, special):
        w[:, j] = _heat_operator(vertices, faces, JOINT_BLEND[name])(w[:, j])
    return keep_largest(np.maximum(w, 0.0))


def part_labels(primitives: list[Primitive], vertices: np.ndarray) -> np.ndarray:
    """(N,) int part code (index into ``PART_NAMES``) of each vertex: its dominant primitive's part."""
    member = primitive_membership(primitives, vertices)
    codes = np.array([PART_NAMES.index(p.part) for p in primitives])
    return codes[member.argmax(axis=1)]


def _sphere_directions() -> np.ndarray:
    """(26, 3) unit directions to the faces, edges and corners of a cube."""
    g = np.array([[x, y, z] for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1) if (x, y, z) != (0, 0, 0)], float)
    return g / np.linalg.norm(g, axis=1, keepdims=True)


def surface_point(mesh: trimesh.Trimesh, face: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(P, 3) barycentric coordinates of points (P, 3) on the given faces (P,)."""
    return trimesh.triangles.points_to_barycentric(mesh.triangles[face], point)


def joint_regressor(mesh: trimesh.Trimesh, joints: np.ndarray, prior_weight: float = 1e-3) -> np.ndarray:
    """A sparse joint regressor: each joint as a convex combination of surface points around it.

    Rays from the joint in 26 directions hit the surface around it; the joint is written as a
    non-negative combination of those hits (summing to 1, exact to well under a millimetre), pulled
    toward weights that favour near hits, then spread to the hit triangles' vertices.

    Args:
        mesh: the template surface.
        joints: (J, 3) joint positions inside the body, metres.
        prior_weight: strength of the pull toward near hits.

    Returns:
        (J, N) regressor, rows summing to 1, ``R @ vertices`` reproduces ``joints``.
    """
    dirs = _sphere_directions()
    reg = np.zeros((len(joints), len(mesh.vertices)))
    for j, p in enumerate(joints):
        origins = np.repeat(p[None], len(dirs), axis=0)
        loc, ray_idx, tri = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
        dist = np.linalg.norm(loc - p, axis=1)
        prior = 1.0 / np.maximum(dist, 1e-3) ** 2
        prior /= prior.sum()
        big = 1e3
        a = np.vstack([big * loc.T, big * np.ones((1, len(loc))), np.sqrt(prior_weight) * np.eye(len(loc))])
        b = np.concatenate([big * p, [big], np.sqrt(prior_weight) * prior])
        c, _ = nnls(a, b, maxiter=2000)
        c /= c.sum()
        bary = surface_point(mesh, tri, loc)
        for ck, t, bk in zip(c, tri, bary):
            reg[j, mesh.faces[t]] += ck * bk
    return reg
