"""Chest girth two ways: the tape's (a planar section's convex hull) and the paper's (a fitted ellipse).

The girth plane is square to the body axis. In-plane coordinates are ``(lateral, up)``: ``up`` is world
+Z projected onto the plane, ``lateral = up x normal`` with the normal turned toward the head (+X),
so ``lateral`` points to the goat's left (+Y). All lengths are metres.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import shapely
import trimesh
from shapely.geometry import Point, Polygon

from goatlab import tolerances as tol
from goatlab.io.errors import GoatlabInputError

_WORLD_UP = np.array([0.0, 0.0, 1.0])
_HEAD = np.array([1.0, 0.0, 0.0])


def _mm(point: np.ndarray) -> str:
    return "(" + ", ".join(f"{1000 * v:.0f}" for v in point) + ") mm"


@dataclasses.dataclass(frozen=True)
class PlaneFrame:
    """An orthonormal frame on a plane square to the body axis.

    Attributes:
        origin: (3,) float, metres; in-plane coordinates are measured from here.
        lateral: (3,) unit vector toward the goat's left (+Y).
        up: (3,) unit vector, world +Z projected onto the plane.
        normal: (3,) unit plane normal, turned toward the head (+X).
    """

    origin: np.ndarray
    lateral: np.ndarray
    up: np.ndarray
    normal: np.ndarray

    def to_2d(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) points (metres) -> (N, 2) in-plane ``(lateral, up)`` coordinates of their projections."""
        d = np.asarray(points, dtype=np.float64) - self.origin
        return np.stack([d @ self.lateral, d @ self.up], axis=-1)

    def to_3d(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) in-plane coordinates -> (N, 3) points on the plane, metres."""
        uv = np.asarray(uv, dtype=np.float64)
        return self.origin + uv[..., :1] * self.lateral + uv[..., 1:] * self.up


def plane_frame(origin: np.ndarray, normal: np.ndarray) -> PlaneFrame:
    """The :class:`PlaneFrame` of the plane through ``origin`` (3,) with ``normal`` (3,), any sign or length."""
    normal = np.asarray(normal, dtype=np.float64)
    normal = normal / np.linalg.norm(normal)
    if normal @ _HEAD < 0:
        normal = -normal
    up = _WORLD_UP - (_WORLD_UP @ normal) * normal
    if np.linalg.norm(up) < tol.UNIT:
        raise GoatlabInputError("the girth plane is horizontal; it must be square to the (horizontal) body axis")
    up /= np.linalg.norm(up)
    return PlaneFrame(np.asarray(origin, dtype=np.float64), np.cross(up, normal), up, normal)


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane through (N, 3) points: returns ``(centroid (3,), unit normal (3,))``."""
    points = np.asarray(points, dtype=np.float64)
    centroid = points.mean(axis=0)
    return centroid, np.linalg.svd(points - centroid)[2][-1]


def _section_loops(mesh: trimesh.Trimesh, frame: PlaneFrame) -> list[np.ndarray]:
    """Closed loops of the mesh's cross-section with the frame's plane, each (M, 2) in-plane, unrepeated ends."""
    path = mesh.section(plane_origin=frame.origin, plane_normal=frame.normal)
    if path is None:
        raise GoatlabInputError(f"the girth plane through {_mm(frame.origin)} misses the mesh")
    loops = [frame.to_2d(d[:-1]) for d in path.discrete if len(d) >= 4 and np.allclose(d[0], d[-1])]
    if not loops:
        raise GoatlabInputError(
            f"the mesh's cross-section at the girth plane through {_mm(frame.origin)} has no closed loop "
            "(the surface has holes there)"
        )
    return loops


def loop_region(loop: np.ndarray) -> shapely.Geometry:
    """The region a closed (M, 2) loop bounds, as a valid shapely geometry (self-crossings resolved)."""
    region = Polygon(loop)
    return region if region.is_valid else shapely.make_valid(region)


