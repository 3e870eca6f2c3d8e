"""An Azure-Kinect-like depth sensor: turns a clean render into the depth image the camera would give.

The model and its numbers were fitted to real Azure Kinect DK captures (NFOV unbinned), as measured by the
statistics of :mod:`goatlab.capture.depth_stats` ("the stats" below):

- **noise** along the ray, sigma = 0.46 mm z^1.15 / sqrt(cos theta) (z in metres): white Gaussian
  noise blurred by a 0.65 px Gaussian, rescaled to k sigma with k = 1.1 (a 7x7 plane fit absorbs part
  of correlated noise, so the field is made that much stronger). The residuals' lag-1 correlation is
  0.52 before quantisation; after it and a plane fit, 0.33-0.37 beyond 1 m (real 0.35-0.40), lower
  nearer, where the 1 mm steps dominate.
- **dropout** from the IR amplitude A = 900 rho cos theta / z^2 (rho the surface's IR reflectivity):
  P_invalid = 1 / (1 + exp((A - 65) / 10)) + 0.01. Dark, far and grazing surfaces drop out.
- **FOV**: the measured hexagonal mask (82% of the image); outside it no pixel is valid.
- **depth edges** (jumps > 5 cm between neighbours whose extrapolations also disagree by > 5 cm, as the
  stats' edge detector): an invalid band on the far side, 0/1/2/3-10 px wide with p 0.35/0.36/0.14/0.15
  (3-6 px when the near surface is closer than 0.5 m). The far side because the lost pixels at real
  silhouettes lie outside the near object (Kinect v2 outlines: 87% invalid 1 px outside, 5% 1 px inside);
  the Azure edge measurements give gap widths only.
- **flying pixels**: p 0.17 per edge crossing (per neighbour pair across a jump, in rows and columns),
  1 px (85%) or 2 px (15%) beyond the near surface, depth uniform between near + 2 cm and far - 2 cm.
  A flying pixel is a gap pixel (the stats count gaps as invalid-or-flying pixels), so it replaces a
  band pixel and only crossings with a band get one (p 0.17 / 0.65 each): the measured gap widths and
  flying rate then both come out as in the stats. One beyond a 1 px band widens the gap to 2 px.
- **coat holes** (no Azure figure for animals; Kinect v2 cow and pig figures, scaled): 1e-3 seeds per goat pixel,
  blobs of 1 / 2-4 / 5-20 px with p 0.6 / 0.2 / 0.2. The Kinect v2 21-100 px class and its x10 above
  75 degrees are dropped: large and grazing losses come from the amplitude dropout here, and the Azure's
  stronger signal (walls 0.1-0.5% invalid against Kinect v2's several %) makes big holes rarer.
- **range**: 0.25-5.5 m (NFOV), **quantisation** 1 mm; 0 = no reading.

Left out: multipath at concave corners (one corner measured; none beside animals on Kinect v2) and
saturation of glossy surfaces nearer than 0.35 m (no glossy surfaces in the corridor).
"""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np
from scipy import ndimage

from goatlab.capture.sim.raycast import RenderedView
from goatlab.capture.sim.scene import GOAT_ID

# The measured FOV of the NFOV unbinned mode, pixel vertices in a 640 x 576 image.
AZURE_FOV_POLYGON: tuple[tuple[int, int], ...] = (
    (152, 0), (513, 0), (639, 226), (639, 376), (519, 575), (145, 575), (0, 333), (0, 272),
)  # fmt: skip
AZURE_FOV_SIZE = (640, 576)  # (width, height) of the image the polygon is given in


