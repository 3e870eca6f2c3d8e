"""Where the six measurements lie on a posed goat: line segments to draw them in 3D.

The measurements are taken on the rest mesh (:mod:`goatlab.measure.goat`); a viewer wants them on
the goat it shows, posed and in the camera's or the scan's frame. The measurement keypoints are
surface points (a face and barycentric coordinates each), so they follow any mesh of the model's
topology, and are joined here as a breeder's stick or tape would join them:

- ``body_length``: shoulder point to pin bone, on each side (two segments; BL is their mean);
- ``body_height``, ``hip_height``: withers top and rump top straight down to the ground;
- ``chest_width``, ``hip_width``: the left keypoint to the right one;
- ``chest_girth``: the closed ring of the twelve girth keypoints (the tape's path; the tape girth
  itself is the hull of the chest's section in the ring's plane).

Each measure also gets a point for its label, chosen so the six labels sit apart on a side view:
heights at the top of their stick, the girth at the bottom of its ring, and the two-sided measures
(body length, the widths) on the side facing the viewer when a viewpoint is given (the middle of
the near side's body length, the near chest wall, the near hip), else at their middle.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike

from goatlab.measure.goat import model_keypoints
from goatlab.measure.measurements import GIRTH_KEYPOINT_NAMES, MEASUREMENT_KEYS
from goatlab.model.model_file import ModelData


@dataclasses.dataclass(frozen=True)
class MeasureSegments:
    """One measurement drawn in 3D, in the frame of the mesh it was taken from (metres).

    Attributes:
        key: the measurement (one of ``MEASUREMENT_KEYS``).
        segments: (S, 2, 3) float, start and end of each segment.
        label_at: (3,) float, where its label goes.
    """

    key: str
    segments: np.ndarray
    label_at: np.ndarray

    @property
    def length(self) -> float:
        """Total length of the segments, metres (a girth ring's perimeter, both sides of BL summed)."""
        return float(np.linalg.norm(self.segments[:, 1] - self.segments[:, 0], axis=1).sum())


def measurement_segments(
    model: ModelData, vertices: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0), ground_offset: float | None = None,
    viewpoint: ArrayLike | None = None,
) -> dict[str, MeasureSegments]:  # fmt: skip
    """The six measurements as segments on a mesh of the model's topology, in any pose and frame.

    Args:
        model: the model whose measurement keypoints (faces + barycentric) apply.
        vertices: (N, 3) float, the mesh, metres, any rigid frame (a camera's, a scan's, the model's).
        up: (3,) float, unit vector pointing up in that frame (a ground plane's normal; +Z in the
            model frame).
        ground_offset: the ground's height function's offset, metres: a point ``p`` stands
            ``up . p + ground_offset`` above the ground (as :class:`goatlab.capture.ground.GroundPlane`);
            None puts the ground at the mesh's lowest vertex along ``up``.
        viewpoint: (3,) float, where the goat is seen from (a camera centre: the origin of a
            camera frame), metres; the labels of BL, CW and HW go on the side nearer to it. None:
            at their middle.

    Returns:
        ``MEASUREMENT_KEYS`` order, key -> :class:`MeasureSegments`. On a rest-pose mesh in the model
        frame with ``ground_offset`` None, each segment length is its measurement (BL the mean of its
        two sides, the girth ring's perimeter a little under the ellipse girth).
    """
    v = np.asarray(vertices, dtype=np.float64)
    n = np.asarray(up, dtype=np.float64)
    n = n / np.linalg.norm(n)
    offset = -float((v @ n).min()) if ground_offset is None else float(ground_offset)
    k = model_keypoints(model, v)

    def foot(p: np.ndarray) -> np.ndarray:
        return p - (p @ n + offset) * n

    def label(left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """The point of a two-sided measure (its left and right points) that faces the viewer."""
        if viewpoint is None:
            return (left + right) / 2
        eye = np.asarray(viewpoint, dtype=np.float64)
        return left if np.linalg.norm(left - eye) <= np.linalg.norm(right - eye) else right

    sides = np.stack([[k[f"shoulder_point_{s}"], k[f"pin_{s}"]] for s in "lr"])
    ring = np.stack([k[name] for name in GIRTH_KEYPOINT_NAMES])
    out = {
        "body_length": (sides, label(sides[0].mean(axis=0), sides[1].mean(axis=0))),
        "body_height": (np.stack([[k["withers_top"], foot(k["withers_top"])]]), k["withers_top"]),
        "hip_height": (np.stack([[k["sacrum_top"], foot(k["sacrum_top"])]]), k["sacrum_top"]),
        "chest_width": (np.stack([[k["chest_l"], k["chest_r"]]]), label(k["chest_l"], k["chest_r"])),
        "hip_width": (np.stack([[k["hip_l"], k["hip_r"]]]), label(k["hip_l"], k["hip_r"])),
        "chest_girth": (np.stack([ring, np.roll(ring, -1, axis=0)], axis=1), ring[np.argmin(ring @ n)]),
    }
    return {key: MeasureSegments(key, *out[key]) for key in MEASUREMENT_KEYS}
