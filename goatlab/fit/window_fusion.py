"""Model-guided fusion of a walking goat: N captures of a calibrated rig fused into one scan
(the seed paper's DynamicFusion step; metres, the rig's world frame, floor z = 0).

A single capture misses what no camera sees at that moment (the belly, the inner legs, the udder,
what a fence rail hides); a moving goat shows some of it in the next captures, but her surface moved.
:func:`fuse_window`:

1. **Fit** each capture (:class:`goatlab.fit.rgbd.FrameFitter`): the first cold, the others tracked
   from the last (:meth:`~goatlab.fit.rgbd.FrameFitter.next_fit`: pose only, the first fit's shape
   kept, so the window has one shape; a capture tracking lost is re-placed or fitted afresh).
   A tracked fit is then refined (:data:`REFINE_ITERS` more Gauss-Newton steps of the tracking
   stage from where it stopped, kept when its chamfer is lower): tracking stops after
   :data:`goatlab.fit.stages.TRACK_ITERS` steps to keep up with a live camera, a window need not.
   With ``stride`` S every capture is fitted (tracking needs them near one another) but only every
   S-th is fused: a window spread in time shows more of the goat.
2. **Warp** each fused capture's goat points and normals (the fit's own observation of them) into the
   canonical pose, the reference capture's rest shape, by inverting that capture's fitted skinning
   (:mod:`goatlab.fit.skinning_field`); the points a bad warp took far from the model are dropped.
3. **Align** each capture there to the reference capture's points (and those aligned before it,
   nearest in time first): a smooth displacement on the model's rest vertices
   (:mod:`goatlab.fit.canonical_align`), so the fits' own errors stop blurring the fused surface.
4. **Fuse** them there, a point-based TSDF (:func:`goatlab.capture.point_tsdf.points_to_mesh`:
   open3d's volumes take depth images, and warped points have none).
5. **Pose** the canonical surface back into the reference capture (the window's middle one by
   default) through its fitted skinning.

Measured (``benchmarks/bench_model_fusion.py --goats 2``, the corridor, 30 captures/s, 2 goats'
mean, against the middle capture's true surface): the capture's depth TSDF 87.2 % complete within
10 mm, 1.10 mm mean error; N = 5 92.6 %, 0.55 mm; 5 captures of 13 (stride 3) 93.0 %, 0.74 mm.
Without the refinement and the alignment (radius 12 mm) N = 5 was 89.8 %, 1.87 mm.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Sequence

import numpy as np
import trimesh

from goatlab.capture.point_tsdf import points_to_mesh
from goatlab.fit.canonical_align import AlignConfig, align_to_reference, near_model
from goatlab.fit.result import RGBDFit
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.rig_observation import RigFrame, RigObservation
from goatlab.fit.skinning_field import skinning_field
from goatlab.io.errors import GoatlabInputError

# Gauss-Newton steps that refine a tracked fit (0: none). Measured (benchmarks/bench_model_fusion.py
# cached fits, 2 goats, 30 captures/s): the tracked fits' chamfer 4.4 -> 4.2 mm, N = 5 fused mean error
# 2.39 -> 2.09 and 1.36 -> 1.23 mm before the alignment; about 0.3 s a capture.
REFINE_ITERS = 10
REFINE_TOL = 1e-3  # ... until a step gains less than this share of the loss (not the live tracker's TRACK_TOL)


@dataclasses.dataclass(frozen=True)
class WindowConfig:
    """How a window is fused.

    Attributes:
        voxel: the canonical field's voxel edge, metres.
        radius: points within this of a voxel vote on its distance, metres (measured on one capture:
            12 mm 83 % complete, 0.52 mm mean error; 16 mm 88 %, 0.58 mm, as complete as the
            capture's depth TSDF, 87 %; 20 mm 91 %, 0.7 mm, the error growing at the edges).
        min_weight: a voxel needs about this many points near it.
        reference: the fused capture posed back: ``"middle"`` (of the window) or ``"last"``.
        stride: fuse every ``stride``-th capture from the first, fit all.
        refine_iters: Gauss-Newton steps refining each tracked fit (0: none).
        align: how each capture is aligned to the reference in the canonical pose; ``None``: not aligned.
    """

    voxel: float = 0.004
    radius: float = 0.016
    min_weight: float = 1.0
    reference: str = "middle"
    stride: int = 1
    refine_iters: int = REFINE_ITERS
    align: AlignConfig | None = AlignConfig()


@dataclasses.dataclass(eq=False)
class WindowCapture:
    """One capture of a window: its fit, how the fit started (``cold``, ``tracked``, ``recovered``),
    whether the refinement was kept (``refined``), the goat points it gave, and seconds (finding the
    goat and fitting). ``fused``: whether its points went into the scan (a strided window fits captures it
    does not fuse); ``moved_mm``, ``matched``: its alignment's median displacement (mm) and the share
    of its points matched to the reference (None: not aligned, the reference itself or not fused)."""

    name: str
    fit: RGBDFit
    start: str
    points: int
    seconds: float
    refined: bool = False
    fused: bool = True
    moved_mm: float | None = None
    matched: float | None = None

    def quality(self) -> dict:
        """The fit's quality for an index: flag, chamfer (mm), start, points, fused, alignment."""
        out = {"capture": self.name, "flag": self.fit.quality["flag"], "start": self.start,
               "chamfer_mm": round(float(self.fit.metrics["chamfer"]), 3), "points": self.points,
               "refined": self.refined, "fused": self.fused}  # fmt: skip
        if self.moved_mm is not None:
            out["aligned"] = {"moved_mm": round(self.moved_mm, 2), "matched": round(float(self.matched), 3)}
        return out


@dataclasses.dataclass(eq=False)
class WindowFusion:
    """A window fused (:func:`fuse_window`).

    Attributes:
        canonical: the fused surface in the canonical pose (the reference fit's rest shape, model
            frame), metres.
        posed: the same surface posed as the reference capture (the rig's world), metres.
        reference: the index (among ``captures``) of the capture posed back.
        captures: each capture's fit (with ``stride``, the unfused ones too).
        seconds: ``fit``, ``warp``, ``align``, ``fuse``, ``pose`` and ``total``.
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


def fused_indices(n: int, stride: int) -> list[int]:
    """The captures of a run of ``n`` that a window of ``stride`` fuses: every ``stride``-th from the first.

    Raises:
        GoatlabInputError: ``stride`` under 1.
    """
    if stride < 1:
        raise GoatlabInputError(f"window fusion: the stride must be at least 1 (every capture), got {stride}")
    return list(range(0, n, stride))


def fit_window(
    frames: Sequence[RigFrame], fitter: FrameFitter, refine_iters: int = REFINE_ITERS,
) -> list[tuple[WindowCapture, RigObservation]]:  # fmt: skip
    """Fit each capture: the first cold, the others tracked from the last (one shape), each tracked
    fit refined by ``refine_iters`` more Gauss-Newton steps (kept when its chamfer is lower).

    Raises:
        GoatlabInputError: a capture without the goat in any camera.
    """
    refiner = None
    if refine_iters > 0:
        refiner = copy.copy(fitter)  # the same subset and model, a longer tracking stage
        refiner.track = dataclasses.replace(fitter.track, name="refine", max_iters=refine_iters, tol=REFINE_TOL)
    out: list[tuple[WindowCapture, RigObservation]] = []
    anchor = None
    for frame in frames:
        t0 = time.perf_counter()
        last = out[-1][0].fit if out else None
        before = out[-2][0].fit if len(out) > 1 else None
        nxt = fitter.next_fit(frame, last, anchor or 0.0, before=before)
        fit, obs, refined = nxt.fit, nxt.observation, False
        if nxt.start == "cold":
            anchor = float(fit.metrics["chamfer"])
        elif refiner is not None:
            better = refiner.track_step(obs, fit)
            if better.metrics["chamfer"] < fit.metrics["chamfer"]:
                fit, refined = better, True
        seconds = time.perf_counter() - t0
        out.append((WindowCapture(frame.name, fit, nxt.start, len(obs.points), seconds, refined), obs))
    return out


def fuse_window(frames: Sequence[RigFrame], fitter: FrameFitter, cfg: WindowConfig = WindowConfig()) -> WindowFusion:
    """Fuse captures of one goat into one scan (see the module docstring).

    Args:
        frames: the window's captures, in time order (their frames' masks, when they have them, are
            the goat); with ``cfg.stride`` S, every S-th of them is fused (all are fitted).
        fitter: fits them (its model's skinning warps them).
        cfg: the field, the reference capture, the stride, the refinement and the alignment.

    Raises:
        GoatlabInputError: no capture, a stride under 1, a capture without the goat, too few points
            for a surface.
    """
    if not frames:
        raise GoatlabInputError("window fusion: no captures given")
    fused = fused_indices(len(frames), cfg.stride)
    ref = fused[reference_index(len(fused), cfg.reference)]
    t0 = time.perf_counter()
    fitted = fit_window(frames, fitter, cfg.refine_iters)
    t1 = time.perf_counter()
    rest = fitted[ref][0].fit.rest_vertices
    fields = {i: skinning_field(fitter.model, fitted[i][0].fit.params, fitted[i][0].fit.posed_vertices, rest)
              for i in fused}  # fmt: skip
    warped: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for i in fused:
        obs = fitted[i][1]
        q, n = fields[i].to_canonical(obs.points, obs.normals)
        keep = near_model(q, rest, cfg.align.model_mm) if cfg.align is not None and i != ref else slice(None)
        warped[i] = (q[keep], n[keep])
    t2 = time.perf_counter()
    captures = [dataclasses.replace(c, fused=i in warped) for i, (c, _) in enumerate(fitted)]
    if cfg.align is not None:  # nearest the reference in time first, each onto those before it
        done = [ref]
        for i in sorted((i for i in fused if i != ref), key=lambda i: (abs(i - ref), i)):
            target = [warped[k][0] for k in done], [warped[k][1] for k in done]
            got = align_to_reference(*warped[i], np.concatenate(target[0]), np.concatenate(target[1]), rest, cfg.align)
            warped[i] = (got.points, warped[i][1])
            captures[i] = dataclasses.replace(captures[i], moved_mm=got.moved_mm, matched=got.matched)
            done.append(i)
    t3 = time.perf_counter()
    points = np.concatenate([warped[i][0] for i in fused])
    normals = np.concatenate([warped[i][1] for i in fused])
    canonical = points_to_mesh(points, normals, cfg.voxel, cfg.radius, cfg.min_weight)
    t4 = time.perf_counter()
    posed = trimesh.Trimesh(fields[ref].to_posed(canonical.vertices), canonical.faces, process=False)
    t5 = time.perf_counter()
    seconds = {"fit": t1 - t0, "warp": t2 - t1, "align": t3 - t2, "fuse": t4 - t3, "pose": t5 - t4, "total": t5 - t0}
    return WindowFusion(canonical, posed, ref, captures, seconds)
