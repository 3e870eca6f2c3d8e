"""The template's surface: a smooth union of primitives, meshed, decimated and Loop-subdivided.

Stages (as in the paper): a base mesh of about 3.6k vertices, then one Loop subdivision to about
14k. The subdivision is applied as a sparse matrix so that skinning weights, part labels and shape
displacements go through it exactly like the vertices.
"""

from __future__ import annotations

import numpy as np
import pymeshlab
import scipy.sparse as sp
import trimesh
from skimage.measure import marching_cubes
from threadpoolctl import threadpool_limits

from goatlab import tolerances as tol
from goatlab.template.primitives import Primitive, smooth_min


def field(primitives: list[Primitive], points: np.ndarray) -> np.ndarray:
    """Signed distance of the smooth union at points.

    Args:
        primitives: the body's primitives, in order (union order matters slightly for the blend).
        points: (P, 3) metres.

    Returns:
        (P,) approximate signed distance, metres (negative inside).
    """
    d = np.full(len(points), np.inf)
    for prim in primitives:
        lo, hi = prim.bounds()
        margin = 2.0 * prim.blend
        near = np.all((points >= lo - margin) & (points <= hi + margin), axis=1)
        if near.any():
            d[near] = smooth_min(d[near], prim.sdf(points[near]), prim.blend)
    return d


def primitive_distances(primitives: list[Primitive], points: np.ndarray) -> np.ndarray:
    """(P, Q) signed distance of each point to each primitive (metres)."""
    return np.stack([prim.sdf(points) for prim in primitives], axis=1)


def field_gradient(primitives: list[Primitive], points: np.ndarray, h: float = 5e-4) -> np.ndarray:
    """(P, 3) central-difference gradient of :func:`field`."""
    g = np.empty_like(points)
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        g[:, i] = (field(primitives, points + e) - field(primitives, points - e)) / (2 * h)
    return g


