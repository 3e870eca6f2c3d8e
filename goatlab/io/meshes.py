"""Scans and meshes: loading with unit detection, checks, and atomic saving.

Everything returned is in metres (the model frame's unit). A scan may
arrive in metres or millimetres: an explicit ``units`` wins, otherwise the unit is guessed from the
bounding box (an adult doe is about 1.0-1.3 m nose to tail and 0.7-0.8 m tall, so a diagonal of
about 1.5-2 in metres, 1500-2000 in millimetres). An explicit unit that disagrees with the guess is
obeyed, with a :class:`UnitsWarning`.

Vertex order is always kept (``process=False``): landmarks and model correspondences refer to vertex
and face indices.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from goatlab.io.atomic import atomic_write
from goatlab.io.errors import GoatlabInputError

if TYPE_CHECKING:  # trimesh is imported where a mesh is read or made: a command that reads none starts faster
    import trimesh

UNITS_TO_METRES: dict[str, float] = {"m": 1.0, "mm": 1e-3}

# A bounding-box diagonal above this (in the file's numbers) means millimetres: a goat in metres is
# about 2 across, a goat in millimetres about 2000; 20 leaves an order of magnitude either side.
MM_DIAGONAL_THRESHOLD = 20.0

MESH_SUFFIXES = (".ply", ".obj", ".off", ".stl", ".glb")
POINT_SUFFIXES = (*MESH_SUFFIXES, ".pcd")
SAVE_SUFFIXES = (".ply", ".obj")

# Decimal places in written OBJ files: 1e-12 m, far below any scanner's resolution.
_OBJ_DIGITS = 12


# A goat's body (rest mesh or scan), nose to tail, metres: a kid to a big buck, with margin.
GOAT_EXTENT_M = (0.4, 2.0)


class UnitsWarning(UserWarning):
    """An explicit unit disagrees with the unit guessed from the data's size."""


def guess_units(points: np.ndarray) -> str:
    """Guess the unit of a goat-sized point set from its bounding box.

    Args:
        points: (N, 3) float, in the file's unit.

    Returns:
        ``"mm"`` if the bounding-box diagonal exceeds :data:`MM_DIAGONAL_THRESHOLD`, else ``"m"``.
    """
    return "mm" if _diagonal(points) > MM_DIAGONAL_THRESHOLD else "m"


def _diagonal(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.ptp(points, axis=0))) if len(points) else 0.0


def _resolve_units(points: np.ndarray, units: str | None, source: Path) -> str:
    """The unit to read ``points`` in: ``units`` if given (warning when the guess differs), else the guess."""
    guess = guess_units(points)
    if units is None:
        return guess
    if units != guess:
        warnings.warn(
            f"{source}: units given as {units!r}, but the bounding-box diagonal of {_diagonal(points):.4g} "
            f"looks like {guess!r}; reading it as {units!r}",
            UnitsWarning,
            stacklevel=4,  # the caller of load_mesh / load_points
        )
    return units


def check_goat_sized(points: np.ndarray, source: str | os.PathLike, units: str | None) -> None:
    """Refuse a goat mesh or scan whose size in metres is no goat's (a file in other units).

    Args:
        points: (N, 3) float, metres, as read.
        source: the file, for the message.
        units: the unit the file was read in (None: guessed).

    Raises:
        GoatlabInputError: the largest extent is outside :data:`GOAT_EXTENT_M`.
    """
    extent = float(np.ptp(np.asarray(points), axis=0).max()) if len(points) else 0.0
    lo, hi = GOAT_EXTENT_M
    if not lo <= extent <= hi:
        how = f"read in {units}" if units else "read in the guessed unit"
        raise GoatlabInputError(f"{source}: {extent:.4g} m long ({how}), but a goat is {lo}-{hi} m long: "
                                "wrong units? (give --units m or mm)")  # fmt: skip


def _check_readable(path: str | os.PathLike, units: str | None, suffixes: tuple[str, ...], kind: str) -> Path:
    p = Path(path)
    if units is not None and units not in UNITS_TO_METRES:
        raise GoatlabInputError(f"{p}: unknown units {units!r} (expected 'm' or 'mm')")
    if not p.exists():
        raise GoatlabInputError(f"{p}: {kind} file not found")
    if not p.is_file():
        raise GoatlabInputError(f"{p}: not a file")
    if p.suffix.lower() not in suffixes:
        raise GoatlabInputError(f"{p}: unsupported {kind} format {p.suffix!r} (expected one of {', '.join(suffixes)})")
    return p


def _trimesh_load(p: Path) -> trimesh.Trimesh | trimesh.PointCloud:
    """Read ``p`` unprocessed; a scene (.glb, or an empty file) becomes its meshes concatenated."""
    import trimesh

    try:
        loaded = trimesh.load(p, process=False)
    except Exception as e:  # trimesh's loaders raise anything from ValueError to struct.error
        raise GoatlabInputError(f"{p}: not a readable {p.suffix.lstrip('.')} file ({e})") from None
    return loaded.to_mesh() if isinstance(loaded, trimesh.Scene) else loaded


