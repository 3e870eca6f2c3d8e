"""One depth frame prepared for a single-view fit: the goat's mask, points and normals, the floor and
the silhouette's distance image (camera frame, metres; images (H, W), points (P, 3) float).

A cold frame is segmented whole (:func:`observe`); a tracked one is looked for near the last fit
(:func:`observe_tracked`), in a window of the frame around it (:func:`tracking_window`).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import cv2
import numpy as np

from goatlab.capture.cameras import Intrinsics
from goatlab.capture.frames import RGBDFrame
from goatlab.capture.ground import GroundPlane, fit_ground_plane
from goatlab.capture.segment import segment_goat
from goatlab.eval.frame_metrics import zbuffer
from goatlab.io.errors import GoatlabInputError

if TYPE_CHECKING:
    from goatlab.fit.keypoints2d import Keypoints2D
    from goatlab.fit.result import RGBDFit


@dataclasses.dataclass
class Observation:
    """One frame prepared for fitting (camera frame, metres)."""

    intrinsics: Intrinsics
    depth: np.ndarray  # (H, W) metres, NaN = no reading
    mask: np.ndarray  # (H, W) bool, the goat
    points: np.ndarray  # (P, 3) the goat's observed points
    normals: np.ndarray  # (P, 3) their unit normals, facing the camera
    ground: GroundPlane
    keypoints: Keypoints2D | None = None
    outside: np.ndarray = dataclasses.field(init=False)  # (H, W) pixels from each pixel to where the goat may be
    contour: np.ndarray = dataclasses.field(init=False)  # (C, 2) (u, v) pixels of the mask's outline
    contour_depth: np.ndarray = dataclasses.field(init=False)  # (C,) metres

    @property
    def eye(self) -> np.ndarray:
        """(3,) the camera's centre in the frame the fit lives in (its own: the origin)."""
        return np.zeros(3)

    def __post_init__(self) -> None:
        m = self.mask.astype(np.uint8)
        self.outside = cv2.distanceTransform(1 - maybe_goat(self.mask, self.depth), cv2.DIST_L2, 5).astype(np.float32)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        c = np.concatenate([x[:, 0] for x in contours]) if contours else np.zeros((0, 2), int)
        d = self.depth[c[:, 1], c[:, 0]] if len(c) else np.zeros(0)
        ok = np.isfinite(d)
        self.contour, self.contour_depth = c[ok].astype(float), d[ok]


EDGE_BAND_PX = 12  # pixels without a reading this close to the goat's mask may be goat (see maybe_goat)


def maybe_goat(mask: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(H, W) uint8: 1 where the goat may be: its mask, the pixels without a reading within
    :data:`EDGE_BAND_PX` of it, and one pixel beyond both (flying pixels at the edge, and rounding).

    The silhouette term pushes a model vertex only as far as this region. Pushing it to the mask
    itself shrank the goat: its rim, seen edge-on, returns too little light and drops out (up to 3
    px, measured on the simulator), and where a fence bar crosses the goat, the invalid band at the
    bar's edge lies on the goat. A tolerance of 12 px fitted better than 3 px on the benchmark's
    frames (true chamfer 5.8 against 7.3 mm, 18 frames of 3 does).
    """
    m = mask.astype(np.uint8)
    near = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * EDGE_BAND_PX + 1,) * 2))
    maybe = m | (near & ~np.isfinite(depth)).astype(np.uint8)
    return cv2.dilate(maybe, np.ones((3, 3), np.uint8))


def observation(
    frame: RGBDFrame, mask: np.ndarray, ground: GroundPlane, keypoints: Keypoints2D | None = None,
    xyz: np.ndarray | None = None, depth: np.ndarray | None = None,
) -> Observation:
    """The goat's points and normals from a frame and its goat mask (H, W); ``xyz`` (H, W, 3) is the
    frame's back-projection and ``depth`` its ``depth_m`` when the caller has them."""
    depth = frame.depth_m if depth is None else depth
    rows, cols = np.nonzero(mask & np.isfinite(depth))
    if xyz is None:
        xyz = frame.intrinsics.unproject(np.nan_to_num(depth, nan=0.0))
    normals = pixel_normals(xyz, rows, cols)
    ok = np.isfinite(normals).all(axis=1)
    if ok.sum() < 200:
        raise GoatlabInputError(f"the goat shows only {int(ok.sum())} depth pixels: too few to fit")
    return Observation(frame.intrinsics, depth, mask & np.isfinite(depth), xyz[rows[ok], cols[ok]], normals[ok],
                       ground, keypoints)  # fmt: skip


def observe(frame: RGBDFrame, keypoints: Keypoints2D | None = None) -> Observation:
    """Find the goat and the floor in a frame (the frame's mask when it has one) and prepare it.

    Raises:
        GoatlabInputError (its subclasses in :mod:`goatlab.capture.segment`): no depth, wrong
            intrinsics, no floor, no goat in view, a person in view.
    """
    if frame.mask is None:
        seg = segment_goat(frame.depth, frame.intrinsics)
        mask, ground = seg.mask, seg.ground
    else:
        xyz = frame.intrinsics.unproject(frame.depth * 1e-3)
        mask = frame.mask
        ground = fit_ground_plane(xyz[(frame.depth > 0) & ~mask])
    return observation(frame, mask, ground, keypoints)


TRACK_WINDOW_M = 0.12  # tracking keeps pixels this close in depth to the last fit's surface
TRACK_MARGIN_PX = 12  # ... and this close to its outline
WINDOW_VERTEX_STEP = 4  # the last fit's vertices (7 mm apart) that draw its window: about 3 px apart at 2.5 m
OPEN_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def observe_tracked(frame: RGBDFrame, last: RGBDFit, keypoints: Keypoints2D | None = None) -> Observation:
    """The goat of the next frame found from the last fit, without segmenting the whole image.

    Keeps the pixels above the last frame's floor whose depth lies within :data:`TRACK_WINDOW_M` of
    the last fitted surface (its z-buffer, spread by :data:`TRACK_MARGIN_PX`): fences in front and
    walls behind fall outside the window. About 10 ms where :func:`observe` takes about 70 ms.
    Assumes the camera did not move (a fixed mount); a moved camera loses track and the next cold
    fit (:func:`observe`) finds the floor again.

    The observation covers a window of the frame around the last fit (:func:`tracking_window`), its
    intrinsics' principal point moved to match: the image work scales with the goat, not the sensor.
    """
    # Every WINDOW_VERTEX_STEP-th vertex is enough for the window and the z-buffers spread by the margin.
    surface = last.posed_vertices[::WINDOW_VERTEX_STEP]
    frame, keypoints = tracking_window(frame, surface, keypoints)
    k = frame.intrinsics
    h, w = frame.depth.shape
    # cv2's erosion and dilation by a square are the same minimum and maximum filters as scipy's, in
    # a tenth of the time (float32 holds the z-buffers' depths and infinities exactly enough)
    square = np.ones((2 * TRACK_MARGIN_PX + 1,) * 2, np.uint8)
    znear = cv2.erode(zbuffer(k, surface, (h, w)).astype(np.float32), square, borderType=cv2.BORDER_REPLICATE)
    zfar = cv2.dilate(zbuffer(k, surface, (h, w), far=True).astype(np.float32), square, borderType=cv2.BORDER_REPLICATE)
    depth = frame.depth_m
    xyz = k.unproject(np.nan_to_num(depth, nan=0.0))
    with np.errstate(invalid="ignore"):
        mask = (depth > znear - TRACK_WINDOW_M) & (depth < zfar + TRACK_WINDOW_M)
        mask &= last.ground.height(xyz) > 0.02
    # cv2's opening: a tenth of scipy's time (2 ms) for the same 3 x 3 cross
    mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, OPEN_CROSS).astype(bool)
    return observation(frame, mask, last.ground, keypoints, xyz, depth)


