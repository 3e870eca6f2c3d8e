"""Goat segmentation from a depth frame alone (no mask, no colour): floor, blobs, and the goat among them.

:func:`segment_goat` takes a depth image and its pinhole intrinsics and returns the goat's pixels,
its points in camera coordinates and the floor (:class:`goatlab.capture.ground.GroundPlane`), or
refuses with an exception whose one-line message says why. Steps (thresholds: :class:`SegmentParams`):

1. **Checks**: the depth must have readings (all-zero or all-NaN depth is refused) and finite,
   non-negative values, uint16 millimetres or float metres; the intrinsics must be for the image's
   size and give a depth camera's field of view (25-130 degrees on both axes).
2. **Floor**: :func:`goatlab.capture.ground.fit_ground_plane` on every point with depth; points less
   than 2 cm above it are floor.
3. **Clean-up**: dropped are flying pixels (depths between two surfaces at depth edges, which would
   bridge a fence and the goat behind it: a pixel with fewer than 3 of its 8 neighbours within
   1 cm + 1 % of its depth), points deeper than 4.5 m (far background) and points higher than 2.5 m
   above the floor (walls, roof).
4. **Blobs**: the points are pooled in 3 cm voxels and voxels closer than 9 cm joined (single
   linkage on a k-d tree). Fence rails and posts stand 13 cm or more from a goat in the corridor
   (the sample frames) and so make blobs of their own.
5. **Thin structures** are dropped: blobs less than 6 cm wide across their footprint (the points
   projected on the floor) that rise 0.6 m or more (a post) or are longer than they rise (a rail, a
   wall). A piece of leg cut off by a rail, as narrow, rises more than it is long and stays. A blob
   that is not thin but holds fence rails (a goat closer to the fence than the 9 cm link) has
   them cut out: voxels whose 32 nearest neighbours lie along a horizontal line, grown along that
   line; its parts are then tested again, so the posts the rails held go too.
6. **Objects**: the blobs left that come within 35 cm of each other are pieces of one object (a rail
   in front of a goat, or its own rump seen from behind, cuts it into pieces 10-30 cm apart).
7. **The goat**: each object is measured in the floor frame: footprint length and width along the
   principal axes of its footprint, top and bottom above the floor. A goat's footprint is 0.5-1.7 m
   long and 0.1-1.0 m wide (a wall is flat), its top 0.45-1.25 m high (a big doe's raised head reaches
   1.15 m), and its bottom within 0.25 m of the floor (legs; a camera tilted more than 60 degrees down
   sees no legs, and then this is not asked). The goat-sized object with the most voxels wins. An object on the floor 1.25-2.3 m high,
   with a footprint within 2.0 x 0.8 m (a person, or a person holding the goat, not a room corner),
   is refused when there is no goat or when it stands within 0.5 m of the goat.
8. **Mask**: the goat's pixels, closed with a 3x3 kernel and with enclosed holes (dropouts in the
   coat) filled.

One frame of 640 x 576 takes about 35 ms of one core. Real Azure Kinect frames must be undistorted
first, as the intrinsics are pinhole (:mod:`goatlab.capture.recording` does it). A wrong focal length
inside the plausible field of view is not detected as such: a plane stays a plane under any pinhole
intrinsics, so the floor looks right and the goat has the wrong size (usually refused as no goat).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from goatlab.capture.cameras import Intrinsics
from goatlab.capture.ground import GroundPlane, fit_ground_plane
from goatlab.io.errors import GoatlabInputError

_FOV_DEG = (25.0, 130.0)  # a depth camera's field of view lies in this range, both axes
_METRES_MAX = 20.0  # float depth whose median exceeds this is in millimetres, not metres
_FLYING_TOL_M = 0.01  # neighbours within this depth of a pixel ...
_FLYING_TOL_REL = 0.01  # ... plus this fraction of its depth support it
_FLYING_MIN_SUPPORT = 3  # a pixel with fewer supporting neighbours is flying
_MIN_BLOB_VOXELS = 20  # smaller objects are not measured
_MIN_THIN_VOXELS = 10  # smaller blobs are not tested for thinness (too small to be long)
_MIN_BAR_VOXELS = 10  # fewer voxels in a line make no rail
_BOTTOM_VOXEL = 2  # a blob's bottom is the height of its third-lowest voxel (one or two may be stray)
_DOWNWARD_TILT_DEG = 60.0  # a camera tilted more than this sees no legs: floor contact is not asked


class SourceFault(GoatlabInputError):
    """A fault of the source, not of the frame: every later frame of the stream repeats it (the
    intrinsics, the kind or units of the depth), so a stream stops on it instead of retrying."""


class BadDepth(GoatlabInputError):
    """The depth image cannot be used: not 2-D, no readings, infinite or negative values, wrong units."""


class DepthFormatError(BadDepth, SourceFault):
    """The depth is of the wrong kind (not 2-D, not uint16 millimetres or float metres, float in
    millimetres): the source sends every frame so."""


class WrongIntrinsics(SourceFault):
    """The intrinsics do not fit the depth image (size) or no depth camera has them (field of view)."""


class NoGoatInView(GoatlabInputError):
    """Nothing standing on the floor has the size of a goat."""


class PersonInView(GoatlabInputError):
    """A person, or something else taller than a goat, stands on the floor (alone, or beside the goat)."""


@dataclasses.dataclass(frozen=True)
class SegmentParams:
    """Parameters of :func:`segment_goat` (metres).

    Attributes:
        floor_margin_m: points lower than this above the floor are floor.
        max_range_m: points deeper than this (along the optical axis) are background.
        max_height_m: points higher above the floor are background (walls, roof).
        voxel_m: voxel size for the blob search.
        link_m: voxels closer than this belong to the same blob.
        thin_width_m, thin_rise_m, thin_length_m: a blob narrower than ``thin_width_m`` across its
            footprint that rises (top minus bottom) ``thin_rise_m`` or more, or is longer than it rises
            and at least ``thin_length_m`` long, is a thin structure (fence rail or post, wall): dropped.
        piece_voxel_m, piece_link_m: the remaining blobs closer than ``piece_link_m`` (measured between
            voxels of ``piece_voxel_m``) are pieces of one object.
        bar_neighbours, bar_linearity, bar_slope, bar_radius_m: fence rails cut from a blob that is not
            thin (something touching a fence): voxels whose ``bar_neighbours`` nearest voxels spread
            along a line (second principal spread under ``bar_linearity`` of the first) within
            ``bar_slope`` (its sine) of the floor's plane, and every voxel within ``bar_radius_m`` of that line.
        goat_length_m, goat_width_m, goat_height_m: (min, max) of a goat's footprint length, footprint
            width and top height above the floor.
        floor_contact_m: a goat's lowest point lies at most this high (its hooves, or its lowest visible leg).
        tall_height_m: (min, max) top height of a person (or something else taller than a goat).
        tall_footprint_m: (length, width) that the footprint of a person, or of a person and a goat
            together, does not exceed (a room corner does).
        person_clearance_m: a person nearer than this to the goat makes the frame refused.
    """

    floor_margin_m: float = 0.02
    max_range_m: float = 4.5
    max_height_m: float = 2.5
    voxel_m: float = 0.03
    link_m: float = 0.09
    thin_width_m: float = 0.06
    thin_length_m: float = 0.1
    thin_rise_m: float = 0.6
    piece_voxel_m: float = 0.08
    bar_neighbours: int = 32
    bar_linearity: float = 0.1
    bar_slope: float = 0.35
    bar_radius_m: float = 0.025
    piece_link_m: float = 0.35
    goat_length_m: tuple[float, float] = (0.5, 1.7)
    goat_width_m: tuple[float, float] = (0.1, 1.0)
    goat_height_m: tuple[float, float] = (0.45, 1.25)
    floor_contact_m: float = 0.25
    tall_height_m: tuple[float, float] = (1.25, 2.3)
    tall_footprint_m: tuple[float, float] = (2.0, 0.8)
    person_clearance_m: float = 0.5


@dataclasses.dataclass(eq=False)
class Blob:
    """A connected group of points above the floor, measured in the floor frame.

    Attributes:
        length_m: extent of its footprint (points projected on the floor) along the major axis
            (1st to 99th percentile of the voxels), metres.
        width_m: extent across, metres.
        height_m: its top above the floor (99th percentile), metres.
        bottom_m: its lowest point above the floor (the third-lowest voxel), metres.
        axis: (3,) float, unit, camera frame: the footprint's major axis (parallel to the floor; a
            goat's head-tail direction, sign arbitrary).
        voxels: occupied voxels (a measure of its visible surface).
        centres: (V, 3) float, camera frame, metres: the mean point of each voxel.
    """

    length_m: float
    width_m: float
    height_m: float
    bottom_m: float
    axis: np.ndarray
    voxels: int
    centres: np.ndarray

    def is_thin(self, params: SegmentParams) -> bool:
        """A thin structure (fence rail or post, wall): narrow across its footprint, and either taller
        than a goat's leg or longer than it is tall. A piece of a leg, narrow too, rises more than it is long."""
        rise = self.height_m - self.bottom_m
        long = self.length_m >= max(rise, params.thin_length_m)
        return self.width_m < params.thin_width_m and (rise >= params.thin_rise_m or long)

    def describe(self) -> str:
        """``'1.02 m long, 0.31 m wide, 0.74 m high'``."""
        return f"{self.length_m:.2f} m long, {self.width_m:.2f} m wide, {self.height_m:.2f} m high"