@dataclasses.dataclass(frozen=True)
class SensorParams:
    """Parameters of the sensor model (defaults: the Azure Kinect DK, NFOV unbinned; see the module docstring).

    Attributes:
        noise_mm: sigma at 1 m, frontal, mm.
        noise_range_exponent: sigma grows as z to this power.
        noise_blur_px: sigma_b of the Gaussian that correlates the noise, pixels.
        noise_gain: k, the noise field's std over sigma.
        min_cos_incidence: cos theta is clamped to this in the noise term (its 1/sqrt diverges at 90 degrees).
        amplitude_gain: A = gain rho cos theta / z^2 (z in metres).
        amplitude_threshold, amplitude_width: the logistic P_invalid(A) = 1 / (1 + exp((A - threshold) / width)).
        invalid_floor: added to P_invalid everywhere.
        fov_polygon: vertices of the valid field of view, pixels of an image of size ``fov_size`` (width,
            height); scaled to the view's size. None = the whole image.
        edge_jump_m: depth step that makes an edge, metres.
        band_probabilities: p of an invalid band 0, 1, 2 px wide, or drawn uniformly from ``band_wide_px``.
        band_wide_px: (min, max) width of a wide band, pixels.
        near_edge_m: a near surface closer than this gets a band drawn uniformly from ``near_band_px``.
        near_band_px: (min, max) band width beside a near surface, pixels.
        flying_probability: p of a flying pixel per edge crossing.
        flying_offset_probabilities: p of a flying pixel 1, 2, ... px beyond the near surface.
        flying_margin_m: a flying depth lies at least this far from both surfaces, metres.
        hole_density: hole seeds per pixel of a ``hole_object_ids`` object.
        hole_sizes_px: (min, max) size of each hole class, pixels.
        hole_size_probabilities: p of each hole class.
        hole_object_ids: the objects that get holes (the goat's coat).
        min_range_m, max_range_m: readings outside this range are invalid, metres.
        quantum_mm: depth step of the output, whole mm.
    """

    noise_mm: float = 0.46
    noise_range_exponent: float = 1.15
    noise_blur_px: float = 0.65
    noise_gain: float = 1.1
    min_cos_incidence: float = 0.05
    amplitude_gain: float = 900.0
    amplitude_threshold: float = 65.0
    amplitude_width: float = 10.0
    invalid_floor: float = 0.01
    fov_polygon: tuple[tuple[int, int], ...] | None = AZURE_FOV_POLYGON
    fov_size: tuple[int, int] = AZURE_FOV_SIZE
    edge_jump_m: float = 0.05
    band_probabilities: tuple[float, float, float, float] = (0.35, 0.36, 0.14, 0.15)
    band_wide_px: tuple[int, int] = (3, 10)
    near_edge_m: float = 0.5
    near_band_px: tuple[int, int] = (3, 6)
    flying_probability: float = 0.17
    flying_offset_probabilities: tuple[float, ...] = (0.85, 0.15)
    flying_margin_m: float = 0.02
    hole_density: float = 1e-3
    hole_sizes_px: tuple[tuple[int, int], ...] = ((1, 1), (2, 4), (5, 20))
    hole_size_probabilities: tuple[float, ...] = (0.6, 0.2, 0.2)
    hole_object_ids: tuple[int, ...] = (GOAT_ID,)
    min_range_m: float = 0.25
    max_range_m: float = 5.5
    quantum_mm: int = 1


def goat_mask(view: RenderedView) -> np.ndarray:
    """(H, W) bool: the goat's pixels in the clean render, as a video-segmentation mask would give them
    (the whole visible goat, also where the depth has no reading; fences in front are not goat)."""
    return view.object_id == GOAT_ID


def noise_sigma_m(depth_m: np.ndarray, cos_incidence: np.ndarray, params: SensorParams = SensorParams()) -> np.ndarray:
    """Noise std along the ray, sigma = noise_mm z^exponent / sqrt(cos theta), metres.

    Args:
        depth_m: (H, W) float, z, metres; cos_incidence: (H, W) float.
    """
    cos = np.maximum(cos_incidence, params.min_cos_incidence)
    return 1e-3 * params.noise_mm * np.power(depth_m, params.noise_range_exponent) / np.sqrt(cos)


def amplitude(view: RenderedView, params: SensorParams = SensorParams()) -> np.ndarray:
    """(H, W) float, the IR amplitude A = gain rho cos theta / z^2 (0 where nothing was hit)."""
    z = np.where(view.hit, view.depth, np.inf)
    return params.amplitude_gain * view.ir_reflectivity * view.cos_incidence / np.square(z)


