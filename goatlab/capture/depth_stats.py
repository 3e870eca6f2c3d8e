"""Statistics of depth images, by the methods that measured the real Azure Kinect DK figures the sensor model fits.

The same numbers can be taken from real frames and from :func:`goatlab.capture.sim.sensor.simulate_depth`,
so the simulator is validated against the real sensor with one yardstick:

- :func:`patch_noise`: median std of the z-residuals of fully valid 7x7 patches after a plane fit
  (1/z linear in the ray coordinates), and the residuals' lag-1 correlation.
- :func:`quantisation`: spacing and occupancy of the distinct depth values.
- :func:`edge_crossings`: row and column scans split into smooth runs; an edge is two neighbouring
  runs (gap <= 10 px) whose linear extrapolations differ by > 5 cm; gap pixels are invalid, or flying
  when between the two surfaces and > 2 cm from both. The band is 2 px either side of the near
  surface's end.
- :func:`invalid_fraction_by_bin`: dropout binned by a per-pixel quantity (incidence, image radius).

Depth images are (H, W) uint16 millimetres with 0 = no reading, as in an RGBD frame folder.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from goatlab.capture.cameras import Intrinsics


@dataclasses.dataclass(frozen=True)
class PatchNoise:
    """Noise of plane patches.

    Attributes:
        std_mm: median over patches of the residual std, mm (NaN without patches).
        lag1: correlation of horizontally and vertically adjacent residuals, pooled over patches.
        patches: number of fully valid patches used.
    """

    std_mm: float
    lag1: float
    patches: int


def patch_noise(
    depth_mm: np.ndarray, intrinsics: Intrinsics, region: np.ndarray | None = None, patch: int = 7
) -> PatchNoise:
    """Plane-fit noise of non-overlapping ``patch`` x ``patch`` tiles that are fully valid (and inside ``region``).

    Each tile is fitted with 1/z = a u' + b v' + c (u', v' the ray coordinates), the exact form of a
    plane; residuals are z minus the fit.

    Args:
        depth_mm: (H, W) uint16 depth, mm, 0 = none.
        intrinsics: the camera's (for the ray coordinates).
        region: optional (H, W) bool; tiles must lie wholly inside it (e.g. one planar surface).
    """
    h, w = depth_mm.shape
    ny, nx = h // patch, w // patch
    z = depth_mm[: ny * patch, : nx * patch].astype(np.float64)
    ok = z > 0
    if region is not None:
        ok &= region[: ny * patch, : nx * patch]
    tiles = z.reshape(ny, patch, nx, patch).transpose(0, 2, 1, 3).reshape(-1, patch, patch)
    full = ok.reshape(ny, patch, nx, patch).transpose(0, 2, 1, 3).reshape(-1, patch * patch).all(axis=1)
    tiles = tiles[full]
    if len(tiles) == 0:
        return PatchNoise(float("nan"), float("nan"), 0)
    # The ray coordinates are affine in the pixel offsets within a tile, so one design matrix serves all.
    dv, du = np.mgrid[:patch, :patch]
    design = np.stack([du.ravel() / intrinsics.fx, dv.ravel() / intrinsics.fy, np.ones(patch * patch)], axis=1)
    inv_z = 1.0 / tiles.reshape(len(tiles), -1)
    coef = np.linalg.lstsq(design, inv_z.T, rcond=None)[0]
    resid = (tiles.reshape(len(tiles), -1) - 1.0 / (design @ coef).T).reshape(-1, patch, patch)
    std = resid.reshape(len(tiles), -1).std(axis=1)
    pairs = np.concatenate([(resid[:, :, 1:] * resid[:, :, :-1]).ravel(), (resid[:, 1:] * resid[:, :-1]).ravel()])
    lag1 = float(pairs.mean() / np.mean(resid**2)) if np.any(resid) else float("nan")
    return PatchNoise(float(np.median(std)), lag1, len(tiles))


def quantisation(depth_mm: np.ndarray, region: np.ndarray | None = None) -> tuple[float, float]:
    """Spacing and occupancy of the distinct depth values between the 5th and 95th percentiles.

    Returns:
        (step_mm, occupancy): the most common spacing of neighbouring distinct values, mm, and the
        fraction of the grid ``min + k step`` in that span that occurs.
    """
    values = depth_mm[(depth_mm > 0) & (region if region is not None else True)].astype(np.int64)
    lo, hi = np.percentile(values, [5, 95])
    distinct = np.unique(values[(values >= lo) & (values <= hi)])
    if len(distinct) < 2:
        return float("nan"), float("nan")
    gaps, counts = np.unique(np.diff(distinct), return_counts=True)
    step = int(gaps[np.argmax(counts)])
    return float(step), len(distinct) / ((distinct[-1] - distinct[0]) // step + 1)


@dataclasses.dataclass(frozen=True)
class EdgeStats:
    """Depth-edge crossings of row and column scans.

    Attributes:
        crossings: number of edge crossings (near surface at least ``min_near_m`` away).
        gaps: (crossings,) int, pixels between the two surfaces' runs (invalid or flying).
        flying: (crossings,) int, flying pixels in each gap.
        flying_offsets: (total flying,) int, each flying pixel's distance from the near surface's run, px.
        band_pixels, band_invalid, band_flying: pixel counts in the bands (2 px either side of the near
            surface's end).
    """

    crossings: int
    gaps: np.ndarray
    flying: np.ndarray
    flying_offsets: np.ndarray
    band_pixels: int
    band_invalid: int
    band_flying: int

    @property
    def flying_fraction(self) -> float:
        """Fraction of crossings with at least one flying pixel."""
        return float(np.mean(self.flying > 0)) if self.crossings else float("nan")

    @property
    def band_invalid_fraction(self) -> float:
        """Fraction of band pixels without a reading."""
        return self.band_invalid / self.band_pixels if self.band_pixels else float("nan")

    @property
    def band_flying_fraction(self) -> float:
        """Fraction of band pixels that are flying."""
        return self.band_flying / self.band_pixels if self.band_pixels else float("nan")


@dataclasses.dataclass(frozen=True)
class EdgeCriteria:
    """What :func:`edge_crossings` counts as a depth edge (see the module docstring).

    Attributes:
        jump_m: the two runs' extrapolations to the gap's middle must differ by more than this, metres.
        max_gap_px: the most pixels between the two runs.
        run_step_m: a run breaks where neighbours differ by more than this, metres.
        min_run_px: shorter runs are not surfaces (they are gap pixels: flying or noise).
        flying_margin_m: a gap pixel is flying if it lies between the surfaces, this far from both, metres.
        min_near_m: crossings whose near surface is nearer are left out (the stats split them off), metres.
        band_px: band half-width, pixels.
    """

    jump_m: float = 0.05
    max_gap_px: int = 10
    run_step_m: float = 0.02
    min_run_px: int = 3
    flying_margin_m: float = 0.02
    min_near_m: float = 0.5
    band_px: int = 2


def edge_crossings(depth_mm: np.ndarray, criteria: EdgeCriteria = EdgeCriteria()) -> EdgeStats:
    """Find depth-edge crossings along every row and column (see the module docstring).

    Args:
        depth_mm: (H, W) uint16 depth, mm, 0 = none.
        criteria: what counts as an edge (default: the stats' own, as measured on the real sensor).
    """
    c = criteria
    z = depth_mm.astype(np.float64) * 1e-3
    gaps: list[int] = []
    flying: list[int] = []
    offsets: list[int] = []
    band = np.zeros(3, dtype=np.int64)  # pixels, invalid, flying
    for line in (*z, *z.T):
        runs = _runs(line, c.run_step_m, c.min_run_px)
        for (s0, e0), (s1, e1) in zip(runs, runs[1:]):
            if s1 - e0 - 1 > c.max_gap_px:
                continue
            mid = np.array([(e0 + s1) / 2.0])
            a_mid = _extrapolate(line, s0, e0, mid, from_end=True)[0]
            b_mid = _extrapolate(line, s1, e1, mid, from_end=False)[0]
            if abs(a_mid - b_mid) <= c.jump_m or min(a_mid, b_mid) < c.min_near_m:
                continue
            pos = np.arange(e0 + 1, s1)
            za = _extrapolate(line, s0, e0, pos, from_end=True)
            zb = _extrapolate(line, s1, e1, pos, from_end=False)
            g = line[pos]
            between = (g > np.minimum(za, zb) + c.flying_margin_m) & (g < np.maximum(za, zb) - c.flying_margin_m)
            fly = pos[(g > 0) & between]
            near_left = a_mid < b_mid
            gaps.append(len(pos))
            flying.append(len(fly))
            offsets.extend((fly - e0) if near_left else (s1 - fly))
            # The band: band_px pixels at the near run's end and band_px beyond it.
            lo = e0 - c.band_px + 1 if near_left else s1 - c.band_px
            window = np.arange(lo, lo + 2 * c.band_px)
            band += [len(window), int(np.sum(line[window] == 0)), int(np.isin(window, fly).sum())]
    return EdgeStats(len(gaps), np.array(gaps, dtype=int), np.array(flying, dtype=int),
                     np.array(offsets, dtype=int), int(band[0]), int(band[1]), int(band[2]))  # fmt: skip


def _runs(line: np.ndarray, run_step_m: float, min_run_px: int) -> list[tuple[int, int]]:
    """(start, end) inclusive of each smooth run of valid pixels at least ``min_run_px`` long."""
    valid = line > 0
    breaks = ~valid[1:] | ~valid[:-1] | (np.abs(np.diff(line)) > run_step_m)
    starts = np.concatenate([[0], np.flatnonzero(breaks) + 1])
    ends = np.concatenate([np.flatnonzero(breaks), [len(line) - 1]])
    return [(int(s), int(e)) for s, e in zip(starts, ends) if valid[s] and e - s + 1 >= min_run_px]


def _extrapolate(line: np.ndarray, start: int, end: int, at: np.ndarray, from_end: bool) -> np.ndarray:
    """Linear extrapolation of a run from its last (or first) three pixels to positions ``at``."""
    idx = np.arange(end - 2, end + 1) if from_end else np.arange(start, start + 3)
    slope, icpt = np.polyfit(idx, line[idx], 1)
    return slope * at + icpt


def invalid_fraction_by_bin(
    depth_mm: np.ndarray, values: np.ndarray, bins: np.ndarray, region: np.ndarray | None = None
) -> np.ndarray:
    """Fraction of pixels without a reading, per bin of a per-pixel quantity.

    Args:
        depth_mm: (H, W) uint16 depth, mm, 0 = none.
        values: (H, W) float, e.g. the incidence angle in degrees or the image radius.
        bins: (B + 1,) bin edges.
        region: optional (H, W) bool, the pixels to count (e.g. one surface, inside the FOV).

    Returns:
        (B,) float, NaN for empty bins.
    """
    sel = np.isfinite(values) & (region if region is not None else True)
    idx = np.digitize(values[sel], bins) - 1
    inside = (idx >= 0) & (idx < len(bins) - 1)
    idx = idx[inside]
    invalid = (depth_mm[sel] == 0)[inside]
    total = np.bincount(idx, minlength=len(bins) - 1).astype(np.float64)
    bad = np.bincount(idx, weights=invalid, minlength=len(bins) - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, bad / total, np.nan)