def project_to_surface(primitives: list[Primitive], points: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Move points onto the zero level set by Newton steps along the field gradient.

    Args:
        primitives: the body's primitives.
        points: (P, 3) points near the surface, metres.
        iterations: Newton steps.

    Returns:
        (P, 3) projected points.
    """
    p = points.copy()
    for _ in range(iterations):
        d = field(primitives, p)
        g = field_gradient(primitives, p)
        g2 = np.maximum((g * g).sum(1), tol.UNIT)
        # Limit each step so that a bad gradient cannot throw a vertex across a thin part.
        step = np.clip(d / g2, -0.01, 0.01)
        p -= step[:, None] * g
    return p


def mesh_field(primitives: list[Primitive], voxel: float) -> trimesh.Trimesh:
    """Marching cubes of the union on a regular grid; the largest connected part.

    Each primitive is evaluated only inside its own bounding box (plus its blend margin), which is
    what makes a 3 mm grid over a whole goat affordable.
    """
    boxes = np.array([p.bounds() for p in primitives])
    lo = boxes[:, 0].min(0) - 4 * voxel
    hi = boxes[:, 1].max(0) + 4 * voxel
    shape = np.ceil((hi - lo) / voxel).astype(int) + 1
    grid = np.full(shape, 1.0, dtype=np.float32)  # "far outside", clipped distance
    axes = [lo[i] + voxel * np.arange(shape[i]) for i in range(3)]
    for prim in primitives:
        plo, phi = prim.bounds()
        m = 2 * prim.blend + 2 * voxel
        sl = []
        for i in range(3):
            a = max(int(np.floor((plo[i] - m - lo[i]) / voxel)), 0)
            b = min(int(np.ceil((phi[i] + m - lo[i]) / voxel)) + 1, shape[i])
            sl.append(slice(a, b))
        gx, gy, gz = np.meshgrid(axes[0][sl[0]], axes[1][sl[1]], axes[2][sl[2]], indexing="ij")
        pts = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
        block = grid[sl[0], sl[1], sl[2]].astype(np.float64).ravel()
        block = smooth_min(block, prim.sdf(pts), prim.blend)
        grid[sl[0], sl[1], sl[2]] = block.reshape(gx.shape).astype(np.float32)
    verts, faces, _, _ = marching_cubes(grid, level=0.0, spacing=(voxel, voxel, voxel))
    mesh = trimesh.Trimesh(verts + lo, faces[:, ::-1], process=True)
    parts = mesh.split(only_watertight=False)
    mesh = max(parts, key=lambda m: len(m.faces))
    trimesh.repair.fix_normals(mesh)
    return mesh


def decimate(mesh: trimesh.Trimesh, target_vertices: int) -> trimesh.Trimesh:
    """Quadric edge-collapse decimation (MeshLab) to ``target_vertices``, keeping the topology.

    Chosen over MeshLab's isotropic remeshing, whose result changed between two installs of the same
    version (it depends on memory layout); edge collapse gives the same mesh everywhere, which the
    bit-for-bit rebuild of the shipped model needs. It runs on one OpenMP thread for the same reason.
    """
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(mesh.vertices, mesh.faces))
    with threadpool_limits(limits=1, user_api="openmp"):
        ms.meshing_decimation_quadric_edge_collapse(
            targetfacenum=2 * target_vertices - 4, qualitythr=0.6, preserveboundary=True, preservenormal=True,
            preservetopology=True, optimalplacement=True, planarquadric=True, autoclean=True,
        )  # fmt: skip
    m = ms.current_mesh()
    out = trimesh.Trimesh(m.vertex_matrix(), m.face_matrix(), process=True)
    trimesh.repair.fix_normals(out)
    return out


def loop_subdivision_matrix(faces: np.ndarray, num_vertices: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """One step of Loop subdivision of a closed triangle mesh as a sparse linear map.

    Written here rather than calling ``trimesh.remesh.subdivide_loop`` because the fitting and the
    rig need the operator itself (weights, labels and blend shapes go through the same map); the
    test suite checks it against trimesh's result.

    Args:
        faces: (F, 3) int faces of a closed manifold mesh.
        num_vertices: N.

    Returns:
        S: (N + E, N) sparse map from old to new vertices (rows sum to 1).
        new_faces: (4F, 3) faces of the subdivided mesh.
    """
    f = np.asarray(faces, dtype=np.int64)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    sorted_e = np.sort(edges, axis=1)
    uniq, inverse = np.unique(sorted_e, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    n_e = len(uniq)
    # The two vertices opposite each edge.
    opposite = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
    rows, cols, vals = [], [], []
    # Edge points: 3/8 (a + b) + 1/8 (c + d).
    for k in range(2):
        rows.append(num_vertices + np.arange(n_e))
        cols.append(uniq[:, k])
        vals.append(np.full(n_e, 3.0 / 8.0))
    rows.append(num_vertices + inverse)
    cols.append(opposite)
    vals.append(np.full(len(opposite), 1.0 / 8.0))
    # Vertex points: (1 - n beta) v + beta sum(neighbours), Loop's beta.
    nbr_a = np.concatenate([uniq[:, 0], uniq[:, 1]])
    nbr_b = np.concatenate([uniq[:, 1], uniq[:, 0]])
    valence = np.bincount(nbr_a, minlength=num_vertices).astype(np.float64)
    beta = (5.0 / 8.0 - (3.0 / 8.0 + 0.25 * np.cos(2 * np.pi / np.maximum(valence, 1))) ** 2) / np.maximum(valence, 1)
    rows.append(nbr_a)
    cols.append(nbr_b)
    vals.append(beta[nbr_a])
    rows.append(np.arange(num_vertices))
    cols.append(np.arange(num_vertices))
    vals.append(1.0 - valence * beta)
    S = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(num_vertices + n_e, num_vertices)
    )
    e = num_vertices + inverse.reshape(3, -1).T  # (F, 3): edge midpoints of (v0v1, v1v2, v2v0)
    new_faces = np.concatenate([
        np.stack([f[:, 0], e[:, 0], e[:, 2]], 1),
        np.stack([f[:, 1], e[:, 1], e[:, 0]], 1),
        np.stack([f[:, 2], e[:, 2], e[:, 1]], 1),
        np.stack([e[:, 0], e[:, 1], e[:, 2]], 1),
    ])  # fmt: skip
    return S, new_faces
