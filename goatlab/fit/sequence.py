"""Fitting a sequence of frames: warm-started tracking, then one shape fitted to the whole sequence.

A walking goat gives thirty frames a second; each frame starts from the last fit (one short stage),
and a frame whose fit fails, or that shows no goat, sends the next one back to a cold fit. A few good
frames spread over the sequence are kept (:class:`goatlab.fit.joint.Keyframes`), and one shape is
fitted to all of them at once, a pose each (:func:`goatlab.fit.joint.fit_sequence_shape`): its
measurements are the sequence's. The per-frame measurements are also combined per measure by a median
after rejecting outliers (more than 3 scaled MADs away): the answer when fewer than two frames fitted
well, and a check on the joint one in ``frames.json``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np

from goatlab import tolerances as tol
from goatlab.capture.frames import RGBDFrame
from goatlab.capture.segment import SourceFault
from goatlab.fit.fit_dir import FitSource
from goatlab.fit.joint import KeyframeSink, Keyframes, SequenceShape, fit_sequence_shape
from goatlab.fit.result import RGBDFit
from goatlab.fit.rgbd import FrameFitter
from goatlab.io.atomic import atomic_write_text
from goatlab.io.csvfile import read_csv_rows
from goatlab.io.errors import GoatlabInputError, naming
from goatlab.io.jsonfile import read_json_format
from goatlab.measure.measurements import MEASUREMENT_KEYS, MEASUREMENTS_FORMAT

MAD_TO_STD = 1.4826


@dataclasses.dataclass
class Aggregate:
    """Measurements over a sequence (mm): robust values, their standard errors, and the frame counts."""

    values: dict[str, float]
    std: dict[str, float]  # of each value: the scatter's standard error and the frames' own std, in quadrature
    spread: dict[str, float]  # frame-to-frame scaled MAD
    outliers: dict[str, int]  # frames left out of each measure as outliers
    frames_used: int  # frames whose fit did not fail
    frames_rejected: int  # frames whose fit failed

    def to_json_dict(self) -> dict:
        """The sequence's ``measurements.json``: the measurements schema (the six, mm, with ``std``),
        nothing else; :meth:`statistics` goes into ``frames.json``."""
        return {"format": MEASUREMENTS_FORMAT, "units": "mm", **self.values, "std": self.std}

    def statistics(self) -> dict:
        """How the values were reached: the frame-to-frame spread, outliers and frame counts."""
        return {"spread": self.spread, "outliers": self.outliers, "frames_used": self.frames_used,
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
        keep = np.abs(x - med) <= max(3 * mad, tol.DEGENERATE) if mad > 0 else np.ones(len(x), bool)
        outliers[key] = int((~keep).sum())
        values[key] = float(np.median(x[keep]))
        own = np.array([f.std.get(key, np.nan) for f in good])[keep]
        own_std = float(np.nanmedian(own)) if np.isfinite(own).any() else 0.0
        spread[key] = mad
        # Frame-to-frame scatter averages out; each frame's own error (mostly what the view cannot
        # see, the same in every frame of one camera) does not.
        std[key] = float(np.hypot(mad / np.sqrt(keep.sum()), own_std))
    return Aggregate(values, std, spread, outliers, len(good), len(fits) - len(good))


@dataclasses.dataclass
class FrameOutcome:
    """One frame of a sequence: its fit, or why it has none."""

    name: str
    fit: RGBDFit | None
    error: str | None
    start: str = "cold"  # how the fit started: tracked, recovered (re-placed from the last good pose) or cold
    observe_s: float = 0.0  # seconds finding the goat in the frame (segmentation)

    @property
    def warm(self) -> bool:
        """Tracked or recovered from the last fit, not fitted cold."""
        return self.start != "cold"


def fit_frames(
    frames: Iterable[tuple[str, RGBDFrame] | tuple[str, RGBDFrame, bool] | tuple[str, RGBDFrame, bool, float | None]],
    fitter: FrameFitter,
    keypoints: Callable[[RGBDFrame], object] | None = None, keyframes: KeyframeSink | None = None,
) -> Iterator[FrameOutcome]:  # fmt: skip
    """Fit named frames in order, each warm-started from the last good fit
    (:meth:`goatlab.fit.rgbd.FrameFitter.next_fit`).

    A tracked frame that lost the goat (failed, or drifted: its chamfer past
    :data:`goatlab.fit.rgbd.DRIFT_FACTOR` times that of the last cold fit) is re-placed from the last
    good pose, and fitted cold only when that is lost too. Every fitted frame that did not fail is
    offered to ``keyframes`` (a drifted one was recovered or fitted cold before it is offered).

    Args:
        frames: ``(name, frame)`` pairs, or ``(name, frame, follows)``: ``follows`` False where the
            frame does not follow the one before (a looped source's seam), so the goat is re-placed
            (a recovery, :meth:`goatlab.fit.rgbd.FrameFitter.next_fit`: tracked from the fit of the
            frame the source started from, then re-placed from the last good fit) instead of
            tracked; or ``(name, frame, follows, time_s)``: ``time_s`` the frame's capture time
            (seconds, None: unknown), so that a frame that came after dropped ones is looked for
            farther on (:func:`goatlab.fit.start.lead`).
        fitter: the fitter (its model and stages).
        keypoints: optional detector ``frame -> Keypoints2D``.
        keyframes: offered every fitted frame (with its observation), for a joint
            shape fit (:class:`goatlab.fit.joint.Keyframes`) or a live one (:class:`goatlab.fit.joint.ShapeRefiner`).

    Raises:
        SourceFault: a fault every later frame would repeat (wrong intrinsics, depth of the wrong
            kind): the stream stops instead of retrying it frame after frame. Any other refusal of
            a frame (no goat in view, too few pixels) is that frame's outcome.
    """
    last: RGBDFit | None = None
    before: RGBDFit | None = None  # the fit before last, when last followed it (tracked or recovered, no seam)
    anchor = np.inf  # chamfer (mm) of the last cold fit
    # The good fit of the frame the source started from, or started again from at the last seam (a
    # looped source's goat goes back to it); none after a cold fit within a pass changed her shape.
    origin: RGBDFit | None = None
    started = False
    for name, frame, *extra in frames:
        kp = keypoints(frame) if keypoints is not None else None
        follows = extra[0] if extra else True
        if not follows:
            before = None  # no motion to extrapolate across a seam
        try:
            step = fitter.next_fit(frame, last, anchor, kp, before, follows, extra[1] if len(extra) > 1 else None,
                                   origin)  # fmt: skip
        except SourceFault:
            raise  # every later frame would repeat it: the stream stops with its message
        except GoatlabInputError as e:
            last = before = None
            yield FrameOutcome(name, None, str(e))
            continue
        fit = step.fit
        if step.start == "cold":
            anchor = fit.metrics["chamfer"]
        good = fit if fit.quality["flag"] != "failed" else None
        if not started or not follows:
            origin, started = good, good is not None
        elif step.start == "cold":
            origin = None
        # the motion from last to this fit, to predict the next frame by (not across a seam)
        before, last = (last if step.start != "cold" and follows and good is not None else None), good
        if keyframes is not None:
            keyframes.offer(name, step.observation, fit)
        yield FrameOutcome(name, fit, None, step.start, step.observe_s)


@dataclasses.dataclass
class SourceFit:
    """What :func:`fit_source` wrote: the kept fit, the aggregate (sequences) and every frame's outcome."""

    out_dir: Path
    best: FrameOutcome | None
    aggregate: Aggregate | None
    outcomes: list[FrameOutcome]
    shape: SequenceShape | None = None  # the joint fit of a sequence (None: one frame, or too few good ones)


def fit_source(
    frames: Iterable[tuple[str, RGBDFrame]], fitter: FrameFitter, out_dir: str | os.PathLike, source: str,
    keypoints: Callable[[RGBDFrame], object] | None = None, progress: Callable[[FrameOutcome], None] | None = None,
    keep_failed: bool = False,
) -> SourceFit:  # fmt: skip
    """Fit one frame, or a sequence, and write the fit folder ``out_dir``.

    One frame: its fit folder (``fit.json``, ``posed.ply``, ``rest.ply``, ``measurements.json``).
    A sequence: one shape fitted to its keyframes (:func:`goatlab.fit.joint.fit_sequence_shape`),
    written as the fit folder of the keyframe it fits best, so ``measurements.json``, ``fit.json``
    and ``rest.ply`` hold the joint shape; ``frames.json`` holds each frame's own flag, metrics,
    measurements or error, the median aggregate of the frames' measures and the joint fit's
    keyframes. With fewer than two good frames the best frame's fit is written, and
    ``measurements.json`` holds the median aggregate.

    A single frame whose fit failed is refused, and its fit folder is written only with
    ``keep_failed`` (for inspection), so a refusal leaves nothing behind by default.

    Raises:
        GoatlabInputError: no frame could be fitted (the first frame's reason), or a single frame's
            fit failed.
    """
    out = Path(out_dir)
    outcomes = []
    keyframes = Keyframes()
    with naming(source):
        for outcome in fit_frames(frames, fitter, keypoints, keyframes):
            outcomes.append(outcome)
            if progress is not None:
                progress(outcome)
    fitted = [o for o in outcomes if o.fit is not None]
    if not fitted:
        first = outcomes[0].error if outcomes else "the source holds no frame"
        raise GoatlabInputError(f"{source}: {first}")
    usable = [o for o in fitted if o.fit.quality["flag"] != "failed"] or fitted
    best = min(usable, key=lambda o: (o.fit.quality["flag"] != "good", o.fit.metrics["chamfer"]))
    if len(outcomes) == 1 and best.fit.quality["flag"] == "failed":
        if keep_failed:
            best.fit.write(out, FitSource(source, None, best.name))
        kept = f"written to {out} for inspection" if keep_failed else "nothing written (--keep-failed writes it)"
        raise GoatlabInputError(f"{source}: the fit failed ({'; '.join(best.fit.quality['reasons'])}); "
                                f"no measurement reported, {kept}")  # fmt: skip
    if len(outcomes) == 1:
        best.fit.write(out, FitSource(source, None, best.name))
        return SourceFit(out, best, None, outcomes)
    aggregate = aggregate_measurements([o.fit for o in fitted])
    shape = fit_sequence_shape(fitter, keyframes.items) if len(keyframes) >= 2 else None
    if shape is not None:
        name, fit = shape.best()
        best = FrameOutcome(name, fit, None)
        fit.write(out, FitSource(source, None, name))
    else:
        best.fit.write(out, FitSource(source, None, best.name))
        atomic_write_text(out / "measurements.json", json.dumps(aggregate.to_json_dict(), indent=1) + "\n")
    rows = [{"frame": o.name, "warm": o.warm, "error": o.error,
             **({} if o.fit is None else {"quality": o.fit.quality["flag"], "metrics": o.fit.metrics,
                                           "measurements": o.fit.measurements.to_json_dict(),
                                           "seconds": o.fit.timings_s["total"]}),
             **({} if o.fit is None or o.fit.rig is None else {"views": o.fit.rig["cameras"],
                                                                "missing": o.fit.rig["missing"]})}
            for o in outcomes]  # fmt: skip
    joint = None if shape is None else {"keyframes": shape.names, "seconds": shape.seconds,
                                        "iterations": shape.log.iterations, "converged": shape.log.converged}  # fmt: skip
    doc = {"format": "goatlab.frames/1", "source": source, "best": best.name, "measured_by": "joint" if shape else
           "median", "aggregate": {**aggregate.statistics(), "values": aggregate.values, "std": aggregate.std},
           "joint": joint, "frames": rows}  # fmt: skip
    atomic_write_text(out / "frames.json", json.dumps(doc, indent=1) + "\n")
    return SourceFit(out, best, aggregate, outcomes, shape)


SESSION_FORMAT = "goatlab.live-session/1"
SESSION_SUFFIXES = (".csv", ".json")
_SESSION_COLUMNS = ("kind", "name", "start", "quality", "chamfer_mm", *MEASUREMENT_KEYS)


@dataclasses.dataclass
class Session:
    """A live session's measurements (mm): the running estimate and every frame fitted.

    Attributes:
        source: what was played (a path, a device, ``synthetic ...``).
        measured_by: ``one shape`` (fitted to ``keyframes`` keyframes; ``settled`` or not), ``median``
            (of the good frames), or ``none`` (no good fit yet: ``values`` and ``std`` empty).
        values, std: the estimate's six measures and their standard deviations.
        frames: one row a fitted frame: ``frame`` (name), ``start`` (tracked, recovered, cold),
            ``quality`` (good, poor, failed), ``chamfer_mm`` and the six measures.
    """

    source: str
    measured_by: str
    values: dict[str, float]
    std: dict[str, float]
    keyframes: int = 0
    settled: bool = False
    frames: list[dict] = dataclasses.field(default_factory=list)


def frame_row(outcome: FrameOutcome) -> dict:
    """A fitted frame's row of a :class:`Session` (the outcome must have a fit)."""
    fit = outcome.fit
    return {"frame": outcome.name, "start": outcome.start, "quality": fit.quality["flag"],
            "chamfer_mm": float(fit.metrics["chamfer"]), **fit.measurements.as_dict()}  # fmt: skip


def write_session(path: str | os.PathLike, session: Session) -> Path:
    """Write a session atomically (the previous version kept), as CSV or JSON by the suffix
    (:func:`session_text`).

    Raises:
        GoatlabInputError: a suffix other than ``.csv`` or ``.json``.
    """
    return atomic_write_text(path, session_text(session, session_suffix(Path(path))))


def session_text(session: Session, suffix: str) -> str:
    """A session as ``.csv`` or ``.json`` text, the numbers exact (``repr`` of the floats).

    The CSV's columns are ``kind,name,start,quality,chamfer_mm`` and the six measures; its rows: one
    ``source`` (name: the source), one ``estimate`` (name: measured_by; start: the keyframes; quality:
    settled or refining), one ``sd``, then one ``frame`` row a frame.
    """
    if suffix == ".json":
        return json.dumps({"format": SESSION_FORMAT, "units": "mm", **dataclasses.asdict(session)}, indent=1) + "\n"
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(_SESSION_COLUMNS)
    blank = ["", "", ""]
    w.writerow(["source", session.source, *blank, *[""] * len(MEASUREMENT_KEYS)])
    state = "settled" if session.settled else "refining"
    w.writerow(["estimate", session.measured_by, session.keyframes, state, "",
                *[repr(session.values[k]) if k in session.values else "" for k in MEASUREMENT_KEYS]])  # fmt: skip
    w.writerow(["sd", "", *blank, *[repr(session.std[k]) if k in session.std else "" for k in MEASUREMENT_KEYS]])
    for row in session.frames:
        w.writerow(["frame", row["frame"], row["start"], row["quality"], repr(row["chamfer_mm"]),
                    *[repr(row[k]) for k in MEASUREMENT_KEYS]])  # fmt: skip
    return out.getvalue()


def read_session(path: str | os.PathLike) -> Session:
    """Read a session :func:`write_session` wrote (CSV or JSON by the suffix).

    Raises:
        GoatlabInputError: naming the file: missing, not a session file, or a value that is not a number.
    """
    p = Path(path)
    if session_suffix(p) == ".json":
        doc = read_json_format(p, SESSION_FORMAT)
        try:
            return Session(**{f.name: doc[f.name] for f in dataclasses.fields(Session)})
        except KeyError as e:
            raise GoatlabInputError(f"{p}: not a live session: no {e.args[0]!r}") from None
    rows = read_csv_rows(p, "live session", _SESSION_COLUMNS, ",".join(_SESSION_COLUMNS))
    by_kind = {r["kind"]: r for r in rows if r["kind"] != "frame"}
    if not {"source", "estimate", "sd"} <= set(by_kind):
        raise GoatlabInputError(f"{p}: not a live session: it needs a source, an estimate and an sd row")

    def numbers(row: dict[str, str], keys: Sequence[str], line: int | str) -> dict[str, float]:
        try:
            return {k: float(row[k]) for k in keys if row[k] != ""}
        except ValueError:
            raise GoatlabInputError(f"{p}: row {line}: a measure that is not a number") from None

    estimate = by_kind["estimate"]
    frames = [{"frame": r["name"], "start": r["start"], "quality": r["quality"],
               **numbers(r, ("chamfer_mm", *MEASUREMENT_KEYS), i + 2)}
              for i, r in enumerate(rows) if r["kind"] == "frame"]  # fmt: skip
    return Session(by_kind["source"]["name"], estimate["name"], numbers(estimate, MEASUREMENT_KEYS, "estimate"),
                   numbers(by_kind["sd"], MEASUREMENT_KEYS, "sd"), int(estimate["start"] or 0),
                   estimate["quality"] == "settled", frames)  # fmt: skip


def session_suffix(path: Path) -> str:
    """``.csv`` or ``.json``, the format a session file is written in.

    Raises:
        GoatlabInputError: another suffix (naming the file).
    """
    suffix = path.suffix.lower()
    if suffix not in SESSION_SUFFIXES:
        raise GoatlabInputError(f"{path}: a session is written as .csv or .json, not {suffix or 'no suffix'}")
    return suffix
