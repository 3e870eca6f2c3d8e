"""Headless pictures of goats (PyVista off-screen): template views, posed rigs, measurements.

Used by the docs, the demo and the benchmarks; no window is opened.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

# Camera directions in the model frame (+Z up, +X head, +Y left): from where the camera looks.
VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "side": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),  # the goat's right side, head to the right
    "left": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "front": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "rear": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "top": ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
    "three_quarter": ((0.8, -1.0, 0.55), (0.0, 0.0, 1.0)),
    "rear_quarter": ((-0.9, -0.8, 0.3), (0.0, 0.0, 1.0)),
    "below": ((0.25, -0.45, -1.0), (0.0, 0.0, 1.0)),
}


@dataclasses.dataclass
class Overlay:
    """Things drawn over the mesh: points (P, 3), segments (S, 2, 3), labels at points."""

    points: np.ndarray | None = None
    point_color: str = "red"
    segments: np.ndarray | None = None
    segment_color: str = "black"
    labels: Sequence[str] | None = None
    label_points: np.ndarray | None = None


def render(
    vertices: np.ndarray,
    faces: np.ndarray,
    path: str | os.PathLike,
    view: str = "side",
    overlays: Sequence[Overlay] = (),
    size: tuple[int, int] = (900, 700),
    opacity: float = 1.0,
    title: str | None = None,
    ground: bool = True,
    colors: np.ndarray | None = None,
) -> Path:
    """Render a mesh to a PNG.

    Args:
        vertices: (N, 3) metres, model frame.
        faces: (F, 3) int.
        path: output PNG.
        view: a key of :data:`VIEWS`.
        overlays: points, skeleton segments, labels.
        size: image (width, height) in pixels.
        opacity: mesh opacity (lower it to show the skeleton inside).
        title: text in the top-left corner.
        ground: draw the ground plane z = 0.
        colors: optional (N, 3) per-vertex RGB in [0, 1].
    """
    import pyvista as pv

    with pv.vtk_verbosity("off"):  # VTK logs its missing X server, though it draws off screen
        pv.OFF_SCREEN = True
        pl = pv.Plotter(off_screen=True, window_size=list(size))
        pl.set_background("white")
        f = np.hstack([np.full((len(faces), 1), 3), faces]).astype(np.int64)
        mesh = pv.PolyData(np.asarray(vertices, dtype=np.float64), f)
        if colors is not None:
            mesh.point_data["rgb"] = (np.clip(colors, 0, 1) * 255).astype(np.uint8)
            pl.add_mesh(mesh, scalars="rgb", rgb=True, smooth_shading=True, opacity=opacity)
        else:
            pl.add_mesh(mesh, color=(0.96, 0.94, 0.88), smooth_shading=True, opacity=opacity, specular=0.2)
        lo, hi = vertices.min(0), vertices.max(0)
        if ground:
            c = (lo + hi) / 2
            plane = pv.Plane(center=(c[0], c[1], 0.0), direction=(0, 0, 1), i_size=(hi[0] - lo[0]) * 1.5, j_size=max(hi[1] - lo[1], 0.5) * 2.5)
            pl.add_mesh(plane, color=(0.75, 0.8, 0.7), opacity=0.6)
        for ov in overlays:
            if ov.segments is not None and len(ov.segments):
                seg = np.asarray(ov.segments, dtype=np.float64).reshape(-1, 3)
                lines = np.hstack([np.full((len(seg) // 2, 1), 2), np.arange(len(seg)).reshape(-1, 2)])
                pl.add_mesh(pv.PolyData(seg, lines=lines), color=ov.segment_color, line_width=4, render_lines_as_tubes=True)
            if ov.points is not None and len(ov.points):
                pl.add_points(np.asarray(ov.points, dtype=np.float64), color=ov.point_color, point_size=12, render_points_as_spheres=True)
            if ov.labels is not None and ov.label_points is not None:
                pl.add_point_labels(np.asarray(ov.label_points, dtype=np.float64), list(ov.labels), font_size=12, point_size=1, shape_opacity=0.6, always_visible=True)
        direction, up = VIEWS[view]
        center = (lo + hi) / 2
        dist = 3.2 * float(np.linalg.norm(hi - lo))
        pl.camera.position = tuple(center + dist * np.asarray(direction) / np.linalg.norm(direction))
        pl.camera.focal_point = tuple(center)
        pl.camera.up = up
        pl.camera.view_angle = 20.0
        pl.reset_camera_clipping_range()
        if title:
            pl.add_text(title, font_size=11, color="black")
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        pl.screenshot(str(out))
        pl.close()
        return out
