"""Where a single-view fit starts: the goat's heading guessed from its outline and the mean goat
placed there for a cold fit; a last fit moved on to the next frame, or turned, for a tracking step
(the fit's frame, metres: a single view's camera frame, a rig's world; directions (3,) float unit).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from torch import Tensor

from goatlab import tolerances as tol
from goatlab.fit.optimise import FitParams
from goatlab.fit.result import RGBDFit
from goatlab.fit.rig_observation import AnyObservation, RigObservation
from goatlab.fit.rigid import Similarity
from goatlab.fit.subset import SubsetGoat
from goatlab.model.goat_model import GoatModel


def main_axis(obs: AnyObservation) -> np.ndarray:
    """(3,) unit, horizontal (in the ground plane), camera frame: the main axis of the goat's points
    seen from above (their first principal direction), of arbitrary sign."""
    up = obs.ground.normal
    flat = obs.points - np.outer(obs.ground.height(obs.points), up)
    axis = np.linalg.svd(flat - flat.mean(axis=0), full_matrices=False)[2][0]
    axis = axis - (axis @ up) * up
    return axis / np.linalg.norm(axis)


LEG_FRACTION = 0.3  # points lower than this share of the goat's height (95th percentile) are legs
END_QUANTILE = 0.02  # the extent of the body and of the legs along the axis, robust to stray points
# The head's overhang past the forelegs beats the rump's past the hind legs by this much at least,
# or the fast placement also tries the other way round. On the benchmark's 84 cold goat frames (see
# goatlab.fit.rgbd.PLACE_LOSS_SUSPECT) the guessed end was the eight-heading search's in 83; the larger overhang less
# the smaller was 0.01-0.45 m, median 0.25 m, under 0.08 m in 4 frames.
OVERHANG_MARGIN_M = 0.08


@dataclasses.dataclass(frozen=True)
class HeadingGuess:
    """Which way along the main axis the goat faces, from its outline (metres, camera frame).

    The head and neck reach well past the forelegs, the rump only a little past the hind legs: the
    end of the axis whose body overhangs its legs more is the head's.

    Attributes:
        axis: (3,) unit, horizontal: the main axis (:func:`main_axis`) turned toward the guessed head.
        overhang_m: how far the body reaches past the legs at the guessed head end and at the other.
    """

    axis: np.ndarray
    overhang_m: tuple[float, float]

    @property
    def margin_m(self) -> float:
        """The head end's overhang less the tail end's."""
        return self.overhang_m[0] - self.overhang_m[1]

    @property
    def confident(self) -> bool:
        """The ends differ by :data:`OVERHANG_MARGIN_M` or more."""
        return self.margin_m >= OVERHANG_MARGIN_M


def guess_heading(obs: AnyObservation) -> HeadingGuess:
    """The goat's facing along its main axis, from how far the body overhangs the legs at each end
    (:class:`HeadingGuess`). A view with too few leg points (legs hidden) gives a zero margin: not
    confident."""
    axis = main_axis(obs)
    h = obs.ground.height(obs.points)
    s = (obs.points - obs.points.mean(axis=0)) @ axis
    legs = h < LEG_FRACTION * np.quantile(h, 0.95)
    if legs.sum() < 20:
        return HeadingGuess(axis, (0.0, 0.0))
    lo, hi = np.quantile(s, [END_QUANTILE, 1 - END_QUANTILE])
    legs_lo, legs_hi = np.quantile(s[legs], [END_QUANTILE, 1 - END_QUANTILE])
    ahead, behind = float(hi - legs_hi), float(legs_lo - lo)
    return HeadingGuess(axis, (ahead, behind)) if ahead >= behind else HeadingGuess(-axis, (behind, ahead))


def initial_params(
    model: GoatModel, obs: AnyObservation, heading_deg: float, axis: np.ndarray | None = None, detail: bool = False,
) -> FitParams:  # fmt: skip
    """The mean goat standing on the ground plane, its head turned ``heading_deg`` from ``axis``
    ((3,) unit, horizontal; default the points' main axis, :func:`main_axis`), its body centre half a
    body width behind the seen surface's centre, away from the camera; ``detail``: with the model's
    detail coefficients (zero) for a detail stage to fit (:meth:`FitParams.zeros`)."""
    up = obs.ground.normal
    pts = obs.points
    flat = pts - np.outer(obs.ground.height(pts), up)
    axis = main_axis(obs) if axis is None else axis
    a = np.radians(heading_deg)
    x = np.cos(a) * axis + np.sin(a) * np.cross(up, axis)
    y = np.cross(up, x)
    rot = np.stack([x, y, up], axis=1)  # model -> camera
    v = model.data.v_template.astype(float)
    toward = flat.mean(axis=0) - obs.eye
    toward -= (toward @ up) * up  # horizontal, camera -> goat
    target = flat.mean(axis=0) + 0.11 * toward / max(np.linalg.norm(toward), tol.DEGENERATE)
    anchor = np.array([0.5 * (v[:, 0].min() + v[:, 0].max()), 0.0, v[:, 2].min()])
    return FitParams.from_similarity(model, Similarity(rot, target - rot @ anchor, 1.0), detail)


MOTION_CARRY = 1.0  # the share of the last frame-to-frame pose change a tracking step is started ahead by
# A prediction goes at most this many of the last fit-to-fit intervals ahead: a live view that
# dropped frames extrapolates the walk that far, and no farther after a long stall.
MAX_LEAD = 4.0


def lead(last: RGBDFit, before: RGBDFit | None, now_s: float | None) -> float:
    """How many of the intervals between ``before``'s frame and ``last``'s have passed from ``last``'s
    to now (``now_s``, the new frame's capture time, seconds on the source's clock), capped at
    :data:`MAX_LEAD`: a live view that dropped frames predicts the goat that much farther. 1 (a frame
    each) where a time is unknown or the interval is not positive; 0 without ``before`` (no motion known)."""
    if before is None:
        return 0.0
    if now_s is None or last.time_s is None or before.time_s is None:
        return 1.0
    interval = last.time_s - before.time_s
    if interval <= 0 or now_s < last.time_s:
        return 1.0
    return float(min((now_s - last.time_s) / interval, MAX_LEAD))


def ahead(last: RGBDFit, before: RGBDFit | None, lead_frames: float) -> RGBDFit:
    """``last`` moved on by ``lead_frames`` less one times her root's move since ``before`` (metres,
    the fit's frame): where the tracking window (:func:`goatlab.fit.observation.observe_tracked`) is
    drawn round. At a steady pace (one frame in three or four fitted, live) the lead is about one and
    the window stays round the last fit, its margins taking the goat's move; a frame that comes later
    than that (a slow fit, a stall) moves it by the extra intervals. ``last`` itself without a move.

    A single camera's move keeps only its part across the line of sight (to ``last``'s points'
    centroid): the window's depth is wide (:data:`goatlab.fit.observation.TRACK_WINDOW_M`), and a
    fit's drift in depth (what one view sees least) would otherwise carry the window with it.
    Measured: on the benchmark's four synthetic walks fitted every frame, 7.1 mm against the true
    surface with the whole move, 6.5 with its part across, 6.0 without any; the window moved by the
    whole predicted move at every fit, the live app on the 2-second walk fitted 4.7-5.4 frames a
    second, 71-85 % tracked, against 6.4-7.8 and 85-90 % this way (30-second runs, quiet 2-core
    machine), though on the benchmark's walks fitted every third frame it was re-placed once in 40
    frames instead of 5 times."""
    if before is None or lead_frames <= 1:
        return last
    move = (lead_frames - 1) * (last.params.transl[0] - before.params.transl[0]).detach().double().numpy()
    if last.rig is None:
        ray = last.centroid / max(float(np.linalg.norm(last.centroid)), tol.DEGENERATE)
        move = move - (move @ ray) * ray
    return dataclasses.replace(last, posed_vertices=last.posed_vertices + move)


def warm_start(init: RGBDFit | FitParams, obs: AnyObservation, before: RGBDFit | None = None,
               lead_frames: float = 1.0) -> FitParams:  # fmt: skip
    """A copy of the parameters to start a tracking step from: a last fit's, translated by how far the
    goat's points moved since its frame (a rig's: by how far each camera's own points moved, over the
    cameras both frames have), and, given the fit ``before`` it, its joints turned on by
    :data:`MOTION_CARRY` of the change between the two for each of ``lead_frames`` intervals
    (:func:`lead`: a walking goat's legs swing on); given parameters as they are."""
    if isinstance(init, FitParams):
        return init.copy()
    params = init.params.copy()
    shift = obs.points.mean(axis=0) - init.centroid
    if isinstance(obs, RigObservation) and init.view_centroids:
        now = obs.centroids()
        shared = [n for n in now if n in init.view_centroids]
        if shared:  # each camera's own points: a camera dropping out or back does not move the goat
            shift = np.mean([now[n] - init.view_centroids[n] for n in shared], axis=0)
    params.transl += torch.as_tensor(shift, dtype=params.transl.dtype)
    if before is not None and MOTION_CARRY:
        params.pose += MOTION_CARRY * lead_frames * (init.params.pose - before.params.pose)
    return params


def turned(params: FitParams, up: np.ndarray, degrees: float, goat: SubsetGoat) -> FitParams:
    """A copy of ``params`` turned by ``degrees`` about the axis ``up`` (unit, camera frame) through
    the posed subset's centroid (the goat turned where it stands)."""
    p = params.copy()
    if not degrees:
        return p

    def centroid(q: FitParams) -> Tensor:
        with torch.no_grad():
            detail = q.detail if q.uses_detail() else None
            return goat(q.betas, q.full_pose(), q.transl, q.scale(), detail).vertices[0].mean(dim=0)

    before = centroid(p)
    turn = Rotation.from_rotvec(np.radians(degrees) * np.asarray(up, float))
    orient = turn * Rotation.from_rotvec(p.orient[0].double().numpy())
    p.orient[0] = torch.as_tensor(orient.as_rotvec(), dtype=p.orient.dtype)
    p.transl += before - centroid(p)
    return p
