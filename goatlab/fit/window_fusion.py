"""Model-guided fusion of a walking goat: N consecutive captures of a calibrated rig fused into one scan
(the seed paper's DynamicFusion step; metres, the rig's world frame, floor z = 0).

A single capture misses what no camera sees at that moment (the belly, the inner legs, the udder,
what a fence rail hides); a moving goat shows some of it in the next captures, but her surface moved.
:func:`fuse_window`:

1. **Fit** each capture (:class:`goatlab.fit.rgbd.FrameFitter`): the first cold, the others tracked
   from the last (:meth:`~goatlab.fit.rgbd.FrameFitter.next_fit`: pose only, the first fit's shape
   kept, so the window has one shape; a capture tracking lost is re-placed or fitted afresh).
2. **Warp** each capture's goat points and normals (the fit's own observation of them) into the
   canonical pose, the reference capture's rest shape, by inverting that capture's fitted skinning
   (:mod:`goatlab.fit.skinning_field`).
3. **Fuse** them there, a point-based TSDF (:func:`goatlab.capture.point_tsdf.points_to_mesh`:
   open3d's volumes take depth images, and warped points have none).
4. **Pose** the canonical surface back into the reference capture (the window's middle one by
   default) through its fitted skinning.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import numpy as np
import trimesh

from goatlab.capture.point_tsdf import points_to_mesh
from goatlab.fit.result import RGBDFit
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.rig_observation import RigFrame, RigObservation
from goatlab.fit.skinning_field import skinning_field
from goatlab.io.errors import GoatlabInputError


@dataclasses.dataclass(frozen=True)
class WindowConfig:
    """How a window is fused.

    Attributes:
        voxel: the canonical field's voxel edge, metres.
        radius: points within this of a voxel vote on its distance, metres.
        min_weight: a voxel needs about this many points near it.
        reference: the capture posed back: ``"middle"`` (of the window) or ``"last"``.
    """

    voxel: float = 0.004
    radius: float = 0.012
    min_weight: float = 1.0
    reference: str = "middle"


@dataclasses.dataclass(eq=False)
class WindowCapture:
    """One capture of a window: its fit, how the fit started (``cold``, ``tracked``, ``recovered``),
    the goat points it gave, and seconds (finding the goat and fitting)."""

    name: str
    fit: RGBDFit
    start: str
    points: int
    seconds: float

    def quality(self) -> dict:
        """The fit's quality for an index: flag, chamfer (mm), start, points."""
        return {"capture": self.name, "flag": self.fit.quality["flag"], "start": self.start,
                "chamfer_mm": round(float(self.fit.metrics["chamfer"]), 3), "points": self.points}  # fmt: skip


@dataclasses.dataclass(eq=False)
class WindowFusion:
    """A window fused (:func:`fuse_window`).

    Attributes:
        canonical: the fused surface in the canonical pose (the reference fit's rest shape, model
            frame), metres.
        posed: the same surface posed as the reference capture (the rig's world), metres.
        reference: the index of the capture posed back.
        captures: each capture's fit.
        seconds: ``fit``, ``warp``, ``fuse``, ``pose`` and ``total``.
    """

    canonical: trimesh.Trimesh
    posed: trimesh.Trimesh
    reference: int
    captures: list[WindowCapture]
    seconds: dict[str, float]


def reference_index(n: int, which: str) -> int:
    """The capture of a window of ``n`` posed back: its middle (``"middle"``) or last (``"last"``)."""
    if which not in ("middle", "last"):
        raise GoatlabInputError(f"window fusion: reference must be 'middle' or 'last', got {which!r}")
    return n - 1 if which == "last" else (n - 1) // 2


def fit_window(frames: Sequence[RigFrame], fitter: FrameFitter) -> list[tuple[WindowCapture, RigObservation]]:
    """Fit each capture: the first cold, the others tracked from the last (one shape).

    Raises:
        GoatlabInputError: a capture without the goat in any camera.
    """
    out: list[tuple[WindowCapture, RigObservation]] = []
    anchor = None
    for frame in frames:
        t0 = time.perf_counter()
        last = out[-1][0].fit if out else None
        before = out[-2][0].fit if len(out) > 1 else None
        nxt = fitter.next_fit(frame, last, anchor or 0.0, before=before)
        if nxt.start == "cold":
            anchor = float(nxt.fit.metrics["chamfer"])
        obs = nxt.observation
        out.append((WindowCapture(frame.name, nxt.fit, nxt.start, len(obs.points), time.perf_counter() - t0), obs))
    return out


def fuse_window(frames: Sequence[RigFrame], fitter: FrameFitter, cfg: WindowConfig = WindowConfig()) -> WindowFusion:
    """Fuse consecutive captures of one goat into one scan (see the module docstring).

    Args:
        frames: the window's captures, in time order (their frames' masks, when they have them, are the goat).
        fitter: fits them (its model's skinning warps them).
        cfg: the field and the reference capture.

    Raises:
        GoatlabInputError: no capture, a capture without the goat, too few points for a surface.
    """
    if not frames:
        raise GoatlabInputError("window fusion: no captures given")
    ref = reference_index(len(frames), cfg.reference)
    t0 = time.perf_counter()
    fitted = fit_window(frames, fitter)
    t1 = time.perf_counter()
    rest = fitted[ref][0].fit.rest_vertices
    fields = [skinning_field(fitter.model, c.fit.params, c.fit.posed_vertices, rest) for c, _ in fitted]
    points, normals = [], []
    for field, (_, obs) in zip(fields, fitted):
        q, n = field.to_canonical(obs.points, obs.normals)
        points.append(q)
        normals.append(n)
    t2 = time.perf_counter()
    canonical = points_to_mesh(np.concatenate(points), np.concatenate(normals), cfg.voxel, cfg.radius, cfg.min_weight)
    t3 = time.perf_counter()
    posed = trimesh.Trimesh(fields[ref].to_posed(canonical.vertices), canonical.faces, process=False)
    t4 = time.perf_counter()
    seconds = {"fit": t1 - t0, "warp": t2 - t1, "fuse": t3 - t2, "pose": t4 - t3, "total": t4 - t0}
    return WindowFusion(canonical, posed, ref, [c for c, _ in fitted], seconds)
