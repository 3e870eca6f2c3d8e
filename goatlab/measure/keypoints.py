"""Measurement keypoints of any goat surface, from the 32 annotation landmarks.

For the model's own topology the keypoints come straight from the model (``keypoint_faces`` /
``keypoint_bary``); for any other mesh (a scan, another template) :func:`keypoints_from_landmarks`
derives the same keypoints (``goatlab.model.skeleton.MEASUREMENT_KEYPOINT_NAMES``) from the landmarks
and the surface. The mesh is in the standing rest pose, canonical frame: metres, +Z up, +X toward the
head, +Y to the goat's left.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
import shapely
import trimesh
from numpy.typing import ArrayLike
from shapely.geometry import LinearRing, LineString

from goatlab import tolerances as tol
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.girth import PlaneFrame, chest_loop, loop_region, plane_frame
from goatlab.model.skeleton import NUM_GIRTH_KEYPOINTS

# Landmarks keypoints_from_landmarks needs.
REQUIRED_LANDMARKS: tuple[str, ...] = (
    "shoulder_point_l", "shoulder_point_r", "pin_l", "pin_r", "hip_l", "hip_r",
    "withers", "sacrum", "elbow_l", "elbow_r",
)  # fmt: skip
# Landmarks taken over as keypoints of the same name, snapped onto the surface.
SNAPPED_LANDMARKS: tuple[str, ...] = ("shoulder_point_l", "shoulder_point_r", "pin_l", "pin_r", "hip_l", "hip_r")

DEFAULT_TOP_RADIUS = 0.05  # metres: horizontal search radius for the top of the withers / sacrum
DEFAULT_GIRTH_OFFSET = 0.03  # metres: girth plane behind the elbows ("just behind the shoulder blades")

_TOP_SEARCH_RINGS = 10  # rays on 10 rings (331 rays): 5 mm apart for the default radius


def require_points(points: Mapping[str, ArrayLike], names: Iterable[str], kind: str) -> dict[str, np.ndarray]:
    """Pick ``names`` from ``points`` as (3,) float arrays; a missing or non-finite one is an error.

    Args:
        points: name -> (3,) position, metres; NaN positions count as missing.
        names: the names needed.
        kind: what the points are, for the message ("landmarks", "keypoints").

    Raises:
        GoatlabInputError: naming every missing point.
    """
    out, missing = {}, []
    for name in names:
        p = np.asarray(points[name], dtype=np.float64) if name in points else None
        if p is None or p.shape != (3,) or not np.isfinite(p).all():
            missing.append(name)
        else:
            out[name] = p
    if missing:
        raise GoatlabInputError(f"missing {kind} (needed for the measurements): {', '.join(missing)}")
    return out


def body_axis(points: Mapping[str, np.ndarray]) -> np.ndarray:
    """(3,) horizontal unit vector from the mid-pins toward the mid-shoulder-points (caudal -> cranial)."""
    axis = (points["shoulder_point_l"] + points["shoulder_point_r"] - points["pin_l"] - points["pin_r"]) / 2
    axis[2] = 0.0
    norm = np.linalg.norm(axis)
    if norm < tol.UNIT:
        raise GoatlabInputError("the shoulder points and pins are stacked vertically: no body axis")
    return axis / norm


def highest_point_near(mesh: trimesh.Trimesh, center: np.ndarray, radius: float) -> np.ndarray:
    """The highest surface point within a horizontal distance ``radius`` of ``center``.

    Vertical rays on concentric rings inside the disc find the top surface at any tessellation; mesh
    vertices inside the vertical cylinder add the peaks between rays.

    Args:
        mesh: the surface, metres.
        center: (3,) float, metres (its z is ignored).
        radius: metres.

    Returns:
        (3,) float, the surface point, metres.
    """
    rings = [np.zeros((1, 2))]
    for k in range(1, _TOP_SEARCH_RINGS + 1):
        angles = np.linspace(0, 2 * np.pi, 6 * k, endpoint=False)
        rings.append(radius * k / _TOP_SEARCH_RINGS * np.stack([np.cos(angles), np.sin(angles)], axis=1))
    xy = center[:2] + np.concatenate(rings)
    above = mesh.bounds[1, 2] + 1.0
    origins = np.column_stack([xy, np.full(len(xy), above)])
    hits, _, _ = mesh.ray.intersects_location(origins, np.tile([0.0, 0.0, -1.0], (len(xy), 1)), multiple_hits=False)
    near = mesh.vertices[np.linalg.norm(mesh.vertices[:, :2] - center[:2], axis=1) <= radius]
    candidates = np.concatenate([np.reshape(hits, (-1, 3)), near])
    if len(candidates) == 0:
        raise GoatlabInputError(
            f"no surface within {1000 * radius:.0f} mm (horizontally) of the point at "
            f"({1000 * center[0]:.0f}, {1000 * center[1]:.0f}) mm"
        )
    return candidates[np.argmax(candidates[:, 2])]


def girth_ring(loop: np.ndarray, frame: PlaneFrame, count: int = NUM_GIRTH_KEYPOINTS) -> np.ndarray:
    """Points where rays from the loop's centroid meet the loop, from straight up turning toward +Y.

    Ray ``k`` leaves at ``360 k / count`` degrees from ``frame.up`` toward ``frame.lateral``; where a
    ray crosses the loop more than once (a concave section) the farthest crossing is taken.

    Args:
        loop: (M, 2) float, the chest loop in the frame's in-plane coordinates, metres.
        frame: the girth plane.
        count: number of rays.

    Returns:
        (count, 3) float, points on the loop, metres.
    """
    centroid = np.asarray(loop_region(loop).centroid.coords[0])
    boundary = LinearRing(loop)
    reach = 2 * float(np.ptp(loop, axis=0).max())
    out = np.empty((count, 2))
    for k in range(count):
        angle = 2 * np.pi * k / count
        direction = np.array([np.sin(angle), np.cos(angle)])
        crossings = shapely.get_coordinates(boundary.intersection(LineString([centroid, centroid + reach * direction])))
        if len(crossings) == 0:
            raise GoatlabInputError(f"girth ray {k} from the chest section's centroid meets no surface")
        out[k] = crossings[np.argmax(np.linalg.norm(crossings - centroid, axis=1))]
    return frame.to_3d(out)


def keypoints_from_landmarks(
    mesh: trimesh.Trimesh,
    landmarks: Mapping[str, ArrayLike],
    top_radius: float = DEFAULT_TOP_RADIUS,
    girth_offset: float = DEFAULT_GIRTH_OFFSET,
) -> dict[str, np.ndarray]:
    """The measurement keypoints of a mesh in the standing rest pose, from its landmarks.

    - shoulder points, pins, hips: the landmarks snapped onto the surface;
    - ``withers_top`` / ``sacrum_top``: the highest surface point within ``top_radius`` (horizontally) of
      the withers / sacrum landmark;
    - the girth plane: normal the horizontal body axis (:func:`body_axis`), through the midpoint of the
      elbows moved ``girth_offset`` caudally; its chest loop is the one enclosing the body axis (the
      line through the mid-pins and mid-shoulder-points);
    - ``chest_l`` / ``chest_r``: the chest loop's extreme points toward +Y / -Y;
    - ``girth_00`` .. ``girth_11``: :func:`girth_ring` on the chest loop.

    Args:
        mesh: the goat surface, metres, canonical frame.
        landmarks: name -> (3,) position, metres (NaN for not placed); needs :data:`REQUIRED_LANDMARKS`.
        top_radius: metres.
        girth_offset: metres.

    Returns:
        Name -> (3,) float position, metres, for every name of ``MEASUREMENT_KEYPOINT_NAMES``.

    Raises:
        GoatlabInputError: a required landmark is missing, or the girth plane finds no chest loop.
    """
    lm = require_points(landmarks, REQUIRED_LANDMARKS, "landmarks")
    snapped, _, _ = mesh.nearest.on_surface(np.stack([lm[n] for n in SNAPPED_LANDMARKS]))
    keypoints = dict(zip(SNAPPED_LANDMARKS, snapped))
    keypoints["withers_top"] = highest_point_near(mesh, lm["withers"], top_radius)
    keypoints["sacrum_top"] = highest_point_near(mesh, lm["sacrum"], top_radius)

    axis = body_axis(lm)
    frame = plane_frame((lm["elbow_l"] + lm["elbow_r"]) / 2 - girth_offset * axis, axis)
    mid_pin = (lm["pin_l"] + lm["pin_r"]) / 2
    mid_shoulder = (lm["shoulder_point_l"] + lm["shoulder_point_r"]) / 2
    along = mid_shoulder - mid_pin
    on_axis = mid_pin + along * (((frame.origin - mid_pin) @ frame.normal) / (along @ frame.normal))
    loop = chest_loop(mesh, frame, inside=on_axis)

    keypoints["chest_l"], keypoints["chest_r"] = frame.to_3d(loop[[np.argmax(loop[:, 0]), np.argmin(loop[:, 0])]])
    for i, point in enumerate(girth_ring(loop, frame)):
        keypoints[f"girth_{i:02d}"] = point
    return keypoints