@dataclasses.dataclass(eq=False)
class GoatSegmentation:
    """The goat in a depth frame.

    Attributes:
        mask: (H, W) bool, True = goat (its pixels with depth, small enclosed dropouts filled).
        points: (N, 3) float, camera frame, metres: the goat's pixels that have depth.
        pixels: (N, 2) int ``(row, col)`` of each point.
        ground: the floor.
        blob: the goat's blob (size, head-tail axis).
    """

    mask: np.ndarray
    points: np.ndarray
    pixels: np.ndarray
    ground: GroundPlane
    blob: Blob


def segment_goat(
    depth: np.ndarray, intrinsics: Intrinsics, params: SegmentParams = SegmentParams()
) -> GoatSegmentation:
    """Find the goat in a depth image (method: the module docstring).

    Args:
        depth: (H, W) uint16 millimetres (0 = no reading, as ``RGBDFrame.depth``) or float metres
            (0 or NaN = no reading, as ``RGBDFrame.depth_m``), along the optical axis.
        intrinsics: the depth image's pinhole intrinsics.
        params: thresholds.

    Returns:
        The goat's mask, points, floor and size.

    Raises:
        BadDepth: not a 2-D image, no reading, infinite or negative depths, millimetres as floats.
        WrongIntrinsics: the intrinsics' size differs from the image's, or their field of view is implausible.
        goatlab.capture.ground.NoGroundPlane: no plane can be the floor.
        NoGoatInView: nothing on the floor is goat-sized.
        PersonInView: a person (or something taller than a goat) stands alone or beside the goat.
    """
    depth_mm = _depth_mm(depth)
    _check_intrinsics(intrinsics, depth_mm.shape)
    rows, cols = np.nonzero(depth_mm)
    points = intrinsics.unproject(depth_mm * 1e-3, depth_mm > 0)  # in the order of (rows, cols)
    ground = fit_ground_plane(points)
    height = ground.height(points)
    keep = (height > params.floor_margin_m) & (height < params.max_height_m) & (points[:, 2] < params.max_range_m)
    rows, cols, points = rows[keep], cols[keep], points[keep]
    keep = _supported(depth_mm, rows, cols)
    rows, cols, points = rows[keep], cols[keep], points[keep]
    objects, object_of_point = _objects(points, ground, params)
    goat = _choose_goat(objects, ground, params)
    chosen = object_of_point == goat
    pixels = np.stack([rows[chosen], cols[chosen]], axis=1)
    return GoatSegmentation(_mask(pixels, depth_mm.shape), points[chosen], pixels, ground, objects[goat])


