"""Single-view RGBD fitting: the goat model fitted to one depth frame, on CPU, without a renderer.

:class:`FrameFitter` fits a frame cold (placed from the heading its outline gives, then posed and
shaped: :data:`goatlab.fit.stages.RGBD_STAGES`), tracks a sequence's next frame from the last fit
(:data:`goatlab.fit.stages.TRACK_STAGE`) and re-places a goat that tracking lost. What it builds on:
the frame prepared (:mod:`goatlab.fit.observation`), the energy (:mod:`goatlab.fit.frame_terms`),
where a fit starts (:mod:`goatlab.fit.start`), the measurements' std (:mod:`goatlab.fit.uncertainty`)
and the fit's metrics (:mod:`goatlab.eval.frame_metrics`). Metres, camera frame.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from goatlab.capture.frames import RGBDFrame
from goatlab.capture.segment import SourceFault
from goatlab.eval.frame_metrics import frame_metrics, quick_frame_metrics, rig_frame_metrics, rig_quick_metrics
from goatlab.fit import uncertainty
from goatlab.fit.frame_terms import FrameTerms, subset_forward
from goatlab.fit.gauss_newton import run_gauss_newton
from goatlab.fit.losses import vertex_normals
from goatlab.fit.optimise import Callback, FitParams, StageLog, run_stage
from goatlab.fit.placement import out_of_step, recognise_setup, rig_camera_poses
from goatlab.fit.quality import FRAME_BANDS, grade
from goatlab.fit.result import RGBDFit
from goatlab.fit.rig_observation import AnyObservation, RigFrame, RigObservation, observe_frame, observe_near
from goatlab.fit.stages import HEADINGS_DEG, RECOVER_STAGE, RGBD_STAGES, TRACK_STAGE, Stage, rig_stages
from goatlab.fit.start import HeadingGuess, ahead, guess_heading, initial_params, lead, turned, warm_start
from goatlab.fit.subset import SubsetGoat, spread_vertices
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.goat import measure_model_mesh
from goatlab.measure.measurements import MEASUREMENT_KEYS, Measurements
from goatlab.model.goat_model import GoatModel
from goatlab.model.pca import ShapePrior

if TYPE_CHECKING:
    from goatlab.fit.keypoints2d import Keypoints2D

SUBSET_VERTICES = 2000
TRACK_SUBSET_VERTICES = SUBSET_VERTICES  # measured: 800 vertices were ~20 % faster a step and tracked 1 mm worse
# Recovery of a lost track (FrameFitter.recover, by goatlab.fit.stages.RECOVER_STAGE): the last good
# pose turned by each of these about the floor's normal, placed by position and heading alone.
RECOVER_TURNS_DEG = (0.0, 30.0, -30.0)
# ... the turns tried only when the unturned pose's recovery loss is over this: on the benchmark's
# synthetic walks the unturned pose won all 8 recoveries with a loss of 1.7-7.8, the turned ones
# reached 19.6-35.8.
RECOVER_LOSS_SUSPECT = 12.0


def run_frame_stage(
    goat: SubsetGoat, forward, params: FitParams, stage: Stage, terms: FrameTerms, callback: Callback | None = None
) -> StageLog:  # fmt: skip
    """One stage of a single-view fit on ``goat``'s subset, by the stage's solver (Adam:
    :func:`goatlab.fit.optimise.run_stage`; Gauss-Newton: :func:`goatlab.fit.gauss_newton.run_gauss_newton`)."""
    if stage.solver == "gauss_newton":
        return run_gauss_newton(goat, params, stage, terms, callback)
    return run_stage(forward, params, stage, terms, callback)


# The fast placement's fallbacks (FrameFitter.place), from the placing stage's loss on the benchmark's
# 84 cold goat frames (the shipped walk, in family, breeds, placements; benchmarks/bench_cold.py): from the
# right end 1.6-7.6 for adult does (up to 12.3 for kids, whom the mean goat fits worse), from the wrong
# end 12.5 or more; the wrong end's loss 1.9 times the right end's or more, but for one rear-quarter
# view (1.35 times: the eight-heading search's case). The other end is tried over PLACE_LOSS_SUSPECT;
# every heading where both ends are over PLACE_LOSS_SEARCH (no right-way placement was) or alike.
PLACE_LOSS_SUSPECT = 9.0
PLACE_LOSS_SEARCH = 15.0
AMBIGUOUS_RATIO = 1.5


@dataclasses.dataclass
class Placed:
    """What :meth:`FrameFitter.place` did: each heading's placing stage ``(log, params, heading_deg)``
    (headings relative to ``guess.axis``, or to the main axis without a guess), how the heading was
    chosen (``"outline"``: the guess alone; ``"both ends"``; ``"search"``: every heading) and why."""

    tries: list[tuple[StageLog, FitParams, float]]
    method: str
    why: str
    guess: HeadingGuess | None

    @property
    def best(self) -> tuple[StageLog, FitParams, float]:
        return min(self.tries, key=lambda t: t[0].loss)

    @property
    def log(self) -> StageLog:
        return self.best[0]

    @property
    def params(self) -> FitParams:
        return self.best[1]

    @property
    def seconds(self) -> float:
        return sum(t[0].seconds for t in self.tries)

    def summary(self) -> dict:
        """``fit.json``'s ``quality["heading"]``: the method, why, the headings tried with their
        placing losses, the one kept, and the outline's overhangs (m) when guessed."""
        out = {"method": self.method, "why": self.why, "kept_deg": self.best[2],
               "tried": [{"heading_deg": h, "loss": float(log.loss)} for log, _, h in self.tries]}  # fmt: skip
        if self.guess is not None:
            out["overhang_m"] = [round(x, 4) for x in self.guess.overhang_m]
        return out


