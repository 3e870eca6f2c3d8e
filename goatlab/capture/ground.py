"""The floor in a depth frame: a robust plane fit in camera coordinates, for cameras of unknown pitch.

:func:`fit_ground_plane` back-projected points in, :class:`GroundPlane` out. Method:

1. **Planes**: sequential RANSAC on a random subsample (2,000 points): the plane with the most points
   within ``tolerance_m`` is taken, its inliers removed, and so on, up to ``max_planes`` planes that
   each hold at least ``min_fraction`` of the points. Each plane is re-fitted by least squares on its
   inliers and its normal turned toward the camera.
2. **Which plane is the floor**: the floor is a large plane with (almost) every point above it, so
   planes with more than ``max_below_fraction`` of the points more than 5 cm behind them (a fence
   with the goat behind it, the goat's flank) are no floor. Among the rest the one with the largest
   ``support x (1 + cos a)^2`` wins, ``a`` the angle between its normal and the image's up (-y). An
   upright camera pitched down by ``p`` sees the floor's normal at ``a = p`` (0 looking level, 90
   degrees looking straight down), and a wall facing it at ``p + 90``: the weight prefers, for a
   level camera, the floor to the wall it faces (support alone could choose either), while a
   straight-down camera's floor, the only large plane it sees, still wins by size. No pitch is
   assumed. RANSAC stops early once the points left could not make a plane that scores higher.
3. **Refinement**: least squares on the points (a random 30,000 of them) within ``tolerance_m`` of the
   chosen plane, then once more on those within three times the residual rms (at least 5 mm).

Heights are signed distances along the upward normal: ``height(p) = normal . p + offset``, so the
camera centre stands ``offset`` metres above the floor.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np

from goatlab import tolerances as tol
from goatlab.io.errors import GoatlabInputError

_BELOW_M = 0.05  # a point this far behind a plane lies "below" it
_MIN_REFINE_TOL_M = 0.005  # the second refinement keeps points within max(3 rms, this)
_MIN_POINTS = 100  # fewer points with depth than this: no plane is sought


class NoGroundPlane(GoatlabInputError):
    """No plane in the frame can be the floor; the message says why, in one line."""


@dataclasses.dataclass(frozen=True)
class GroundPlane:
    """The floor, camera frame (OpenCV: x right, y down, z forward; metres).

    Attributes:
        normal: (3,) float, unit, pointing up (to the side of the floor the camera is on).
        offset: the camera centre's height above the floor, metres (``height(0) == offset``).
        inlier_fraction: share of the points with depth that lie on the plane (within the fit's tolerance).
        rms_m: rms distance of those points to the plane, metres.
    """

    normal: np.ndarray
    offset: float
    inlier_fraction: float
    rms_m: float

    @classmethod
    def from_camera_pose(cls, camera_to_world: np.ndarray) -> GroundPlane:
        """A calibrated rig's floor (world z = 0, +Z up) in the frame of a camera whose pose is
        ``camera_to_world`` (4, 4) float, metres: ``height(x_cam)`` is the point's world z."""
        pose = np.asarray(camera_to_world, float)
        return cls(pose[2, :3].copy(), float(pose[2, 3]), 1.0, 0.0)

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed heights above the floor.

        Args:
            points: (..., 3) float, camera frame, metres (NaN allowed).

        Returns:
            (...) float, metres; negative below the floor, NaN where a point is NaN.
        """
        return np.asarray(points) @ self.normal + self.offset

    @property
    def tilt_deg(self) -> float:
        """Angle between the normal and the image's up (-y), degrees: the camera's pitch below level
        for an upright camera (0 looking level, 90 looking straight down)."""
        return float(np.degrees(np.arccos(np.clip(-self.normal[1], -1.0, 1.0))))

    def camera_to_floor(self) -> np.ndarray:
        """(4, 4) float rigid transform from camera coordinates to a floor frame, metres.

        The floor frame has +Z up (the normal), z = 0 on the floor, its origin below the camera centre
        and +X along the optical axis projected onto the floor (for a camera looking straight down, along
        the image's up, -y).
        """
        up = self.normal
        forward = np.array([0.0, 0.0, 1.0]) - up[2] * up
        if np.linalg.norm(forward) < tol.UNIT:
            forward = np.array([0.0, -1.0, 0.0]) - up[1] * up
        x = forward / np.linalg.norm(forward)
        y = np.cross(up, x)
        transform = np.eye(4)
        transform[:3, :3] = np.stack([x, y, up])
        transform[2, 3] = self.offset
        return transform


@dataclasses.dataclass(frozen=True)
class _Plane:
    normal: np.ndarray
    offset: float
    support: float  # fraction of the sample within tolerance
    below: float  # fraction of the sample more than _BELOW_M behind it


def fit_ground_plane(
    points: np.ndarray,
    *,
    tolerance_m: float = 0.02,
    min_fraction: float = 0.03,
    max_below_fraction: float = 0.25,
    max_planes: int = 6,
    samples: int = 2000,
    refine_samples: int = 30000,
    iterations: int = 150,
    seed: int = 0,
) -> GroundPlane:
    """Find the floor among the points of a depth frame (see the module docstring for the method).

    Args:
        points: (N, 3) or (H, W, 3) float, camera frame, metres; rows with NaN (no depth) are ignored.
        tolerance_m: a point within this distance of a plane lies on it.
        min_fraction: a plane must hold this share of the points.
        max_below_fraction: a floor has at most this share of the points more than 5 cm below it.
        max_planes: how many planes RANSAC extracts before choosing.
        samples: size of the random subsample (drawn with replacement) RANSAC works on.
        refine_samples: size of the random subsample the least-squares refinement works on.
        iterations: RANSAC hypotheses per plane.
        seed: seed of the random subsample and hypotheses (the same input gives the same plane).

    Returns:
        The floor.

    Raises:
        NoGroundPlane: too few points, no plane large enough, or every large plane has points below it.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    valid = np.flatnonzero(np.isfinite(pts).all(axis=1))
    if len(valid) < _MIN_POINTS:
        raise NoGroundPlane(f"no ground plane: only {len(valid)} points have depth")
    rng = np.random.default_rng(seed)
    sample = pts[valid[rng.integers(0, len(valid), size=samples)]].astype(np.float32)
    planes, best, best_score = 0, None, 0.0
    for plane, left in _ransac_planes(sample, rng, tolerance_m, min_fraction, max_planes, iterations):
        planes += 1
        score = plane.support * (1.0 - plane.normal[1]) ** 2
        if plane.below <= max_below_fraction and score > best_score:
            best, best_score = plane, score
        if 4.0 * left <= best_score:  # no plane among the points left can score higher
            break
    if planes == 0:
        raise NoGroundPlane(
            f"no ground plane: no plane holds {min_fraction:.0%} of the {len(valid)} points with depth"
        )
    if best is None:
        raise NoGroundPlane(
            f"no ground plane: each of the {planes} planes found has over {max_below_fraction:.0%} "
            "of the points below it (walls or objects, no floor)"
        )
    if len(valid) > refine_samples:
        valid = valid[rng.integers(0, len(valid), size=refine_samples)]
    return _refine(pts[valid], best.normal, best.offset, tolerance_m)


def _ransac_planes(
    sample: np.ndarray, rng: np.random.Generator, within_m: float, min_fraction: float, max_planes: int, iterations: int
) -> Iterator[tuple[_Plane, float]]:
    """Sequential RANSAC on ``sample`` (M, 3): up to ``max_planes`` planes, each holding ``min_fraction``
    of it, largest first; yields each with the fraction of the sample not yet on any plane."""
    remaining = sample
    min_inliers = max(3, int(np.ceil(min_fraction * len(sample))))
    for _ in range(max_planes):
        if len(remaining) < min_inliers:
            return
        picks = remaining[rng.integers(0, len(remaining), size=(iterations, 3))]
        normals = np.cross(picks[:, 1] - picks[:, 0], picks[:, 2] - picks[:, 0])
        norms = np.linalg.norm(normals, axis=1)
        ok = norms > tol.ZERO
        normals = normals[ok] / norms[ok, None]
        offsets = -np.einsum("ij,ij->i", normals, picks[ok, 0])
        counts = (np.abs(remaining @ normals.T + offsets) < within_m).sum(axis=0)
        if len(counts) == 0 or counts.max() < min_inliers:
            return
        k = int(counts.argmax())
        on_plane = np.abs(remaining @ normals[k] + offsets[k]) < within_m
        normal, offset = _least_squares_plane(remaining[on_plane])
        heights = sample @ normal + offset
        remaining = remaining[~on_plane]
        support, below = float(np.mean(np.abs(heights) < within_m)), float(np.mean(heights < -_BELOW_M))
        yield _Plane(normal, offset, support, below), len(remaining) / len(sample)


def _least_squares_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Total least squares plane through (M, 3) points: (unit normal facing the origin, offset >= 0)."""
    centre = points.mean(axis=0)
    centred = points - centre
    normal = np.linalg.eigh(centred.T @ centred)[1][:, 0]
    offset = -float(normal @ centre)
    if offset < 0:
        normal, offset = -normal, -offset
    return normal, offset


def _refine(pts: np.ndarray, normal: np.ndarray, offset: float, within_m: float) -> GroundPlane:
    """Least squares on all points within ``within_m`` of the plane, then within 3 rms of the new fit."""
    on_plane = np.abs(pts @ normal + offset) < within_m
    normal, offset = _least_squares_plane(pts[on_plane])
    distance = np.abs(pts @ normal + offset)
    rms = float(np.sqrt(np.mean(distance[on_plane] ** 2)))
    on_plane = distance < max(3.0 * rms, _MIN_REFINE_TOL_M)
    normal, offset = _least_squares_plane(pts[on_plane])
    distance = np.abs(pts[on_plane] @ normal + offset)
    return GroundPlane(normal, offset, float(on_plane.mean()), float(np.sqrt(np.mean(distance**2))))