def _depth_mm(depth: np.ndarray) -> np.ndarray:
    """(H, W) uint16 millimetres from uint16 millimetres or float metres (BadDepth on bad input)."""
    d = np.asarray(depth)
    if d.ndim != 2:
        raise DepthFormatError(f"depth must be a 2-D image, got shape {d.shape}")
    if d.dtype == np.uint16:
        if not d.any():
            raise BadDepth("depth has no reading: every pixel is 0")
        return d
    if not np.issubdtype(d.dtype, np.floating):
        raise DepthFormatError(f"depth must be uint16 millimetres or float metres, got {d.dtype}")
    finite = np.isfinite(d)
    if np.isinf(d).any():
        raise BadDepth(f"depth has {int(np.isinf(d).sum())} infinite values")
    readings = finite & (d != 0)
    if not readings.any():
        raise BadDepth("depth has no reading: every pixel is 0 or NaN")
    if (d[finite] < 0).any():
        raise BadDepth(f"depth has {int((d[finite] < 0).sum())} negative values")
    median = float(np.median(d[readings]))
    if median > _METRES_MAX:
        raise DepthFormatError(f"float depth must be in metres; its median is {median:.0f} (millimetres?)")
    return np.round(np.where(readings, d, 0.0) * 1e3).clip(0, np.iinfo(np.uint16).max).astype(np.uint16)


