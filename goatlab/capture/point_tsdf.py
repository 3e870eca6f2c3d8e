"""A surface from oriented points: a point-based truncated signed distance field and its zero level set.

For points that no depth image holds any more (a moving goat's captures warped into one pose,
:mod:`goatlab.fit.window_fusion`), a depth-image TSDF (:mod:`goatlab.capture.fusion`) cannot take
them. Here each voxel near the points gets the signed distance to the surface the points and their
normals describe, averaged over the points within ``radius`` (Gaussian weights of their distance,
sigma ``radius / 2``)::

    sdf(x) = sum_k w_k n_k . (x - p_k) / sum_k w_k

and the voxels whose weight sum is under ``min_weight`` (too few points near them) are left out, so
the surface ends where the points end instead of closing over holes. Marching cubes
(scikit-image, restricted to the voxels with a value) extracts the zero level set; the small
connected pieces are dropped as :func:`goatlab.capture.fusion.fuse_depth_views` drops them.
Averaging many points per voxel is what fusion buys: the sensor's noise falls as the points per
voxel grow.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

from goatlab import tolerances as tol
from goatlab.capture.fusion import largest_components
from goatlab.io.errors import GoatlabInputError

MAX_NEIGHBOURS = 24  # points averaged per voxel at most (the nearest)


def points_to_mesh(
    points: np.ndarray,
    normals: np.ndarray,
    voxel: float = 0.004,
    radius: float = 0.008,
    min_weight: float = 2.0,
    min_component_fraction: float = 0.01,
) -> trimesh.Trimesh:
    """The surface of oriented points (see the module docstring).

    Args:
        points: (P, 3) float, metres.
        normals: (P, 3) float unit normals, outward (toward the cameras that saw them).
        voxel: the field's voxel edge, metres.
        radius: points within this of a voxel centre vote on its distance, metres (at least a voxel).
        min_weight: a voxel needs this Gaussian weight sum (about this many points near it) to count.
        min_component_fraction: pieces with fewer triangles than this fraction of the largest's are dropped.

    Returns:
        The surface, metres, triangles facing along the normals.

    Raises:
        GoatlabInputError: mismatched or too few points, or no surface in them.
    """
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.ndim != 2 or points.shape[1:] != (3,) or normals.shape != points.shape:
        raise GoatlabInputError(f"point fusion: points and normals must both be (P, 3), got {points.shape}, {normals.shape}")
    if not (voxel > 0 and radius >= voxel):
        raise GoatlabInputError(f"point fusion: need voxel > 0 and radius >= voxel, got {voxel}, {radius}")
    if len(points) < 4:
        raise GoatlabInputError(f"point fusion: {len(points)} points are too few to form a surface")
    pad = int(np.ceil(radius / voxel)) + 1
    origin = points.min(axis=0) - pad * voxel
    shape = tuple(np.floor((points.max(axis=0) - origin) / voxel).astype(int) + pad + 1)
    near = np.zeros(shape, dtype=bool)
    near[tuple(np.floor((points - origin) / voxel).astype(int).T)] = True
    near = ndimage.binary_dilation(near, iterations=pad - 1)
    cells = np.argwhere(near)
    centres = origin + cells * voxel
    d, idx = cKDTree(points).query(centres, MAX_NEIGHBOURS, distance_upper_bound=radius)
    found = np.isfinite(d)
    idx = np.where(found, idx, 0)
    w = np.where(found, np.exp(-0.5 * (d / (0.5 * radius)) ** 2), 0.0)
    signed = np.einsum("vkc,vkc->vk", normals[idx], centres[:, None] - points[idx])
    total = w.sum(axis=1)
    sdf = np.zeros(shape, dtype=np.float32)
    ok = total >= min_weight
    sdf[tuple(cells[ok].T)] = ((w * signed).sum(axis=1)[ok] / np.maximum(total[ok], tol.ZERO)).astype(np.float32)
    valid = np.zeros(shape, dtype=bool)
    valid[tuple(cells[ok].T)] = True
    if not (valid.any() and (sdf[valid] < 0).any() and (sdf[valid] > 0).any()):
        raise GoatlabInputError("point fusion: the points are too sparse to form a surface")
    # Every voxel without a value takes its nearest valid voxel's, so no cube at the field's edge
    # crosses zero between a value and a filler.
    nearest = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
    sdf = sdf[tuple(nearest)]
    try:
        verts, faces, _, _ = marching_cubes(sdf, level=0.0, spacing=(voxel,) * 3, mask=_whole_cubes(valid))
    except (ValueError, RuntimeError) as err:
        raise GoatlabInputError("point fusion: the points are too sparse to form a surface") from err
    verts, faces, _ = largest_components(verts + origin, faces.astype(np.int64), None, min_component_fraction)
    if not len(faces):
        raise GoatlabInputError("point fusion: no surface left after dropping the small pieces")
    return trimesh.Trimesh(verts, faces, process=False)


def _whole_cubes(valid: np.ndarray) -> np.ndarray:
    """(X, Y, Z) bool: the voxels whose cube to the next voxel along each axis has all eight corners valid
    (scikit-image's marching cubes reads a cube's other corners whatever their mask says)."""
    whole = valid.copy()
    whole[-1], whole[:, -1], whole[:, :, -1] = False, False, False
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                if dx or dy or dz:
                    whole[: whole.shape[0] - 1, : whole.shape[1] - 1, : whole.shape[2] - 1] &= valid[
                        dx : valid.shape[0] - 1 + dx, dy : valid.shape[1] - 1 + dy, dz : valid.shape[2] - 1 + dz
                    ]
    return whole