def invalid_probability(view: RenderedView, params: SensorParams = SensorParams()) -> np.ndarray:
    """(H, W) float, P_invalid from the amplitude (logistic plus floor), clipped to [0, 1]."""
    a = amplitude(view, params)
    logistic = 0.5 * (1.0 - np.tanh((a - params.amplitude_threshold) / (2.0 * params.amplitude_width)))
    return np.clip(logistic + params.invalid_floor, 0.0, 1.0)


def fov_mask(height: int, width: int, params: SensorParams = SensorParams()) -> np.ndarray:
    """(H, W) bool, pixels inside the sensor's field of view (the polygon scaled to the image)."""
    return _fov_mask(height, width, params.fov_polygon, params.fov_size).copy()


@functools.lru_cache(maxsize=8)
def _fov_mask(height: int, width: int, polygon: tuple | None, size: tuple[int, int]) -> np.ndarray:
    if polygon is None:
        return np.ones((height, width), dtype=bool)
    sx, sy = (width - 1) / (size[0] - 1), (height - 1) / (size[1] - 1)
    pts = np.round(np.asarray(polygon, dtype=np.float64) * [sx, sy]).astype(np.int32)
    mask = np.zeros((height, width), dtype=np.uint8)
    cv2.fillPoly(mask, [pts], 1)
    return mask.astype(bool)


@functools.lru_cache(maxsize=8)
def _blur_gain(sigma_px: float) -> float:
    """L2 norm of the discrete Gaussian kernel: the std of unit white noise after the blur."""
    delta = np.zeros((41, 41))
    delta[20, 20] = 1.0
    return float(np.linalg.norm(ndimage.gaussian_filter(delta, sigma_px)))


def correlated_noise(shape: tuple[int, int], rng: np.random.Generator, blur_px: float) -> np.ndarray:
    """(H, W) float, Gaussian noise of unit std, blurred by a Gaussian of ``blur_px`` pixels."""
    white = rng.standard_normal(shape)
    if blur_px <= 0:
        return white
    return ndimage.gaussian_filter(white, blur_px, mode="reflect") / _blur_gain(blur_px)


@dataclasses.dataclass
class EdgeCrossings:
    """Neighbour pairs across depth edges (rows and columns): the near pixel and the step to the far one."""

    rows: np.ndarray  # (E,) int
    cols: np.ndarray  # (E,) int
    step: np.ndarray  # (E, 2) int, (drow, dcol) from the near pixel toward the far one


def depth_edges(depth_m: np.ndarray, jump_m: float) -> EdgeCrossings:
    """Edge crossings of a clean depth image, in rows and columns.

    A neighbour pair is an edge when the step exceeds ``jump_m`` and each side's linear extrapolation
    (from its two pixels) misses the other side by more than ``jump_m`` (a steep smooth slope is no edge).

    Args:
        depth_m: (H, W) float, metres; NaN or inf where nothing was hit (no edges there).
    """
    z = np.where(np.isfinite(depth_m), depth_m, np.nan)
    parts = []
    for transpose in (False, True):
        zz = z.T if transpose else z
        a, b = zz[:, :-1], zz[:, 1:]  # pair (c, c + 1)
        # Extrapolate each side one pixel across the pair; at the border, or next to a hole, the side's own value.
        prev = np.concatenate([a[:, :1], zz[:, :-2]], axis=1)
        nxt = np.concatenate([zz[:, 2:], b[:, -1:]], axis=1)
        ext_a = np.where(np.isfinite(prev), 2 * a - prev, a)
        ext_b = np.where(np.isfinite(nxt), 2 * b - nxt, b)
        with np.errstate(invalid="ignore"):
            edge = (np.abs(b - a) > jump_m) & (np.abs(b - ext_a) > jump_m) & (np.abs(a - ext_b) > jump_m)
        r, c = np.nonzero(edge)
        near_is_a = a[r, c] < b[r, c]
        c_near = np.where(near_is_a, c, c + 1)
        sign = np.where(near_is_a, 1, -1)
        steps = np.stack([np.zeros_like(sign), sign], axis=1)
        if transpose:
            r, c_near, steps = c_near, r, steps[:, ::-1]
        parts.append((r, c_near, steps))
    rows, cols, steps = (np.concatenate(part) for part in zip(*parts))
    return EdgeCrossings(rows, cols, steps)