def _check_intrinsics(intrinsics: Intrinsics, shape: tuple[int, int]) -> None:
    """WrongIntrinsics unless the intrinsics have the image's size and a depth camera's field of view."""
    if intrinsics.shape != shape:
        raise WrongIntrinsics(f"intrinsics are for a {intrinsics.width}x{intrinsics.height} image, "
                              f"the depth image is {shape[1]}x{shape[0]}")  # fmt: skip
    fov = [math.degrees(2 * math.atan(n / (2 * f))) for n, f in ((shape[1], intrinsics.fx), (shape[0], intrinsics.fy))]
    if not all(_FOV_DEG[0] <= a <= _FOV_DEG[1] for a in fov):
        raise WrongIntrinsics(
            f"intrinsics fx {intrinsics.fx:g}, fy {intrinsics.fy:g} give a {fov[0]:.1f} x {fov[1]:.1f} degree field "
            f"of view; depth cameras see {_FOV_DEG[0]:.0f}-{_FOV_DEG[1]:.0f} degrees (wrong focal length?)"
        )


def _supported(depth_mm: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(N,) bool for the pixels ``(rows, cols)``: True where at least ``_FLYING_MIN_SUPPORT`` of the 8
    neighbours have a similar depth (within 1 cm + 1 % of it); False for flying pixels and specks."""
    padded = np.pad(depth_mm, 1).astype(np.int32)
    z = padded[rows + 1, cols + 1]
    tol = (1e3 * _FLYING_TOL_M + _FLYING_TOL_REL * z).astype(np.int32)
    support = np.zeros(len(rows), dtype=np.int32)
    for dy, dx in ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)):
        support += np.abs(padded[rows + 1 + dy, cols + 1 + dx] - z) <= tol
    return support >= _FLYING_MIN_SUPPORT


def _voxelise(points: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Pool (N, 3) points in cubes of ``voxel_m``: ``(voxel_of_point (N,), centres (V, 3))``, each
    point's voxel and each voxel's mean point."""
    keys = np.floor(points / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, voxel_of_point, counts = np.unique(flat, return_inverse=True, return_counts=True)
    centres = np.stack([np.bincount(voxel_of_point, points[:, k]) for k in range(3)], axis=1) / counts[:, None]
    return voxel_of_point, centres


def _link(centres: np.ndarray, link_m: float) -> np.ndarray:
    """(V,) connected component of each of the (V, 3) points, joining points closer than ``link_m``."""
    pairs = cKDTree(centres).query_pairs(link_m, output_type="ndarray")
    graph = sparse.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(centres),) * 2)
    return csgraph.connected_components(graph, directed=False)[1]


