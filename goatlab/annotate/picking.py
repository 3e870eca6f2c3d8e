"""Ray picking: a browser click gives a ray (origin, direction), not a hit; these find the hit.

On a triangle mesh the ray is cast with trimesh (Embree when ``embreex`` is installed) and the first
surface hit is returned. On a point cloud, which has no surface, the point picked is the front-most
of those within a tolerance of the ray.
"""

from __future__ import annotations

import numpy as np
import trimesh

from goatlab.annotate.scan import Scan

# How far (metres) a point may lie from the clicked ray and still be picked on a point cloud: a few
# pixels at annotation distances (1-2 m, a 1000-pixel view spans about 1-3 mm per pixel).
POINT_PICK_TOLERANCE = 0.008


def _unit_ray(origin: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(d))
    if not np.isfinite(norm) or norm == 0.0:
        raise ValueError(f"ray direction must be a non-zero vector, got {d}")
    return o, d / norm


def ray_mesh_hit(mesh: trimesh.Trimesh, origin: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
    """First intersection of a ray with a mesh.

    Args:
        mesh: triangle mesh, metres.
        origin: (3,) ray origin.
        direction: (3,) ray direction (any length).

    Returns:
        (3,) the hit nearest to the origin, or None when the ray misses.
    """
    o, d = _unit_ray(origin, direction)
    locations, _, _ = mesh.ray.intersects_location(o[None], d[None], multiple_hits=True)
    if len(locations) == 0:
        return None
    t = (locations - o) @ d
    ahead = t >= 0.0
    if not ahead.any():
        return None
    return locations[ahead][np.argmin(t[ahead])]


def nearest_to_ray(
    points: np.ndarray, origin: np.ndarray, direction: np.ndarray, tolerance: float, front: bool = True
) -> int | None:
    """Index of the point a ray picks among points within ``tolerance`` of it (ahead of the origin).

    Args:
        points: (P, 3) float, metres.
        origin: (3,) ray origin.
        direction: (3,) ray direction (any length).
        tolerance: largest distance from the ray, metres.
        front: pick the candidate nearest the origin (a surface seen from the camera); otherwise the
            candidate nearest the ray (markers such as joints).

    Returns:
        The index into ``points``, or None when no point is within the tolerance.
    """
    o, d = _unit_ray(origin, direction)
    rel = np.asarray(points, dtype=np.float64).reshape(-1, 3) - o
    t = rel @ d
    off = np.linalg.norm(rel - t[:, None] * d, axis=1)
    candidates = np.flatnonzero((t >= 0.0) & (off <= tolerance))
    if len(candidates) == 0:
        return None
    key = t if front else off
    return int(candidates[np.argmin(key[candidates])])


def pick(
    scan: Scan, origin: np.ndarray, direction: np.ndarray, tolerance: float = POINT_PICK_TOLERANCE
) -> np.ndarray | None:
    """The point of ``scan`` a clicked ray picks.

    Args:
        scan: the scan, metres.
        origin: (3,) ray origin, metres, in the scan's frame.
        direction: (3,) ray direction.
        tolerance: for point clouds, the largest distance from the ray (metres).

    Returns:
        (3,) the picked point (on the surface of a mesh, a point of a cloud), or None on a miss.
    """
    if scan.is_mesh:
        return ray_mesh_hit(scan.mesh, origin, direction)
    index = nearest_to_ray(scan.vertices, origin, direction, tolerance)
    return None if index is None else scan.vertices[index].copy()