def _band_widths(z: np.ndarray, near: np.ndarray, rng: np.random.Generator, p: SensorParams) -> np.ndarray:
    """(H, W) int, the invalid band's width drawn for each near edge pixel (0 elsewhere), pixels.

    Args:
        z: (H, W) clean depth, metres; near: (H, W) bool, the near pixels of edge crossings.
    """
    r, c = np.nonzero(near)
    cls = rng.choice(4, size=len(r), p=p.band_probabilities)
    width = np.where(cls < 3, cls, rng.integers(p.band_wide_px[0], p.band_wide_px[1] + 1, len(r)))
    width = np.where(z[r, c] < p.near_edge_m, rng.integers(p.near_band_px[0], p.near_band_px[1] + 1, len(r)), width)
    width_map = np.zeros(z.shape, dtype=np.int64)
    width_map[r, c] = width
    return width_map


def _edge_bands(z: np.ndarray, near: np.ndarray, width_map: np.ndarray, p: SensorParams) -> np.ndarray:
    """(H, W) bool, the invalid band: far-side pixels within their nearest near edge pixel's band width."""
    if not near.any():
        return np.zeros(z.shape, dtype=bool)
    dist, (ir, ic) = ndimage.distance_transform_edt(~near, return_indices=True)
    with np.errstate(invalid="ignore"):
        far = z > z[ir, ic] + p.edge_jump_m
    return (dist > 0) & (dist <= width_map[ir, ic]) & far


