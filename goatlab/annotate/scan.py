"""A scan opened for annotation: a triangle mesh or a point cloud, in metres, with its colours.

:func:`goatlab.io.meshes.load_points` reads and checks the geometry (units, clear errors); this
module adds what annotation needs besides: the faces and vertex colours of the file, the unit of its
numbers (landmark files are written in it, so their coordinates match the scan's in any other
tool), and closest points on the scan.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import warnings
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from goatlab import tolerances as tol
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import LandmarkSet
from goatlab.io.meshes import UNITS_TO_METRES, UnitsWarning, guess_units, load_points

# An imported landmark farther than this from the scan (metres) means the file belongs to another
# scan or has other units: the import is refused.
IMPORT_TOLERANCE = 0.02


@dataclasses.dataclass(eq=False)
class Scan:
    """A scan in metres (model frame conventions do not apply: scans keep their own frame).

    Attributes:
        path: the scan file.
        vertices: (N, 3) float, metres.
        faces: (F, 3) int, or None for a point cloud.
        colors: (N, 3) uint8 RGB per vertex, or None when the file has none.
        units: ``"m"`` or ``"mm"``, the unit of the numbers in the file.
    """

    path: Path
    vertices: np.ndarray
    faces: np.ndarray | None
    colors: np.ndarray | None
    units: str

    @property
    def is_mesh(self) -> bool:
        """True for a triangle mesh, False for a point cloud."""
        return self.faces is not None

    @functools.cached_property
    def mesh(self) -> trimesh.Trimesh:
        """The triangle mesh (trimesh caches its ray intersector on it); only for meshes."""
        if self.faces is None:
            raise ValueError(f"{self.path}: a point cloud has no triangle mesh")
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    @functools.cached_property
    def _tree(self) -> cKDTree:
        return cKDTree(self.vertices)

    def closest_points(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest points on the scan (the surface of a mesh, the points of a cloud).

        Args:
            points: (P, 3) float, metres.

        Returns:
            (P, 3) closest points and (P,) distances, metres.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if self.faces is not None:
            closest, distance, _ = trimesh.proximity.closest_point(self.mesh, points)
            return closest, distance
        distance, index = self._tree.query(points)
        return self.vertices[index], distance

    def normals_at(self, points: np.ndarray, radius: float = 0.01, neighbours: int = 16) -> np.ndarray:
        """Outward unit normals of the scan at points on (or near) it, smoothed over ``radius`` metres.

        A mesh gives the mean of its vertex normals within ``radius`` (scans from fusion are wound
        outward; the mean evens out coat relief and noise); a point cloud the direction of least
        spread of its ``neighbours`` nearest points, turned away from the cloud's centre (an
        approximation: right on the trunk, unsure between the legs).

        Args:
            points: (P, 3) float, metres.

        Returns:
            (P, 3) unit normals.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if self.faces is not None:
            vertex_normals = self.mesh.vertex_normals
            near = self._tree.query_ball_point(points, radius)
            _, closest = self._tree.query(points)
            sums = np.stack([vertex_normals[idx or [c]].sum(axis=0) for idx, c in zip(near, closest)])
            return sums / np.maximum(np.linalg.norm(sums, axis=1, keepdims=True), tol.ZERO)
        _, index = self._tree.query(points, k=min(neighbours, len(self.vertices)))
        local = self.vertices[index] - self.vertices[index].mean(axis=1, keepdims=True)
        normals = np.linalg.svd(local, full_matrices=False)[2][:, -1]
        outward = np.sign(np.einsum("pc,pc->p", normals, points - self.vertices.mean(axis=0)))
        return normals * np.where(outward == 0, 1.0, outward)[:, None]


def _vertex_colors(loaded: object, n: int) -> np.ndarray | None:
    """(n, 3) uint8 per-vertex RGB of a trimesh object, or None when it has no per-vertex colours."""
    if isinstance(loaded, trimesh.PointCloud):
        colors = loaded.colors
    elif isinstance(loaded, trimesh.Trimesh) and loaded.visual.kind == "vertex":
        colors = loaded.visual.vertex_colors
    else:
        return None
    colors = np.asarray(colors)
    if colors.shape[:1] != (n,) or colors.ndim != 2 or colors.shape[1] < 3:
        return None
    return np.ascontiguousarray(colors[:, :3], dtype=np.uint8)


def load_scan(path: str | os.PathLike, units: str | None = None) -> Scan:
    """Open a scan for annotation.

    Args:
        path: a mesh or point-cloud file (``goatlab.io.meshes.POINT_SUFFIXES``).
        units: ``"m"``, ``"mm"``, or None to guess from the bounding box.

    Returns:
        The :class:`Scan` (metres), with faces when the file has any and colours when it has them.

    Raises:
        GoatlabInputError: not a scan file (missing, another format, unreadable, empty, NaN).
    """
    p = Path(path)
    if units is not None:
        points, file_units = load_points(p, units), units  # warns when the size suggests the other unit
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UnitsWarning)
            raw = load_points(p, "m")  # the file's own numbers, checked (empty, NaN, unreadable)
        file_units = guess_units(raw)
        points = raw * UNITS_TO_METRES[file_units]
    if len(points) < 3:
        raise GoatlabInputError(f"{p}: the scan has only {len(points)} points")
    faces = colors = None
    if p.suffix.lower() != ".pcd":  # open3d's point-cloud format: no faces, no colours read
        loaded = trimesh.load(p, process=False)  # readable: load_points read it
        if isinstance(loaded, trimesh.Scene):
            loaded = loaded.to_mesh()
        if len(getattr(loaded, "faces", ())):
            faces = np.asarray(loaded.faces, dtype=np.int64)
        colors = _vertex_colors(loaded, len(points))
    return Scan(p, points, faces, colors, file_units)


def check_scan_name(scan: Scan, named: str, source: str | os.PathLike) -> None:
    """Refuse a landmark file written for another scan file (``named``; "" names none).

    Raises:
        GoatlabInputError: naming ``source`` and both scan names.
    """
    if named and named != scan.path.name:
        raise GoatlabInputError(
            f"{source}: written for the scan {named!r}, not {scan.path.name!r}; refusing to use it "
            "(nothing was changed)"
        )


def check_on_scan(scan: Scan, landmarks: LandmarkSet, source: str | os.PathLike,
                  tolerance: float = IMPORT_TOLERANCE) -> None:  # fmt: skip
    """Refuse landmarks (any units) that do not lie on ``scan``: another scan's, or in other units.

    Raises:
        GoatlabInputError: naming ``source``, a landmark written for another scan file, or the
            landmarks farther than ``tolerance`` (metres) from the scan, with their distances.
    """
    check_scan_name(scan, landmarks.scan, source)
    placed = landmarks.in_units("m").placed_positions()
    if not placed:
        return
    _, distance = scan.closest_points(np.stack(list(placed.values())))
    far = [f"{n} ({d * 1e3:.0f} mm)" for n, d in zip(placed, distance) if d > tolerance]
    if far:
        raise GoatlabInputError(
            f"{source}: {len(far)} landmarks lie off the scan {scan.path.name}: {', '.join(far[:4])}"
            f"{' ...' if len(far) > 4 else ''}; is it another scan's, or in other units?"
        )