def _to_metres(points: np.ndarray, units: str | None, p: Path) -> np.ndarray:
    """Check ``points`` ((N, 3), file units) for emptiness and NaN, and scale them to metres."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise GoatlabInputError(f"{p}: the file holds no vertices")
    if not np.isfinite(points).all():
        bad = int((~np.isfinite(points).all(axis=1)).sum())
        raise GoatlabInputError(f"{p}: {bad} vertices have NaN or infinite coordinates")
    return points * UNITS_TO_METRES[_resolve_units(points, units, p)]


def load_mesh(path: str | os.PathLike, units: str | None = None) -> trimesh.Trimesh:
    """Load a triangle mesh (.ply, .obj, .off, .stl, .glb) in metres, vertex order kept.

    A .glb with several meshes is concatenated in file order, node transforms applied.

    Args:
        path: the mesh file.
        units: ``"m"``, ``"mm"``, or None to guess from the bounding box (see :func:`guess_units`).

    Returns:
        A ``trimesh.Trimesh`` with (N, 3) float vertices in metres and (F, 3) int faces, unprocessed.

    Raises:
        GoatlabInputError: missing or unreadable file, no vertices, no faces, a face index outside the
            vertices, NaN/inf coordinates.
    """
    p = _check_readable(path, units, MESH_SUFFIXES, "mesh")
    loaded = _trimesh_load(p)
    vertices = _to_metres(loaded.vertices, units, p)
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(faces) == 0:
        raise GoatlabInputError(f"{p}: the mesh has no faces (a point cloud? read it with load_points)")
    outside = np.flatnonzero(((faces < 0) | (faces >= len(vertices))).any(axis=1))
    if len(outside):
        bad = faces[outside[0]]
        raise GoatlabInputError(f"{p}: faces refer to missing vertices ({len(outside)} faces; face {outside[0]} is "
                                f"{' '.join(map(str, bad))}, and the mesh has vertices 0..{len(vertices) - 1})")  # fmt: skip
    import trimesh

    return trimesh.Trimesh(vertices, faces, process=False)


def load_points(path: str | os.PathLike, units: str | None = None) -> np.ndarray:
    """Load a point cloud (.ply or .pcd point set, or the vertices of any mesh file) in metres.

    ``.pcd`` files are read with open3d, which is optional: without it they are refused with a clear
    message.

    Args:
        path: the point-cloud or mesh file.
        units: ``"m"``, ``"mm"``, or None to guess from the bounding box (see :func:`guess_units`).

    Returns:
        (N, 3) float, metres, in file order.

    Raises:
        GoatlabInputError: missing or unreadable file, no points, NaN/inf coordinates, .pcd without open3d.
    """
    p = _check_readable(path, units, POINT_SUFFIXES, "point cloud")
    if p.suffix.lower() == ".pcd":
        try:
            import open3d
        except ImportError:
            raise GoatlabInputError(f"{p}: reading .pcd files needs open3d, which is not installed; "
                                    "install it or convert the file to .ply") from None  # fmt: skip
        points = np.asarray(open3d.io.read_point_cloud(str(p)).points)
    else:
        points = _trimesh_load(p).vertices
    return _to_metres(points, units, p)


def load_scan(path: str | os.PathLike, units: str | None = None) -> trimesh.Trimesh | np.ndarray:
    """A scan as a triangle mesh when the file has faces, else its points (N, 3), metres.

    Raises:
        GoatlabInputError: as :func:`load_mesh` and :func:`load_points`.
    """
    p = Path(path)
    if p.suffix.lower() in MESH_SUFFIXES:
        try:
            return load_mesh(p, units)
        except GoatlabInputError as e:
            if "no faces" not in str(e):
                raise
    return load_points(p, units)


def save_mesh(
    path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray, keep_previous: bool = True
) -> Path:
    """Write a triangle mesh as binary PLY or OBJ (chosen by the suffix), atomically.

    Vertex and face order are kept, so the file reads back with the same indices.

    Args:
        path: target ``.ply`` or ``.obj`` file.
        vertices: (N, 3) float, metres.
        faces: (F, 3) int, indices into ``vertices``.
        keep_previous: keep a file being replaced as ``<stem>.prev<suffix>`` (see goatlab.io.atomic).

    Returns:
        The target path.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in SAVE_SUFFIXES:
        raise GoatlabInputError(f"{p}: cannot write meshes as {p.suffix!r} (use .ply or .obj)")
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"{p}: vertices must be (N, 3) and faces (F, 3), got {vertices.shape} and {faces.shape}")
    if not np.isfinite(vertices).all():
        raise ValueError(f"{p}: refusing to write vertices with NaN or infinite coordinates")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(f"{p}: faces refer to vertices outside 0..{len(vertices) - 1}")
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    if suffix == ".ply":
        data = mesh.export(file_type="ply", encoding="binary")
    else:
        text = mesh.export(file_type="obj", include_normals=False, include_color=False, include_texture=False,
                           digits=_OBJ_DIGITS)  # fmt: skip
        data = text.encode("utf-8")
    return atomic_write(p, lambda f: f.write(data), keep_previous)
