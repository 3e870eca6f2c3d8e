"""Similarity alignment of point sets (Umeyama), the first stage of every fit."""

from __future__ import annotations

import dataclasses

import numpy as np

from goatlab import tolerances as tol
from goatlab.io.errors import GoatlabInputError


@dataclasses.dataclass(frozen=True)
class Similarity:
    """``y = scale * rotation @ x + translation`` (metres)."""

    rotation: np.ndarray  # (3, 3) proper rotation
    translation: np.ndarray  # (3,)
    scale: float

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) -> (N, 3)."""
        return self.scale * points @ self.rotation.T + self.translation

    def rms(self, src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> float:
        """Weighted RMS residual (metres) of ``apply(src)`` against ``dst``."""
        w = np.ones(len(src)) if weights is None else np.asarray(weights, float)
        r2 = ((self.apply(src) - dst) ** 2).sum(axis=1)
        return float(np.sqrt((w * r2).sum() / max(w.sum(), tol.ZERO)))


def umeyama(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None, with_scale: bool = True
) -> Similarity:
    """Least-squares similarity taking ``src`` onto ``dst`` (Umeyama 1991), with point weights.

    Args:
        src, dst: (N, 3) corresponding points, N >= 3 with positive weight and not collinear.
        weights: (N,) non-negative weights (e.g. 1 placed, 0.5 unsure, 0 occluded).
        with_scale: estimate the scale; else scale = 1 (a rigid transform).
    """
    src = np.asarray(src, float)
    dst = np.asarray(dst, float)
    w = np.ones(len(src)) if weights is None else np.asarray(weights, float)
    keep = w > 0
    if keep.sum() < 3:
        raise GoatlabInputError(f"rigid alignment needs at least 3 weighted points, got {int(keep.sum())}")
    src, dst, w = src[keep], dst[keep], w[keep] / w[keep].sum()
    mu_s, mu_d = w @ src, w @ dst
    xs, xd = src - mu_s, dst - mu_d
    cov = (xd * w[:, None]).T @ xs
    u, sig, vt = np.linalg.svd(cov)
    if sig[1] < tol.DEGENERATE * max(sig[0], tol.ZERO):
        raise GoatlabInputError("rigid alignment: the points are collinear, the rotation is undetermined")
    d = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        d[2] = -1.0
    rot = (u * d) @ vt
    var_s = float((w * (xs**2).sum(axis=1)).sum())
    scale = float((sig * d).sum() / var_s) if with_scale else 1.0
    return Similarity(rot, mu_d - scale * rot @ mu_s, scale)
