"""Multi-view depth fusion: calibrated depth images to one cleaned scan in the world frame.

A view is a tuple ``(depth_mm, color, intrinsics, camera_to_world)``:

- ``depth_mm``: (H, W) uint16 depth in millimetres along the camera's z axis, 0 = no reading
  (an RGBD frame folder's ``depth.png``, :mod:`goatlab.capture.frames`);
- ``color``: (H, W, 3) uint8 RGB registered to the depth image, or ``None``;
- ``intrinsics``: the depth image's :class:`goatlab.capture.cameras.Intrinsics` (pixel centres at integer
  coordinates; its :meth:`~goatlab.capture.cameras.Intrinsics.unproject` back-projects the readings);
- ``camera_to_world``: (4, 4) rigid transform from the OpenCV camera frame (x right, y down, z forward)
  to the world frame, metres.

An optional mask per view (non-zero = goat, as video segmentation gives) zeroes the depth outside the
goat before fusion, so fences, floor and people never enter the volume.

:func:`fuse_depth_views` integrates the views into a truncated signed distance field (open3d's
``VoxelBlockGrid``, a sparse hashed volume), extracts the zero level set with marching cubes, and
drops floating noise by keeping only the large connected components (each at least
``min_component_fraction`` of the largest one's triangles). open3d's legacy ``ScalableTSDFVolume``
gives the same surface but took 9-10 s for eight 640x576 views on two cores, against under 1 s here.

:func:`fuse_to_points` is the volume-free alternative: every view's depth back-projected to the world,
voxel-downsampled, then radius-filtered (points with too few neighbours within a radius are floating
noise, e.g. flying pixels along depth edges).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import open3d as o3d
import scipy.sparse
import scipy.sparse.csgraph
import trimesh

from goatlab.capture.cameras import Intrinsics
from goatlab.io.errors import GoatlabInputError

View = tuple[np.ndarray, np.ndarray | None, Intrinsics, np.ndarray]

DEPTH_SCALE = 1000.0  # depth image units per metre (millimetres)

# Marching cubes keeps voxels whose integration weight (one per view that saw them) exceeds this:
# open3d's test is strict, so 1.0 would drop every surface seen by one camera alone.
_MIN_WEIGHT = 0.5
# Initial hash-map capacity of the sparse volume, in blocks of 8^3 voxels; it grows on demand.
_BLOCK_RESOLUTION = 8
_INITIAL_BLOCKS = 10_000
_ROTATION_TOL = 1e-3


def fuse_depth_views(
    views: Sequence[View],
    voxel: float = 0.004,
    truncation: float = 0.02,
    depth_max: float = 3.0,
    masks: Sequence[np.ndarray | None] | None = None,
    min_component_fraction: float = 0.01,
) -> trimesh.Trimesh:
    """Fuse calibrated depth views into one cleaned triangle mesh (TSDF + marching cubes).

    Args:
        views: the depth views (see the module docstring), at least one with a depth reading.
        voxel: TSDF voxel edge, metres.
        truncation: TSDF truncation distance, metres (a few voxels; thin parts thinner than about
            this blur).
        depth_max: readings beyond this range, metres, are ignored.
        masks: one (H, W) mask per view (non-zero = keep), or ``None`` entries / ``None`` for no masking.
        min_component_fraction: connected components with fewer triangles than this fraction of the
            largest component's are dropped as floating noise.

    Returns:
        The fused surface in the world frame, metres, outward-facing triangles, with vertex colours
        (RGBA uint8) when every view has a colour image.

    Raises:
        GoatlabInputError: no views, malformed views or masks, no reading in range of any camera, or
            too few readings to form a surface.
    """
    checked = _checked_views(views, masks, depth_max)
    grid = _integrate(checked, voxel, truncation, depth_max)
    try:  # open3d raises on an empty extraction (too few readings to enclose a voxel cube)
        mesh = grid.extract_triangle_mesh(weight_threshold=_MIN_WEIGHT)
    except RuntimeError as err:
        raise GoatlabInputError("depth fusion: the readings are too sparse to form a surface") from err
    colors = mesh.vertex.colors.numpy() if "colors" in mesh.vertex else None
    vertices, faces, colors = _canonical(*largest_components(
        mesh.vertex.positions.numpy().astype(np.float64), mesh.triangle.indices.numpy(), colors, min_component_fraction
    ))  # fmt: skip
    return trimesh.Trimesh(vertices, faces, vertex_colors=None if colors is None else _rgba(colors), process=False)


def fuse_to_points(
    views: Sequence[View],
    voxel: float = 0.004,
    depth_max: float = 3.0,
    masks: Sequence[np.ndarray | None] | None = None,
    radius: float = 0.012,
    min_neighbors: int = 8,
) -> trimesh.PointCloud:
    """Fuse calibrated depth views into one radius-filtered point cloud (no volume).

    Args:
        views: the depth views (see the module docstring), at least one with a depth reading.
        voxel: downsampling voxel edge, metres (one point per occupied voxel, the mean of its points).
        depth_max: readings beyond this range, metres, are ignored.
        masks: one (H, W) mask per view (non-zero = keep), or ``None`` entries / ``None`` for no masking.
        radius: neighbourhood radius of the outlier filter, metres.
        min_neighbors: points with fewer neighbours than this within ``radius`` are dropped.

    Returns:
        The points in the world frame, metres, with colours (RGBA uint8) when every view has a colour image.

    Raises:
        GoatlabInputError: no views, malformed views or masks, no reading in range of any camera, or
            no point left by the filter.
    """
    if not (radius > 0 and min_neighbors >= 1 and voxel > 0):
        raise GoatlabInputError(
            f"depth fusion: need voxel > 0, radius > 0 and min_neighbors >= 1, "
            f"got {voxel}, {radius}, {min_neighbors}"
        )
    cloud = o3d.geometry.PointCloud()
    for depth, color, intrinsics, camera_to_world in _checked_views(views, masks, depth_max):
        points, colors = _back_project(depth, color, intrinsics, camera_to_world, depth_max)
        part = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        if colors is not None:
            part.colors = o3d.utility.Vector3dVector(colors / 255.0)
        cloud += part
    cloud, _ = cloud.voxel_down_sample(voxel).remove_radius_outlier(min_neighbors, radius)
    if len(cloud.points) == 0:
        raise GoatlabInputError(
            f"depth fusion: every point had fewer than {min_neighbors} neighbours within {radius} m (all noise)"
        )
    colors = _rgba(np.asarray(cloud.colors)) if cloud.has_colors() else None
    return trimesh.PointCloud(np.asarray(cloud.points), colors=colors)


def depth_to_points(
    depth_mm: np.ndarray,
    intrinsics: Intrinsics,
    camera_to_world: np.ndarray,
    mask: np.ndarray | None = None,
    depth_max: float = 3.0,
) -> np.ndarray:
    """Back-project one depth image to world points.

    Args:
        depth_mm: (H, W) uint16 depth, millimetres, 0 = no reading.
        intrinsics: the depth image's.
        camera_to_world: (4, 4) OpenCV camera to world transform, metres.
        mask: optional (H, W) mask, non-zero = keep.
        depth_max: readings beyond this range, metres, are dropped.

    Returns:
        (N, 3) float64 world points, metres, one per valid pixel in row-major pixel order.

    Raises:
        GoatlabInputError: malformed depth, intrinsics, transform or mask.
    """
    view = _check_view((depth_mm, None, intrinsics, camera_to_world), 0)
    depth = _masked_depth(view[0], mask, 0)
    return _back_project(depth, None, view[2], view[3], depth_max)[0]


def _checked_views(
    views: Sequence[View], masks: Sequence[np.ndarray | None] | None, depth_max: float
) -> list[View]:
    """The validated views with a reading in range, depth masked; colour kept only if every view has one."""
    if len(views) == 0:
        raise GoatlabInputError("depth fusion: no views given")
    if masks is not None and len(masks) != len(views):
        raise GoatlabInputError(f"depth fusion: {len(masks)} masks for {len(views)} views")
    if not depth_max > 0:
        raise GoatlabInputError(f"depth fusion: depth_max must be positive, got {depth_max}")
    checked = [_check_view(view, i) for i, view in enumerate(views)]
    checked = [
        (_masked_depth(depth, None if masks is None else masks[i], i), color, intr, pose)
        for i, (depth, color, intr, pose) in enumerate(checked)
    ]
    in_range = [view for view in checked if _has_reading(view[0], depth_max)]
    if not in_range:
        raise GoatlabInputError(
            f"depth fusion: no depth readings within {depth_max} m in any view (all zero, masked out or beyond)"
        )
    if any(color is None for _, color, _, _ in in_range):
        in_range = [(depth, None, intr, pose) for depth, _, intr, pose in in_range]
    return in_range


def _has_reading(depth: np.ndarray, depth_max: float) -> bool:
    """Whether ``depth`` (mm) has a reading within ``depth_max`` metres."""
    return bool(((depth > 0) & (depth <= depth_max * DEPTH_SCALE)).any())


def _check_view(view: View, i: int) -> View:
    """One view as (depth uint16, colour uint8 or None, intrinsics, float64 camera_to_world)."""
    try:
        depth, color, intrinsics, camera_to_world = view
    except (TypeError, ValueError):
        raise GoatlabInputError(
            f"depth fusion: view {i} must be (depth_mm, color, intrinsics, camera_to_world)"
        ) from None
    if not isinstance(intrinsics, Intrinsics):
        raise GoatlabInputError(
            f"depth fusion: view {i} intrinsics must be goatlab.capture.cameras.Intrinsics, "
            f"got {type(intrinsics).__name__}"
        )
    height, width = intrinsics.shape
    depth = np.asarray(depth)
    if depth.dtype != np.uint16 or depth.shape != (height, width):
        raise GoatlabInputError(
            f"depth fusion: view {i} depth must be uint16 millimetres of shape ({height}, {width}) "
            f"as its intrinsics say, got {depth.dtype} {depth.shape}"
        )
    if color is not None:
        color = np.asarray(color)
        if color.dtype != np.uint8 or color.shape != (height, width, 3):
            raise GoatlabInputError(
                f"depth fusion: view {i} colour must be uint8 RGB of shape ({height}, {width}, 3), "
                f"got {color.dtype} {color.shape}"
            )
    return depth, color, intrinsics, _rigid(camera_to_world, i)


def _rigid(camera_to_world: np.ndarray, i: int) -> np.ndarray:
    """``camera_to_world`` as float64 (4, 4), checked to be a rigid transform."""
    t = np.asarray(camera_to_world, dtype=np.float64)
    ok = t.shape == (4, 4) and np.isfinite(t).all()
    if ok:
        rot = t[:3, :3]
        ok = (
            np.allclose(t[3], [0.0, 0.0, 0.0, 1.0])
            and np.allclose(rot.T @ rot, np.eye(3), atol=_ROTATION_TOL)
            and np.linalg.det(rot) > 0
        )
    if not ok:
        raise GoatlabInputError(f"depth fusion: view {i} camera_to_world must be a (4, 4) rigid transform")
    return t


def _masked_depth(depth: np.ndarray, mask: np.ndarray | None, i: int) -> np.ndarray:
    """``depth`` with the pixels outside ``mask`` (zero entries) set to 0 = no reading."""
    if mask is None:
        return depth
    mask = np.asarray(mask)
    if mask.shape != depth.shape:
        raise GoatlabInputError(f"depth fusion: view {i} mask has shape {mask.shape}, depth {depth.shape}")
    return np.where(mask != 0, depth, 0).astype(np.uint16)


def _integrate(
    views: list[View],
    voxel: float,
    truncation: float,
    depth_max: float,
) -> o3d.t.geometry.VoxelBlockGrid:
    """A sparse TSDF volume (with colour when the views have it) holding every view."""
    if not (voxel > 0 and truncation >= voxel):
        raise GoatlabInputError(
            f"depth fusion: need voxel > 0 and truncation >= voxel, got voxel={voxel}, truncation={truncation}"
        )
    with_color = views[0][1] is not None
    names = ("tsdf", "weight", "color") if with_color else ("tsdf", "weight")
    grid = o3d.t.geometry.VoxelBlockGrid(
        attr_names=names,
        attr_dtypes=(o3d.core.float32,) * len(names),
        attr_channels=(1, 1, 3)[: len(names)],
        voxel_size=voxel,
        block_resolution=_BLOCK_RESOLUTION,
        block_count=_INITIAL_BLOCKS,
        device=o3d.core.Device("CPU:0"),
    )
    multiplier = truncation / voxel
    for depth, color, intrinsics, camera_to_world in views:
        intr = o3d.core.Tensor(intrinsics.matrix, o3d.core.float64)
        extr = o3d.core.Tensor(np.linalg.inv(camera_to_world))
        depth_img = o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(depth)))
        blocks = grid.compute_unique_block_coordinates(depth_img, intr, extr, DEPTH_SCALE, depth_max, multiplier)
        if with_color:
            color_img = o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(color)))
            grid.integrate(blocks, depth_img, color_img, intr, intr, extr, DEPTH_SCALE, depth_max, multiplier)
        else:
            grid.integrate(blocks, depth_img, intr, extr, DEPTH_SCALE, depth_max, multiplier)
    return grid


def largest_components(
    vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None, min_fraction: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The mesh without the components smaller than ``min_fraction`` of the largest, in triangles.

    Components are vertex-connected (SciPy's graph labelling: about ten times faster than open3d's
    ``cluster_connected_triangles`` on a 200,000-triangle scan). Vertices no triangle keeps are
    dropped; the others keep their order.

    Args:
        vertices: (V, 3) positions; faces: (F, 3) vertex indices; colors: (V, 3) or ``None``.
        min_fraction: components with fewer triangles than this times the largest one's are dropped.

    Returns:
        The kept ``(vertices, faces, colors)``, faces re-indexed.
    """
    n = len(vertices)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    graph = scipy.sparse.coo_matrix((np.ones(len(edges), np.int8), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
    face_labels = labels[faces[:, 0]]
    sizes = np.bincount(face_labels)
    faces = faces[sizes[face_labels] >= min_fraction * sizes.max()]
    used = np.unique(faces)
    new_index = np.full(n, -1, dtype=np.int64)
    new_index[used] = np.arange(len(used))
    return vertices[used], new_index[faces], None if colors is None else colors[used]


def _canonical(
    vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The same surface in a canonical order, so that the same views give the same file.

    open3d's parallel extraction emits vertices and triangles in a thread-dependent order. Exact
    duplicate vertices are merged (dropping triangles that collapse), vertices sorted by position,
    each triangle rotated to start at its smallest index (orientation kept), triangles sorted.
    """
    uniq, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    f = inverse.reshape(-1)[faces]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
    roll = np.argmin(f, axis=1)
    f = np.stack([f[np.arange(len(f)), (roll + k) % 3] for k in range(3)], axis=1)
    f = f[np.lexsort((f[:, 2], f[:, 1], f[:, 0]))]
    return uniq, f, None if colors is None else colors[first]


def _rgba(colors01: np.ndarray) -> np.ndarray:
    """(N, 3) float colours in [0, 1] to (N, 4) uint8 RGBA, opaque."""
    rgb = np.clip(np.round(colors01 * 255.0), 0, 255).astype(np.uint8)
    return np.concatenate([rgb, np.full((len(rgb), 1), 255, np.uint8)], axis=1)


def _back_project(
    depth: np.ndarray,
    color: np.ndarray | None,
    intrinsics: Intrinsics,
    camera_to_world: np.ndarray,
    depth_max: float,
) -> tuple[np.ndarray, np.ndarray | None]:
    """World points (N, 3), metres, of the readings within ``depth_max`` metres, and their (N, 3) uint8
    colours (or ``None``)."""
    z = depth.astype(np.float64) / DEPTH_SCALE
    reading = (z > 0) & (z <= depth_max)
    world = intrinsics.unproject(z, reading) @ camera_to_world[:3, :3].T + camera_to_world[:3, 3]
    return world, None if color is None else color[reading]