def _flying_pixels(
    z: np.ndarray, edges: EdgeCrossings, width_map: np.ndarray, rng: np.random.Generator, p: SensorParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flying pixels at edge crossings.

    A flying pixel is a gap pixel, so only crossings with a band get one, with the probability that
    makes ``flying_probability`` of all crossings flying (real gaps of 0 px have none by definition).

    Returns:
        flying: (H, W) bool; flying_depth: (H, W) float, metres (where flying); before: (H, W) bool, the
        pixels between a near surface and a flying pixel beyond its band (made invalid: they are gap).
    """
    h, w = z.shape
    flying = np.zeros((h, w), dtype=bool)
    before = np.zeros((h, w), dtype=bool)
    flying_depth = np.zeros((h, w))
    n = len(edges.rows)
    p_given_band = min(1.0, p.flying_probability / (1.0 - p.band_probabilities[0]))
    chosen = (rng.random(n) < p_given_band) & (width_map[edges.rows, edges.cols] > 0)
    offset = 1 + rng.choice(len(p.flying_offset_probabilities), size=n, p=p.flying_offset_probabilities)
    u = rng.random(n)
    idx = np.flatnonzero(chosen)
    r0, c0, step, off, u = edges.rows[idx], edges.cols[idx], edges.step[idx], offset[idx], u[idx]
    zn = z[r0, c0]
    # The far side must reach the offset: every pixel up to it beyond the jump.
    ok = np.ones(len(idx), dtype=bool)
    for k in range(1, int(off.max(initial=1)) + 1):
        rk, ck = r0 + k * step[:, 0], c0 + k * step[:, 1]
        inside = (rk >= 0) & (rk < h) & (ck >= 0) & (ck < w)
        zk = np.full(len(idx), np.nan)
        zk[inside] = z[rk[inside], ck[inside]]
        with np.errstate(invalid="ignore"):
            ok &= (k > off) | (zk > zn + p.edge_jump_m)
    r0, c0, step, off, u, zn = r0[ok], c0[ok], step[ok], off[ok], u[ok], zn[ok]
    rf, cf = r0 + off * step[:, 0], c0 + off * step[:, 1]
    lo, hi = zn + p.flying_margin_m, z[rf, cf] - p.flying_margin_m
    flying[rf, cf] = True
    flying_depth[rf, cf] = lo + u * (hi - lo)
    for k in range(1, int(off.max(initial=1))):
        sel = off > k
        before[r0[sel] + k * step[sel, 0], c0[sel] + k * step[sel, 1]] = True
    return flying, flying_depth, before & ~flying


def _coat_holes(allowed: np.ndarray, rng: np.random.Generator, p: SensorParams) -> np.ndarray:
    """(H, W) bool, small blobs of missing pixels seeded at ``hole_density`` per ``allowed`` pixel."""
    h, w = allowed.shape
    holes = np.zeros((h, w), dtype=bool)
    seeds = np.flatnonzero(allowed.ravel() & (rng.random(h * w) < p.hole_density))
    classes = rng.choice(len(p.hole_sizes_px), size=len(seeds), p=p.hole_size_probabilities)
    moves = np.array([[0, 1], [0, -1], [1, 0], [-1, 0]])
    for seed, cls in zip(seeds, classes):
        lo, hi = p.hole_sizes_px[cls]
        size = int(rng.integers(lo, hi + 1))
        blob = [(seed // w, seed % w)]
        members = set(blob)
        for _ in range(20 * size):  # grow by random 4-neighbour steps from random members
            if len(blob) == size:
                break
            r, c = blob[rng.integers(len(blob))]
            dr, dc = moves[rng.integers(4)]
            q = (int(r + dr), int(c + dc))
            if 0 <= q[0] < h and 0 <= q[1] < w and allowed[q] and q not in members:
                blob.append(q)
                members.add(q)
        rows, cols = zip(*blob)
        holes[list(rows), list(cols)] = True
    return holes


def simulate_depth(
    view: RenderedView, rng: np.random.Generator, params: SensorParams = SensorParams()
) -> np.ndarray:
    """The depth image the sensor would record for a clean render.

    Deterministic given the state of ``rng``.

    Args:
        view: the clean render (depth along the optical axis, incidence, IR reflectivity, object ids).
        rng: random generator, advanced.
        params: the sensor model.

    Returns:
        (H, W) uint16 depth along the optical axis, millimetres; 0 = no reading.
    """
    p = params
    h, w = view.depth.shape
    if view.camera.intrinsics.shape != (h, w):
        raise ValueError(f"view is {(h, w)}, its camera's intrinsics say {view.camera.intrinsics.shape}")
    hit = view.hit
    z = np.where(hit, view.depth, np.nan)

    # Noise along the ray: a displacement eps along a ray of length |ray| z moves z by eps / |ray|.
    ray_len = np.linalg.norm(view.camera.intrinsics.pixel_rays(), axis=-1)
    sigma = noise_sigma_m(np.where(hit, z, 0.0), np.where(hit, view.cos_incidence, 1.0), p)
    noisy = z + p.noise_gain * sigma * correlated_noise((h, w), rng, p.noise_blur_px) / ray_len

    dropped = rng.random((h, w)) < invalid_probability(view, p)
    edges = depth_edges(z, p.edge_jump_m)
    near = np.zeros((h, w), dtype=bool)
    near[edges.rows, edges.cols] = True
    widths = _band_widths(z, near, rng, p)
    band = _edge_bands(z, near, widths, p)
    flying, flying_depth, before_flying = _flying_pixels(z, edges, widths, rng, p)
    holes = _coat_holes(np.isin(view.object_id, p.hole_object_ids), rng, p)

    valid = (hit & ~dropped & ~band & ~holes & ~before_flying) | flying
    out = np.where(flying, flying_depth, noisy)
    with np.errstate(invalid="ignore"):
        valid &= fov_mask(h, w, p) & (out >= p.min_range_m) & (out <= p.max_range_m)
    depth_mm = np.zeros((h, w), dtype=np.uint16)
    depth_mm[valid] = (np.round(out[valid] * 1e3 / p.quantum_mm) * p.quantum_mm).astype(np.uint16)
    return depth_mm