def _rails(centres: np.ndarray, up: np.ndarray, params: SegmentParams) -> np.ndarray:
    """(V,) bool: voxels on fence rails among (V, 3) voxel centres (camera frame).

    A voxel is on a rail when its ``bar_neighbours`` nearest voxels spread along one line (second
    principal spread under ``bar_linearity`` of the first) that lies within ``bar_slope`` (its sine) of
    the floor's plane. Rails are straight: each run of such voxels (linked like blobs) is grown to every
    voxel within ``bar_radius_m`` of its line, as where a rail meets a post or touches a goat the
    neighbourhoods are not linear, though the rail's voxels lie on the line.
    """
    k = min(params.bar_neighbours, len(centres))
    _, nearest = cKDTree(centres).query(centres, k=k)
    local = centres[nearest] - centres[nearest].mean(axis=1, keepdims=True)
    spread, axes = np.linalg.eigh(np.einsum("vki,vkj->vij", local, local))
    linear = spread[:, 1] < params.bar_linearity * spread[:, 2]
    seeds = np.flatnonzero(linear & (np.abs(axes[:, :, 2] @ up) < params.bar_slope))
    rails = np.zeros(len(centres), dtype=bool)
    if len(seeds) < _MIN_BAR_VOXELS:
        return rails
    run_of_seed = _link(centres[seeds], params.link_m)
    for run in np.flatnonzero(np.bincount(run_of_seed) >= _MIN_BAR_VOXELS):
        line = centres[seeds[run_of_seed == run]]
        centre = line.mean(axis=0)
        direction = np.linalg.eigh(np.cov((line - centre).T))[1][:, 2]
        offset = centres - centre
        rails |= np.linalg.norm(offset - np.outer(offset @ direction, direction), axis=1) < params.bar_radius_m
    return rails


def _objects(points: np.ndarray, ground: GroundPlane, params: SegmentParams) -> tuple[list[Blob], np.ndarray]:
    """Blobs, thin structures dropped, then the pieces of each object joined (module docstring, steps 4-6).

    Args:
        points: (N, 3) float, camera frame, metres: the points above the floor.

    Returns:
        ``(objects, object_of_point (N,))``: the objects of at least ``_MIN_BLOB_VOXELS`` voxels,
        most voxels first, and each point's index in that list (-1: none).
    """
    object_of_point = np.full(len(points), -1, dtype=np.int64)
    if len(points) == 0:
        return [], object_of_point
    to_floor = ground.camera_to_floor()
    voxel_of_point, centres = _voxelise(points, params.voxel_m)
    thin = np.zeros(len(centres), dtype=bool)
    blob_of_voxel = _link(centres, params.link_m)
    for blob in np.flatnonzero(np.bincount(blob_of_voxel) >= _MIN_THIN_VOXELS):
        members = np.flatnonzero(blob_of_voxel == blob)
        if _measure(centres[members], to_floor).is_thin(params):
            thin[members] = True
            continue
        rails = _rails(centres[members], ground.normal, params)
        if not rails.any():
            continue
        # Something touches a fence: cut its rails out, then drop the posts and stubs left thin.
        thin[members[rails]] = True
        rest = members[~rails]
        part_of_rest = _link(centres[rest], params.link_m)
        for part in np.flatnonzero(np.bincount(part_of_rest) >= _MIN_THIN_VOXELS):
            in_part = rest[part_of_rest == part]
            thin[in_part] = _measure(centres[in_part], to_floor).is_thin(params)
    solid = np.flatnonzero(~thin)
    if len(solid) == 0:
        return [], object_of_point
    piece_of_solid, pieces = _voxelise(centres[solid], params.piece_voxel_m)
    object_of_solid = _link(pieces, params.piece_link_m)[piece_of_solid]
    sizes = np.bincount(object_of_solid)
    big = np.flatnonzero(sizes >= _MIN_BLOB_VOXELS)
    big = big[np.argsort(-sizes[big], kind="stable")]
    index_of_object = np.full(len(sizes), -1, dtype=np.int64)
    index_of_object[big] = np.arange(len(big))
    object_of_voxel = np.full(len(centres), -1, dtype=np.int64)
    object_of_voxel[solid] = index_of_object[object_of_solid]
    objects = [_measure(centres[object_of_voxel == i], to_floor) for i in range(len(big))]
    return objects, object_of_voxel[voxel_of_point]