def chest_loop(mesh: trimesh.Trimesh, frame: PlaneFrame, inside: np.ndarray | None = None) -> np.ndarray:
    """The cross-section loop around the chest: the outermost closed loop enclosing ``inside``.

    Loops of legs (or udder, head) cut by the same plane do not enclose the body-axis point and are
    skipped; of nested loops (an inner wall) the outermost is taken.

    Args:
        mesh: the goat surface, metres.
        frame: the girth plane.
        inside: (3,) float, metres, a point of the body axis on (or projected onto) the plane;
            defaults to ``frame.origin``.

    Returns:
        (M, 2) float, in-plane ``(lateral, up)`` coordinates of the loop, metres, first point not repeated.
    """
    point = Point(*frame.to_2d(frame.origin if inside is None else inside))
    enclosing = []
    for loop in _section_loops(mesh, frame):
        region = loop_region(loop)
        if region.contains(point):
            enclosing.append((region.area, loop))
    if not enclosing:
        raise GoatlabInputError(
            "no closed cross-section loop at the girth plane encloses the body-axis point "
            f"{_mm(frame.to_3d(point.coords[0]))} (the surface has holes there, or the plane is misplaced)"
        )
    return max(enclosing, key=lambda item: item[0])[1]


def girth_section(
    mesh: trimesh.Trimesh, origin: np.ndarray, normal: np.ndarray, inside: np.ndarray | None = None
) -> np.ndarray:
    """The chest's cross-section with the plane through ``origin`` with ``normal`` (see :func:`chest_loop`).

    Args:
        mesh: the goat surface, metres.
        origin: (3,) float, a point of the plane, metres.
        normal: (3,) float, the plane normal (the body axis).
        inside: (3,) float, the point the loop must enclose; defaults to ``origin``.

    Returns:
        (M, 3) float, the loop's points in order, metres, first point not repeated.
    """
    frame = plane_frame(origin, normal)
    return frame.to_3d(chest_loop(mesh, frame, inside))


def hull_perimeter(loop: np.ndarray) -> float:
    """Perimeter of the 2D convex hull of (M, 2) points: a snug tape spanning the hollows. Metres."""
    return float(shapely.MultiPoint(np.asarray(loop, dtype=np.float64)).convex_hull.length)


def tape_girth(
    mesh: trimesh.Trimesh, origin: np.ndarray, normal: np.ndarray, inside: np.ndarray | None = None
) -> float:
    """Chest girth as a tape takes it: convex-hull perimeter of :func:`girth_section`. Metres."""
    frame = plane_frame(origin, normal)
    return hull_perimeter(chest_loop(mesh, frame, inside))


def ellipse_perimeter(a: float, b: float) -> float:
    """Perimeter of an ellipse with semi-axes ``a`` and ``b``, by Ramanujan's second approximation.

    ``pi (a + b) (1 + 3h / (10 + sqrt(4 - 3h)))`` with ``h = ((a - b) / (a + b))^2``; exact for a circle,
    relative error below 1e-6 up to an axis ratio of 5 (1e-5 at 10).
    """
    if a + b == 0:
        return 0.0
    h = ((a - b) / (a + b)) ** 2
    return float(np.pi * (a + b) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h))))


def fit_ellipse(points: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """Least-squares ellipse through (K, 2) points, K >= 5 (Fitzgibbon's direct fit, cv2.fitEllipseDirect).

    Returns:
        ``(center (2,), a, b, angle_degrees)``: semi-axes ``a``, ``b`` in the points' unit.
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 5:
        raise GoatlabInputError(f"an ellipse needs at least 5 girth keypoints, got {len(points)}")
    # float32 inside OpenCV: centre and normalise the points first to keep full precision.
    mean = points.mean(axis=0)
    scale = float(np.sqrt(((points - mean) ** 2).sum(axis=1).mean())) or 1.0
    (cx, cy), (width, height), angle = cv2.fitEllipseDirect(((points - mean) / scale).astype(np.float32))
    return mean + scale * np.array([cx, cy]), scale * width / 2, scale * height / 2, float(angle)


def ellipse_girth(ring: np.ndarray) -> float:
    """Chest girth the paper's way: project the (K, 3) girth ring (metres) onto its best-fit plane, fit an
    ellipse, and return its Ramanujan perimeter, metres."""
    centroid, normal = fit_plane(ring)
    _, a, b, _ = fit_ellipse(plane_frame(centroid, normal).to_2d(ring))
    return ellipse_perimeter(a, b)
