"""What a fitter returns: :class:`ModelFit`, the base of :class:`goatlab.fit.register.Registration`,
and :class:`RGBDFit`, a single-view fit (:class:`goatlab.fit.rgbd.FrameFitter`); how either becomes
a fit folder (:mod:`goatlab.fit.fit_dir`). Metres; vertices (N, 3) float."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from goatlab.capture.ground import GroundPlane
from goatlab.fit.fit_dir import FitResult, FitSource, write_fit_dir
from goatlab.fit.optimise import FitParams, StageLog
from goatlab.fit.placement import camera_pose, placement_warnings, rig_warnings
from goatlab.io.atomic import atomic_write_text
from goatlab.measure.measurements import Measurements


@dataclasses.dataclass(kw_only=True)
class ModelFit:
    """A fit of the goat model (metres).

    Subclasses add what their fitter knows besides (the initial alignment, the ground plane).
    """

    params: FitParams
    posed_vertices: np.ndarray  # (N, 3) the fitted mesh in the input's frame (the scan's, the camera's)
    rest_vertices: np.ndarray  # (N, 3) canonical rest pose, scale applied
    faces: np.ndarray  # (F, 3)
    stages: list[StageLog]
    metrics: dict[str, float]  # scan_to_mesh, mesh_to_scan, chamfer (mm), other mm and fractions
    quality: dict  # {"flag": "good" | "poor" | "failed", "reasons": [...]} (goatlab.fit.quality.grade)
    timings_s: dict[str, float]  # seconds per stage, "metrics" and "total"
    measurements: Measurements  # of rest_vertices, mm
    std: dict[str, float] = dataclasses.field(default_factory=dict)  # per-measure standard deviation, mm; {}: none
    shape_prior: str = "population"  # the shape prior fitted under (goatlab.model.pca.ShapePrior.name)
    shape_space: str | None = None  # the model's shape-space id (ModelData.shape_space_id)
    shape_cov: np.ndarray | None = None  # (K + 1, K + 1) posterior covariance of (betas, log scale); None: none

    def extra_quality(self) -> dict:
        """What this kind of fit adds to ``fit.json``'s quality besides the flag, reasons and stages."""
        return {}

    def fit_result(self, source: FitSource) -> FitResult:
        """The ``fit.json`` content; a summary of each stage's run goes under ``quality["stages"]``, the
        stages themselves with their loss histories under ``stages`` (:meth:`StageLog.to_json`)."""
        p = self.params.to_json()
        quality = {**self.quality, **self.extra_quality(), "shape_prior": self.shape_prior,
                   "stages": [s.summary() for s in self.stages]}  # fmt: skip
        return FitResult(np.asarray(p["betas"]), np.asarray(p["pose"]), np.asarray(p["transl"]), p["scale"],
                         source, self.metrics, self.timings_s, self.measurements, quality,
                         [s.to_json() for s in self.stages], self.shape_space, self.shape_cov,
                         None if "detail" not in p else np.asarray(p["detail"]))  # fmt: skip

    def write(self, out_dir: str | os.PathLike, source: FitSource) -> Path:
        """Write the fit folder of :mod:`goatlab.fit.fit_dir` (``fit.json`` last); with a ``std``,
        ``measurements.json`` beside it holds the measures with their standard deviations."""
        out = write_fit_dir(out_dir, self.fit_result(source), self.posed_vertices, self.rest_vertices, self.faces)
        if self.std:
            data = {**self.measurements.to_json_dict(), "std": self.std}
            atomic_write_text(out / "measurements.json", json.dumps(data, indent=1) + "\n")
        return out


@dataclasses.dataclass(kw_only=True)
class RGBDFit(ModelFit):
    """A fit of one RGBD frame, or of one capture of a calibrated rig's cameras (metres;
    ``posed_vertices`` in the camera frame, or the rig's world; quality graded by
    :data:`goatlab.fit.quality.FRAME_BANDS`; ``std`` the per-measure posterior standard deviation, mm,
    NaN for quick fits). ``fit.json``'s quality carries the ground plane, and for a rig the cameras used."""

    ground: GroundPlane
    centroid: np.ndarray  # (3,) mean of the frame's goat points, the fit's frame: a warm start from this
    # fit shifts by how far the next frame's goat moved from here
    heading: dict | None = None  # how a cold fit chose its heading (rgbd.Placed.summary); None: tracked
    # A rig's fit: {"cameras": the views used, "missing": camera -> why not, "setup": the set-up of
    # placement.RIG_SETUPS its cameras make (None: none), "poses": camera -> its pose about the fitted goat
    # (placement.RigCameraPose.summary), "views": camera -> its own metrics (full metrics only)}; None: one camera.
    rig: dict | None = None
    # A rig's fit: camera name -> the mean of its view's goat points (world); None: one camera.
    view_centroids: dict[str, np.ndarray] | None = None
    time_s: float | None = None  # the frame's capture time, seconds on its source's clock; None: unknown

    def extra_quality(self) -> dict:
        """The floor; one camera's pose recovered from it, and the placement benchmark's warnings
        about measuring from there (:mod:`goatlab.fit.placement`); a rig's cameras, what each saw,
        and the benchmark's warnings for that set-up."""
        ground = {"normal": self.ground.normal.tolist(), "offset": float(self.ground.offset)}
        if self.rig is not None:
            out = {"ground": ground, "rig": self.rig, "warnings": rig_warnings(self.rig)}
            if self.heading is not None:
                out["heading"] = self.heading
            return out
        pose = camera_pose(self.ground, self.posed_vertices, self.params.orient[0].detach().double().numpy())
        out = {"ground": ground, "camera": {**dataclasses.asdict(pose), "placement": pose.placement()},
               "warnings": placement_warnings(pose)}  # fmt: skip
        if self.heading is not None:
            out["heading"] = self.heading
        return out