def _measure(centres: np.ndarray, to_floor: np.ndarray) -> Blob:
    """Size of a blob from its (V, 3) voxel centres (camera frame) and the camera-to-floor transform."""
    floor_xyz = centres @ to_floor[:3, :3].T + to_floor[:3, 3]
    xy = floor_xyz[:, :2] - floor_xyz[:, :2].mean(axis=0)
    axes = np.linalg.eigh(xy.T @ xy)[1][:, ::-1]  # major axis first
    lo, hi = np.percentile(xy @ axes, [1, 99], axis=0)
    h_hi = np.percentile(floor_xyz[:, 2], 99)
    h_lo = np.partition(floor_xyz[:, 2], _BOTTOM_VOXEL)[_BOTTOM_VOXEL] if len(centres) > _BOTTOM_VOXEL else 0.0
    axis = to_floor[:3, :3].T @ np.array([axes[0, 0], axes[1, 0], 0.0])
    return Blob(float(hi[0] - lo[0]), float(hi[1] - lo[1]), float(h_hi), float(h_lo), axis, len(centres), centres)


def _choose_goat(blobs: list[Blob], ground: GroundPlane, params: SegmentParams) -> int:
    """Index of the goat among ``blobs`` (largest first); NoGoatInView or PersonInView when refused."""
    p = params
    legs_seen = ground.tilt_deg <= _DOWNWARD_TILT_DEG

    def on_floor(b: Blob) -> bool:
        return b.bottom_m <= p.floor_contact_m or not legs_seen

    goats = [i for i, b in enumerate(blobs) if on_floor(b) and _within(b.length_m, p.goat_length_m)
             and _within(b.width_m, p.goat_width_m) and _within(b.height_m, p.goat_height_m)]  # fmt: skip
    tall = [b for b in blobs if on_floor(b) and _within(b.height_m, p.tall_height_m)
            and b.length_m <= p.tall_footprint_m[0] and b.width_m <= p.tall_footprint_m[1]]  # fmt: skip
    if not goats:
        if tall:
            raise PersonInView(f"a person (or something taller than a goat) is in view: {tall[0].describe()}")
        seen = f"the largest blob is {blobs[0].describe()}" if blobs else "nothing stands on the floor"
        raise NoGoatInView(f"no goat in view: {seen}")
    goat = goats[0]
    tree = cKDTree(blobs[goat].centres)
    for b in tall:
        gap = float(tree.query(b.centres)[0].min())
        if gap < p.person_clearance_m:
            raise PersonInView(f"a person (or something taller than a goat) is in view, {gap:.2f} m from the goat: "
                               f"{b.describe()}")  # fmt: skip
    return goat


def _mask(pixels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool mask of ``pixels`` (N, 2) ``(row, col)``, closed 3x3, enclosed holes filled."""
    (r0, c0), (r1, c1) = pixels.min(axis=0), pixels.max(axis=0)
    box = np.zeros((r1 - r0 + 5, c1 - c0 + 5), dtype=np.uint8)  # a 2 px border, free after the closing
    box[pixels[:, 0] - r0 + 2, pixels[:, 1] - c0 + 2] = 1
    box = cv2.morphologyEx(box, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    outside = box.copy()
    cv2.floodFill(outside, None, (0, 0), 1)  # all the border reaches without crossing the goat
    mask = np.zeros(shape, dtype=bool)
    mask[r0 : r1 + 1, c0 : c1 + 1] = ((box == 1) | (outside == 0))[2:-2, 2:-2]
    return mask


def _within(value: float, bounds: tuple[float, float]) -> bool:
    return bounds[0] <= value <= bounds[1]