WINDOW_MARGIN_PX = 48  # the tracking window reaches this far past the last fit's outline


def tracking_window(
    frame: RGBDFrame, vertices: np.ndarray, keypoints: Keypoints2D | None = None, margin_px: int = WINDOW_MARGIN_PX,
) -> tuple[RGBDFrame, Keypoints2D | None]:  # fmt: skip
    """The part of ``frame`` within ``margin_px`` of where ``vertices`` (N, 3, camera frame) project,
    as a frame of its own: the image cropped, the principal point shifted by the crop's corner (the
    same camera-frame points), ``keypoints`` shifted with it. The whole frame when they project
    nowhere in it."""
    uv = frame.intrinsics.project(vertices)
    uv = uv[np.isfinite(uv).all(axis=1)]
    h, w = frame.depth.shape
    if not len(uv):
        return frame, keypoints
    x0, y0 = (np.floor(uv.min(axis=0)) - margin_px).astype(int).clip(0, [w - 1, h - 1])
    x1, y1 = (np.ceil(uv.max(axis=0)) + margin_px + 1).astype(int).clip([x0 + 1, y0 + 1], [w, h])
    k = frame.intrinsics
    crop = dataclasses.replace(k, width=int(x1 - x0), height=int(y1 - y0), cx=k.cx - x0, cy=k.cy - y0)
    window = RGBDFrame(frame.depth[y0:y1, x0:x1], frame.color[y0:y1, x0:x1], crop,
                       None if frame.mask is None else frame.mask[y0:y1, x0:x1])  # fmt: skip
    if keypoints is not None:
        keypoints = dataclasses.replace(keypoints, uv=keypoints.uv - np.array([x0, y0], float))
    return window, keypoints


def pixel_normals(xyz: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(P, 3) unit normals, facing the camera, at pixels (rows, cols) of an organised point image
    (H, W, 3) from central differences; NaN at gaps and on the image border."""
    h, w, _ = xyz.shape
    r = np.clip(rows, 1, h - 2)
    c = np.clip(cols, 1, w - 2)
    flat, i = xyz.reshape(-1, 3), r * w + c  # flat indices and the cross product written out: a
    dx = flat[i + 1] - flat[i - 1]  # third less time than 2-D indexing and np.cross (a tracked frame's)
    dy = flat[i + w] - flat[i - w]
    n = np.empty_like(dx)
    n[:, 0] = dx[:, 1] * dy[:, 2] - dx[:, 2] * dy[:, 1]
    n[:, 1] = dx[:, 2] * dy[:, 0] - dx[:, 0] * dy[:, 2]
    n[:, 2] = dx[:, 0] * dy[:, 1] - dx[:, 1] * dy[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        n /= np.sqrt((n * n).sum(axis=1))[:, None]
    n[(rows != r) | (cols != c)] = np.nan
    flip = (n * flat[rows * w + cols]).sum(axis=1) > 0
    n[flip] *= -1
    return n
