"""Drawing helpers of the live view and the studio: measurements in 3D and in tables, error heat maps.

- :class:`MeasureOverlay`: the segments of :func:`goatlab.measure.overlay.measurement_segments` as
  coloured lines with a label in centimetres each, moved in place at each redraw;
- :func:`measurement_table`: a markdown table of measurements (mm in, cm shown);
- :func:`error_colors`, :func:`color_bar` and :func:`color_bar_legend`: a blue-to-red scale of
  distances, its image and its ticks;
- :func:`padded_box`: a box to aim the browsers' cameras at that leaves room for the panel.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import viser

from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.measure.overlay import MeasureSegments
from goatlab.ui.common import ramp_colors

SHORT_NAMES = {"body_length": "BL", "body_height": "BH", "hip_height": "HH", "chest_width": "CW",
               "hip_width": "HW", "chest_girth": "CG"}  # fmt: skip
LONG_NAMES = {"body_length": "body length", "body_height": "withers height", "hip_height": "hip height",
              "chest_width": "chest width", "hip_width": "hip width", "chest_girth": "chest girth"}  # fmt: skip
MEASURE_COLORS = {"body_length": (230, 60, 40), "body_height": (40, 110, 230), "hip_height": (20, 160, 200),
                  "chest_width": (240, 160, 0), "hip_width": (150, 70, 200), "chest_girth": (30, 170, 70)}  # fmt: skip
LINE_PX = 3.0
VIEW_PAD = 0.2  # of the extent, on each side: the control panel covers the right of the view
# Where a label sits against its point: heights above their stick, body length above the trunk's
# middle, the widths below theirs, the girth below its ring.
_LABEL_ANCHORS = {"body_length": "bottom-center", "body_height": "bottom-center", "hip_height": "bottom-center",
                  "chest_width": "top-center", "hip_width": "top-center", "chest_girth": "top-center"}  # fmt: skip

# The error scale: blue (0) through cyan, pale yellow and orange to red (the scale's top and above).
_ERROR_STOPS = np.array([[0.19, 0.31, 0.78], [0.25, 0.72, 0.88], [0.97, 0.95, 0.70], [0.98, 0.60, 0.20],
                         [0.80, 0.10, 0.10]])  # fmt: skip


class MeasureOverlay:
    """The measures drawn under one scene node (``/camera/measures``): each as lines in its colour
    with a label ``"BL 78.7 cm"``. A redraw moves the nodes already there instead of adding them
    again: a live view redraws at every fit, and adding the twelve nodes took 4.6 ms where moving
    them takes 0.3 (a viser server with no browser, this machine).

    Attributes:
        nodes: each measure drawn, its (lines, label) scene handles.
    """

    def __init__(self, scene: viser.SceneApi, name: str) -> None:
        self.scene, self.name = scene, name
        self.nodes: dict[str, tuple[viser.LineSegmentsHandle, viser.LabelHandle]] = {}

    def draw(self, segments: Mapping[str, MeasureSegments], values_mm: Mapping[str, float]) -> None:
        """Draw ``segments`` (key -> segments in the parent's frame, metres) labelled with
        ``values_mm`` (key -> the rest-pose measurement, mm); measures not in ``segments`` are taken away."""
        for key, seg in segments.items():
            points = seg.segments.astype(np.float32)
            text = f"{SHORT_NAMES[key]} {values_mm[key] / 10:.1f} cm"
            if key not in self.nodes:
                self.nodes[key] = (
                    self.scene.add_line_segments(f"{self.name}/{key}", points, MEASURE_COLORS[key], thickness=LINE_PX,
                                                 thickness_units="screen"),
                    self.scene.add_label(f"{self.name}/{key}_label", text, position=tuple(seg.label_at),
                                         anchor=_LABEL_ANCHORS[key], font_screen_scale=0.9),
                )  # fmt: skip
                continue
            lines, label = self.nodes[key]
            lines.points = points
            label.position = tuple(seg.label_at)
            if label.text != text:
                label.text = text
        for key in [k for k in self.nodes if k not in segments]:
            self._remove(key)

    def remove(self) -> None:
        """Take every measure away."""
        for key in list(self.nodes):
            self._remove(key)

    def _remove(self, key: str) -> None:
        for node in self.nodes.pop(key):
            node.remove()


def measurement_table(
    columns: Mapping[str, Mapping[str, float]], note: str = "", std: Mapping[str, Mapping[str, float]] | None = None
) -> str:
    """Markdown: one row per measure, one column per entry of ``columns`` (heading -> key -> mm), in cm.

    ``std`` (heading -> key -> mm) adds ``± s`` to that column's cells. Missing or non-finite values
    show as a dash; ``note`` goes under the table.
    """
    std = std or {}
    head = "| measure (cm) | " + " | ".join(columns) + " |\n|---|" + "---:|" * len(columns) + "\n"

    def cell(heading: str, key: str) -> str:
        v, s = columns[heading].get(key), std.get(heading, {}).get(key)
        if v is None or not np.isfinite(v):
            return "-"
        return f"{v / 10:.1f}" + (f" ± {s / 10:.1f}" if s is not None and np.isfinite(s) else "")

    rows = "".join(f"| {LONG_NAMES[k]} ({SHORT_NAMES[k]}) | " + " | ".join(cell(h, k) for h in columns) + " |\n"
                   for k in MEASUREMENT_KEYS)  # fmt: skip
    return head + rows + (f"\n{note}" if note else "")


def error_colors(values: np.ndarray, top: float) -> np.ndarray:
    """(N, 3) uint8 colours of distances: blue at 0 to red at ``top`` and above.

    Args:
        values: (N,) float, distances (any unit, the same as ``top``); NaN shows as the top colour.
        top: the distance shown red (> 0).
    """
    return ramp_colors(np.nan_to_num(np.asarray(values, np.float64) / top, nan=1.0), _ERROR_STOPS)


def color_bar(width: int = 256, height: int = 18) -> np.ndarray:
    """(height, width, 3) uint8 image of :func:`error_colors` from 0 (left) to the top (right)."""
    row = error_colors(np.linspace(0.0, 1.0, width), 1.0)
    return np.ascontiguousarray(np.broadcast_to(row[None], (height, width, 3)))


def color_bar_legend(top_mm: float, ticks: Sequence[float] = (0.0, 0.25, 0.5, 0.75, 1.0)) -> str:
    """Markdown under :func:`color_bar`: the distances at ``ticks`` (fractions of ``top_mm``)."""
    marks = " · ".join(f"{t * top_mm:.0f}" for t in ticks)
    return f"{marks} mm (blue: on the scan; red: {top_mm:.0f} mm or more off it)"


def padded_box(points: np.ndarray, pad: float = VIEW_PAD) -> tuple[np.ndarray, np.ndarray]:
    """The corners (lo, hi) of the box of ``points`` (N, 3) grown by ``pad`` of its extent on each side,
    for :func:`goatlab.ui.common.look_at_box`: the goat fills the view less and stays clear of the panel."""
    lo, hi = np.min(points, axis=0), np.max(points, axis=0)
    grow = pad * (hi - lo)
    return lo - grow, hi + grow