DRIFT_FACTOR, DRIFT_MARGIN_MM = 1.3, 3.0  # a tracked fit this far past the last cold fit's chamfer has drifted


# A re-placement in the whole frame is refitted cold only past this margin over the last cold fit's
# chamfer: a cold fit takes seconds, in which a live goat walks on as far as the sample walk is long,
# and where a re-placement reads 8-15 mm (her far end out of view, a stride the tracking pose lags) a
# cold fit of the same frame read about the same (the app on the 2-second walk: 13.5 against 14.6 mm).
RECOVERY_MARGIN_MM = 10.0


def lost(fit: RGBDFit, anchor_mm: float, recovery: bool = False) -> bool:
    """Whether a tracked fit lost the goat: failed, or drifted past :data:`DRIFT_FACTOR` times (and
    :data:`DRIFT_MARGIN_MM` more than) ``anchor_mm``, the chamfer of the last cold fit; a
    ``recovery`` past :data:`RECOVERY_MARGIN_MM` more."""
    chamfer = fit.metrics["chamfer"]
    margin = RECOVERY_MARGIN_MM if recovery else DRIFT_MARGIN_MM
    return fit.quality["flag"] == "failed" or chamfer > max(DRIFT_FACTOR * anchor_mm, anchor_mm + margin)


def keep_shape(
    last: RGBDFit | FitParams, stages: Sequence[Stage], result: Callable[[Measurements | None], RGBDFit],
) -> RGBDFit:  # fmt: skip
    """``result(measurements)``, given the last fit's measurements when no stage frees the shape
    (betas, scale, detail; the measures are of the rest shape: a pose change leaves them as they
    were), else None (measure again); with the shape kept the fit keeps the last fit's std too
    (that shape's uncertainty)."""
    shape_free = any(name in ("betas", "scale", "detail") for st in stages for name in st.free)
    if shape_free or not isinstance(last, RGBDFit):
        return result(None)
    fit = result(last.measurements)
    fit.std, fit.shape_cov = dict(last.std), last.shape_cov
    return fit


@dataclasses.dataclass
class NextFit:
    """A sequence's frame fitted (:meth:`FrameFitter.next_fit`): how it started (``tracked`` from the
    last fit, ``recovered`` from it after tracking lost the goat, or ``cold``) and the seconds spent
    finding the goat in the frame (segmentation; the fit's own ``timings_s`` hold the rest)."""

    fit: RGBDFit
    observation: AnyObservation
    start: str
    observe_s: float


