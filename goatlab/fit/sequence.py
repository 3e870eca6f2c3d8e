"""Fitting a sequence of frames: warm-started tracking and a robust aggregate of the measurements.

A walking goat gives thirty frames a second; each frame starts from the last fit (one short stage),
and a frame whose fit fails, or that shows no goat, sends the next one back to a cold fit. The
measurements of the frames that fitted well are combined per measure by a median after rejecting
outliers (more than 3 scaled MADs away).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Iterator, Sequence

import numpy as np

from goatlab.capture.frames import RGBDFrame
from goatlab.fit.rgbd import FrameFitter, RGBDFit, observe, observe_tracked
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.measurements import MEASUREMENT_KEYS

MAD_TO_STD = 1.4826


@dataclasses.dataclass
class Aggregate:
    """Measurements over a sequence (mm): robust values, their standard errors, and the frame counts."""

    values: dict[str, float]
    std: dict[str, float]  # standard error of each value: scaled MAD / sqrt(n), floored by the frames' own std
    spread: dict[str, float]  # frame-to-frame scaled MAD
    outliers: dict[str, int]  # frames left out of each measure as outliers
    frames_used: int  # frames whose fit did not fail
    frames_rejected: int  # frames whose fit failed

    def to_json_dict(self) -> dict:
        return {"format": "goatlab.measurements/1", "units": "mm", **self.values, "std": self.std,
                "spread": self.spread, "outliers": self.outliers, "frames_used": self.frames_used,
                "frames_rejected": self.frames_rejected}  # fmt: skip


def aggregate_measurements(fits: Sequence[RGBDFit]) -> Aggregate:
    """Combine the measurements of a sequence's fits (failed fits are left out).

    Raises:
        GoatlabInputError: no fit in the sequence is usable.
    """
    good = [f for f in fits if f.quality.get("flag") != "failed"]
    if not good:
        raise GoatlabInputError(f"none of the {len(fits)} frames gave a usable fit: no measurement")
    values, std, spread, outliers = {}, {}, {}, {}
    for key in MEASUREMENT_KEYS:
        x = np.array([getattr(f.measurements, key) for f in good])
        med = float(np.median(x))
        mad = MAD_TO_STD * float(np.median(np.abs(x - med)))
        keep = np.abs(x - med) <= max(3 * mad, 1e-9) if mad > 0 else np.ones(len(x), bool)
        outliers[key] = int((~keep).sum())
        values[key] = float(np.median(x[keep]))
        own = np.array([f.std.get(key, np.nan) for f in good])[keep]
        own_floor = float(np.nanmedian(own) / np.sqrt(keep.sum())) if np.isfinite(own).any() else 0.0
        spread[key] = mad
        std[key] = max(mad / np.sqrt(keep.sum()), own_floor)
    return Aggregate(values, std, spread, outliers, len(good), len(fits) - len(good))


@dataclasses.dataclass
class FrameOutcome:
    """One frame of a sequence: its fit, or why it has none."""

    name: str
    fit: RGBDFit | None
    error: str | None
    warm: bool


def fit_frames(
    frames: Iterable[tuple[str, RGBDFrame]], fitter: FrameFitter,
    keypoints: Callable[[RGBDFrame], object] | None = None,
) -> Iterator[FrameOutcome]:  # fmt: skip
    """Fit named frames in order, each warm-started from the last good fit.

    Args:
        frames: ``(name, frame)`` pairs.
        fitter: the fitter (its model and stages).
        keypoints: optional detector ``frame -> Keypoints2D``.
    """
    last: RGBDFit | None = None
    for name, frame in frames:
        kp = keypoints(frame) if keypoints is not None else None
        try:
            obs = observe(frame, kp) if last is None else observe_tracked(frame, last, kp)
            fit = fitter.fit(obs, init=None if last is None else last.params)
        except GoatlabInputError as e:
            last = None
            yield FrameOutcome(name, None, str(e), False)
            continue
        warm = last is not None and len(fit.stages) == 1
        last = fit if fit.quality["flag"] != "failed" else None
        yield FrameOutcome(name, fit, None, warm)