class FrameFitter:
    """Fits frames with one model: holds the vertex subset and the measurement Jacobian, so a sequence
    pays for them once. ``search_headings``: every cold fit tries all of
    :data:`goatlab.fit.stages.HEADINGS_DEG` (the default guesses the heading from the outline: :meth:`place`).
    ``shape_prior``: fit under this prior (a goat's own, :mod:`goatlab.herd.goat_prior`) instead of the
    model's."""

    def __init__(self, model: GoatModel, stages: Sequence[Stage] = RGBD_STAGES, track: Stage = TRACK_STAGE,
                 subset_vertices: int = SUBSET_VERTICES, track_vertices: int = TRACK_SUBSET_VERTICES,
                 search_headings: bool = False, shape_prior: ShapePrior | None = None) -> None:  # fmt: skip
        self.model = model if shape_prior is None else model.with_shape_prior(shape_prior)
        model = self.model
        self.search_headings = search_headings
        self.goat = SubsetGoat(model, spread_vertices(model, subset_vertices))
        self.forward = subset_forward(self.goat)
        self.track_goat = (self.goat if track_vertices == subset_vertices  # the tracking step's
                           else SubsetGoat(model, spread_vertices(model, track_vertices)))  # fmt: skip
        self.track_forward = subset_forward(self.track_goat)
        self.stages, self.track = tuple(stages), track
        self.rig_stages = rig_stages(self.stages)  # a rig's capture of two views or more
        # A schedule that fits the detail: its basis built now (once, about half a second), not in a fit.
        self.detail = any("detail" in st.free for st in (*self.stages, track))
        if self.detail:
            _ = self.goat.detail_dirs, self.track_goat.detail_dirs
        self._dm: np.ndarray | None = None  # the measurement Jacobian (a cache: the same for every frame)
        self.shape_space = model.data.shape_space_id()  # hashed once: 12 ms a fit, a tenth of a tracked frame's

    def fit(self, obs: AnyObservation, callback: Callback | None = None, quick: bool = False) -> RGBDFit:
        """Cold fit: placed from the heading :meth:`place` picks, then the pose and shape stages (a
        sequence's later frames go through :meth:`next_fit`).

        Args:
            obs: the frame.
            callback: ``(stage, iteration, params)`` for a live view.
            quick: the metrics from vertex KD-trees instead of exact surface distances, without the
                silhouette IoU and the posterior std: about 100 ms less (tracking steps are always quick).
        """
        t0 = time.perf_counter()
        terms = FrameTerms(self.goat, obs)
        timings: dict[str, float] = {}
        first, *rest = self.rig_stages if isinstance(obs, RigObservation) and len(obs.views) >= 2 else self.stages
        placed = self.place(obs, terms, callback)
        params, logs = placed.params, [placed.log]
        timings[first.name] = placed.seconds
        terms.s2m = None
        for stage in rest:
            logs.append(run_frame_stage(self.goat, self.forward, params, stage, terms, callback))
            timings[stage.name] = logs[-1].seconds
        fit = self.result(obs, params, terms, logs, timings, quick, t0)
        fit.heading = placed.summary()
        return fit

    def next_fit(
        self, frame: RGBDFrame | RigFrame, last: RGBDFit | None, anchor_mm: float, keypoints: Keypoints2D | None = None,
        before: RGBDFit | None = None, follows: bool = True, time_s: float | None = None,
        origin: RGBDFit | None = None,
    ) -> NextFit:  # fmt: skip
        """A sequence's next frame: tracked from ``last`` (the goat found near it,
        :func:`goatlab.fit.observation.observe_tracked`, and :meth:`track_step`); a lost track re-placed
        from ``last`` in the whole frame (below); fitted cold (:func:`goatlab.fit.observation.observe`,
        :meth:`fit`) only when there is no last fit or the recovery is lost too.

        A fit is lost when it failed, or when its chamfer grew past :data:`DRIFT_FACTOR` times (and
        :data:`DRIFT_MARGIN_MM` more than) ``anchor_mm``, the chamfer of the sequence's last cold fit.
        ``before``: the fit before ``last``, whose change to ``last`` the step starts ahead by
        (:func:`goatlab.fit.start.warm_start`). ``follows`` False: the frame does not follow ``last``
        (a looped source's seam): the goat is looked for in the whole frame and re-placed from
        ``last`` (a recovery: a tracking step from ``last`` moved to the goat's points and a second
        from where it stopped, then, if that is lost, :meth:`recover`), fitted cold only when that is
        lost by :data:`RECOVERY_MARGIN_MM`. So is a goat that left the window round ``last``, or that
        tracking in that window lost (she walked on while a slow fit ran, as live).

        ``time_s``: the frame's capture time (seconds, the source's clock; the fit keeps it as its
        ``time_s``). With ``before``, the goat is looked for and the step started as far ahead of
        ``last`` as the time since it says (:func:`goatlab.fit.start.lead`, :func:`goatlab.fit.start.ahead`:
        a live view that dropped frames predicts her farther on); without a time, the step starts one
        interval's move ahead and the window stays round ``last``.

        ``origin``: the fit of the frame the source started from (or last started again from). A seam
        is first tracked from it, in the window round it (a looped source starts again where she was:
        tens of milliseconds, where the whole frame's recovery takes tenths of a second).

        Raises:
            GoatlabInputError: the frame refused by :func:`goatlab.fit.observation.observe` (no goat
                in view...).
        """
        step = self._next_fit(frame, last, anchor_mm, keypoints, before, follows, time_s, origin)
        step.fit.time_s = time_s
        return step

    def _next_fit(
        self, frame: RGBDFrame | RigFrame, last: RGBDFit | None, anchor_mm: float, keypoints: Keypoints2D | None,
        before: RGBDFit | None, follows: bool, time_s: float | None, origin: RGBDFit | None,
    ) -> NextFit:  # fmt: skip
        if last is not None and follows:
            frames_ahead = lead(last, before, time_s)
            step = self._track_near(frame, last, ahead(last, before, frames_ahead), anchor_mm, keypoints, before,
                                    frames_ahead, "tracked")  # fmt: skip
            if step is not None:
                return step
        if last is not None and not follows and origin is not None:
            # a looped source's seam: the goat is back where she was when the source started
            step = self._track_near(frame, origin, origin, anchor_mm, keypoints, None, 1.0, "recovered")
            if step is not None:
                return step
        if last is not None:  # a seam, or the goat left or was lost in the window: the whole frame's goat
            # tracked from the last fit (a step, a second from where it stopped), re-placed only when
            # that is lost (re-placing the window's part of her, 0.4 s, was lost 14 times in 15 live).
            t0 = time.perf_counter()
            obs = observe_frame(frame, keypoints)
            seen = time.perf_counter() - t0
            tries = [self.track_step(obs, last)]
            if lost(tries[-1], anchor_mm):
                tries.append(self.track_step(obs, tries[-1]))
            if lost(tries[-1], anchor_mm):
                tries.append(self.recover(obs, last))
            fit = tries[-1] if not lost(tries[-1], anchor_mm) else min(tries, key=lambda f: f.metrics["chamfer"])
            if not lost(fit, anchor_mm, recovery=True):
                return NextFit(fit, obs, "recovered", seen)
            return NextFit(self.fit(obs), obs, "cold", seen)
        t0 = time.perf_counter()
        obs = observe_frame(frame, keypoints)
        return NextFit(self.fit(obs), obs, "cold", time.perf_counter() - t0)

    def _track_near(
        self, frame: RGBDFrame | RigFrame, start: RGBDFit, window: RGBDFit, anchor_mm: float,
        keypoints: Keypoints2D | None, before: RGBDFit | None, lead_frames: float, how: str,
    ) -> NextFit | None:  # fmt: skip
        """A tracking step from ``start`` in the window round ``window`` (:func:`observe_near`), as
        ``how`` (the :class:`NextFit`'s start); None when the goat left the window or the step lost her."""
        t0 = time.perf_counter()
        try:
            obs = observe_near(frame, window, keypoints)
        except SourceFault:
            raise
        except GoatlabInputError:  # the goat left the window
            return None
        seen = time.perf_counter() - t0
        fit = self.track_step(obs, start, before=before, lead_frames=lead_frames)
        return None if lost(fit, anchor_mm) else NextFit(fit, obs, how, seen)

    def track_step(
        self, obs: AnyObservation, last: RGBDFit | FitParams, callback: Callback | None = None,
        before: RGBDFit | None = None, lead_frames: float = 1.0,
    ) -> RGBDFit:  # fmt: skip
        """One tracking step: the tracking stage (:data:`goatlab.fit.stages.TRACK_STAGE`) on the
        tracking subset, started from the last fit (:func:`goatlab.fit.start.warm_start`, its joints
        ``lead_frames`` of ``before``'s change on). Quick
        metrics; the last fit's measurements kept when the stage leaves the shape (betas and scale) as
        it was."""
        t0 = time.perf_counter()
        terms = FrameTerms(self.track_goat, obs)
        params = warm_start(last, obs, before, lead_frames)
        log = run_frame_stage(self.track_goat, self.track_forward, params, self.track, terms, callback)
        return keep_shape(last, (self.track,), lambda kept: self.result(
            obs, params, terms, [log], {self.track.name: log.seconds}, True, t0, measurements=kept))  # fmt: skip

    def recover(self, obs: AnyObservation, good: RGBDFit, callback: Callback | None = None) -> RGBDFit:
        """Re-place a goat that tracking lost, from its last good fit ``good``: that pose moved to this
        frame's points goes through :data:`goatlab.fit.stages.RECOVER_STAGE` (position and heading
        alone: the shape and pose are known); when its loss is over :data:`RECOVER_LOSS_SUSPECT`, the
        pose turned by each other of :data:`RECOVER_TURNS_DEG` about the floor's normal does too, and
        the least loss is kept; the tracking stage finishes it. A tenth of a second to a few tenths, where a cold fit
        takes seconds. The shape is left as it was unless the tracking stage frees it."""
        t0 = time.perf_counter()
        terms = FrameTerms(self.track_goat, obs)
        start = warm_start(good, obs)
        tries = []
        for turn in RECOVER_TURNS_DEG:
            p = turned(start, obs.ground.normal, turn, self.track_goat)
            terms.s2m = None
            tries.append((run_frame_stage(self.track_goat, self.track_forward, p, RECOVER_STAGE, terms, callback), p))
            if tries[0][0].loss < RECOVER_LOSS_SUSPECT:
                break  # the last heading fits: no turn needed
        log, params = min(tries, key=lambda t: t[0].loss)
        terms.s2m = None
        logs = [log, run_frame_stage(self.track_goat, self.track_forward, params, self.track, terms, callback)]
        timings = {RECOVER_STAGE.name: sum(t[0].seconds for t in tries), self.track.name: logs[1].seconds}
        return keep_shape(good, (RECOVER_STAGE, self.track), lambda kept: self.result(
            obs, params, terms, logs, timings, True, t0, measurements=kept))  # fmt: skip

    def place(self, obs: AnyObservation, terms: FrameTerms, callback: Callback | None = None) -> Placed:
        """The first (placing) stage of a cold fit, from one heading or more
        (:data:`goatlab.fit.stages.HEADINGS_DEG`).

        With ``search_headings`` every heading is tried and the lowest loss kept. Otherwise (the
        default) the goat starts facing the way its outline says (:func:`goatlab.fit.start.guess_heading`);
        the other way round is tried too when the outline is not
        :attr:`goatlab.fit.start.HeadingGuess.confident` or the placement's loss is over
        :data:`PLACE_LOSS_SUSPECT`, and every heading when both ends' losses are over
        :data:`PLACE_LOSS_SEARCH` or within :data:`AMBIGUOUS_RATIO` of each other.
        """
        first = self.stages[0]

        def attempt(heading_deg: float, axis: np.ndarray | None) -> tuple[StageLog, FitParams, float]:
            p = initial_params(self.model, obs, heading_deg, axis, self.detail)
            terms.s2m = None
            return run_frame_stage(self.goat, self.forward, p, first, terms, callback), p, heading_deg

        if self.search_headings:
            tries = [attempt(h, None) for h in HEADINGS_DEG]
            return Placed(tries, "search", "asked for (search_headings)", None)
        guess = guess_heading(obs)
        tries = [attempt(0.0, guess.axis)]
        why = "the outline"
        if not guess.confident or tries[0][0].loss > PLACE_LOSS_SUSPECT:
            why = "outline unsure" if not guess.confident else "placement loss high"
            tries.append(attempt(180.0, guess.axis))
            low, high = sorted(t[0].loss for t in tries)
            if low > PLACE_LOSS_SEARCH or high < AMBIGUOUS_RATIO * low:
                tries += [attempt(h, guess.axis) for h in HEADINGS_DEG if h not in (0.0, 180.0)]
                why += ", both ends high" if low > PLACE_LOSS_SEARCH else ", both ends alike"
        method = {1: "outline", 2: "both ends"}.get(len(tries), "search")
        return Placed(tries, method, why, guess)

    def result(
        self, obs: AnyObservation, params: FitParams, terms: FrameTerms, logs: list[StageLog], timings: dict[str, float],
        quick: bool, t0: float, frames: Sequence[tuple[FitParams, FrameTerms]] | None = None,
        measurements: Measurements | None = None,
    ) -> RGBDFit:  # fmt: skip
        """The fit of ``obs`` at ``params``: the full mesh, its measurements, metrics and quality.

        Args:
            terms: the frame's terms (their correspondences feed the posterior std).
            logs, timings: what the stages did (``timings`` gains ``metrics`` and ``total``).
            quick: metrics from vertex KD-trees, no IoU and no std.
            t0: when the fit started (``time.perf_counter()``).
            frames: every frame that shares this fit's shape, with its parameters and terms (a
                sequence's joint fit): the std's posterior is over all of them. Default: this frame;
                empty: no std (NaN), for a caller that computes it over several fits.
            measurements: the rest shape's measurements when the caller knows them (a tracking step
                that kept the last fit's shape); default: measured.
        """
        t1 = time.perf_counter()
        with torch.no_grad():
            out = params.forward(self.model)
        posed = out.vertices[0].double().numpy()
        rest_v = (out.v_shaped[0] * params.scale()[0, 0]).double().numpy()
        if measurements is None:
            measurements = measure_model_mesh(self.model.data, rest_v)
        timings["measure"] = time.perf_counter() - t1
        rig = None
        if isinstance(obs, RigObservation):
            views = [(v.name, v.obs, v.camera.world_to_camera) for v in obs.views]
            poses = rig_camera_poses([v.camera for v in obs.views], posed, params.orient[0].detach().double().numpy())
            rig = {"cameras": obs.names, "missing": obs.missing, "setup": recognise_setup(poses),
                   "poses": {p.name: p.summary() for p in poses}}  # fmt: skip
            if quick:
                normals = vertex_normals(out.vertices[0], self.model.faces).double().numpy()
                trees = [view.tree for view in terms.views]
                metrics = rig_quick_metrics([(*v, t) for v, t in zip(views, trees)], posed, normals)
            else:
                both = rig_frame_metrics(views, obs.points, posed, self.model.data.f)
                metrics, rig["views"] = both.metrics, both.views
        elif quick:
            normals = vertex_normals(out.vertices[0], self.model.faces).double().numpy()
            metrics = quick_frame_metrics(obs, posed, normals, terms.tree)
        else:
            metrics = frame_metrics(obs, posed, self.model.data.f)
        frames = [(params, terms)] if frames is None else frames
        unsure = (uncertainty.ShapeUncertainty({key: float("nan") for key in MEASUREMENT_KEYS}, None)
                  if quick or not frames else self.shape_uncertainty(frames, metrics["chamfer"],
                                              uncertainty.rig_model_error(rig["setup"]) if rig else None))  # fmt: skip
        timings["metrics"] = time.perf_counter() - t1
        quality = grade(metrics, FRAME_BANDS)
        if rig is not None and out_of_step(rig):
            quality = {"flag": "failed" if quality["flag"] == "failed" else "poor",
                       "reasons": quality["reasons"] + out_of_step(rig)}  # fmt: skip
        timings["total"] = time.perf_counter() - t0
        return RGBDFit(params=params, posed_vertices=posed, rest_vertices=rest_v, faces=np.asarray(self.model.data.f),
                       stages=logs, metrics=metrics, quality=quality, timings_s=timings,
                       measurements=measurements, std=unsure.std, ground=obs.ground, centroid=obs.points.mean(axis=0),
                       shape_prior=self.model.shape_prior.name, shape_space=self.shape_space,
                       shape_cov=unsure.shape_cov, rig=rig,
                       view_centroids=obs.centroids() if isinstance(obs, RigObservation) else None)  # fmt: skip

    def measurement_jacobian(self) -> np.ndarray:
        """(6, K + 1) d measurement (mm) / d (betas, log scale) at the mean goat
        (:func:`goatlab.fit.uncertainty.measurement_jacobian`; computed once, the same for every frame)."""
        if self._dm is None:
            self._dm = uncertainty.measurement_jacobian(self.model.data)
        return self._dm

    def shape_uncertainty(
        self, frames: Sequence[tuple[FitParams, FrameTerms]], chamfer_mm: float,
        model_error: dict[str, float] | None = None,
    ) -> uncertainty.ShapeUncertainty:  # fmt: skip
        """The measures' std (mm) and the betas' posterior of a shape seen in ``frames`` (one, or a
        sequence's keyframes sharing their betas and scale), whose fit left ``chamfer_mm`` of residual,
        on this fitter's subset (:func:`goatlab.fit.uncertainty.shape_uncertainty`)."""
        dm = self.measurement_jacobian()
        return uncertainty.shape_uncertainty(self.goat, frames, chamfer_mm, dm, model_error)

    def measurement_std(
        self, frames: Sequence[tuple[FitParams, FrameTerms]], chamfer_mm: float,
        model_error: dict[str, float] | None = None,
    ) -> dict[str, float]:  # fmt: skip
        """Standard deviation (mm) of each measure (:meth:`shape_uncertainty`'s ``std``)."""
        return self.shape_uncertainty(frames, chamfer_mm, model_error).std
