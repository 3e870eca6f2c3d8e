"""One shape from a whole sequence: the betas and the scale shared by every frame, a pose per frame.

A goat walking past a camera shows itself at changing angles for a second or more. Fitting each
frame alone and taking the median of the measures keeps every frame's bias (the same unseen side,
the same pull of the prior); fitting one shape to all the frames at once lets each frame's view
constrain it. :class:`Keyframes` keeps a few frames spread over the sequence (the tracked fits give
their starting poses), and :func:`fit_sequence_shape` runs one stage over all of them: the frames'
single-view terms (:class:`goatlab.fit.frame_terms.FrameTerms`), averaged, with one shape prior.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import queue
import threading
import time
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np
import torch

from goatlab.fit.frame_terms import FrameTerms
from goatlab.fit.observation import Observation
from goatlab.fit.optimise import Callback, FitParams, StageLog, run_stage
from goatlab.fit.result import RGBDFit
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.stages import FRAME_DATA_WEIGHTS, Stage
from goatlab.fit.subset import SubsetOutput
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model.goat_model import GoatModel

MAX_KEYFRAMES = 8
JOINT_STAGE = Stage("joint", ("orient", "transl", "scale", "pose", "betas"), {**FRAME_DATA_WEIGHTS, "pose_l2": 0.3, "shape": 0.02},
                    lr=0.006, max_iters=60, patience=8, match_every=5, max_distance=0.05, sigma=0.015)  # fmt: skip


class KeyframeSink(Protocol):
    """What :func:`goatlab.fit.sequence.fit_frames` offers each fitted frame to
    (:class:`Keyframes`, :class:`ShapeRefiner`)."""

    def offer(self, name: str, obs: Observation, fit: RGBDFit) -> bool: ...


@dataclasses.dataclass
class Keyframe:
    """A frame kept for the joint fit: its observation, its own fit, its index among the good frames."""

    name: str
    observation: Observation
    fit: RGBDFit
    index: int


class Keyframes:
    """Up to ``capacity`` good frames spread evenly over a sequence, in a bounded memory.

    Every frame whose fit is ``good`` is offered; one in ``stride`` is kept, and when more than
    ``capacity`` are kept, every second one is dropped and the stride doubles: the frames kept stay
    evenly spread however long the sequence runs.
    """

    def __init__(self, capacity: int = MAX_KEYFRAMES) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be 1 or more, got {capacity}")
        self.capacity = capacity
        self.items: list[Keyframe] = []
        self.stride = 1
        self.offered = 0

    def offer(self, name: str, obs: Observation, fit: RGBDFit) -> bool:
        """Consider a frame; True when it was kept."""
        if fit.quality.get("flag") != "good":
            return False
        index, self.offered = self.offered, self.offered + 1
        if index % self.stride:
            return False
        self.items.append(Keyframe(name, obs, fit, index))
        while len(self.items) > self.capacity:
            self.stride *= 2
            self.items = [k for k in self.items if k.index % self.stride == 0]
        return any(k.index == index for k in self.items)

    def __len__(self) -> int:
        return len(self.items)


@dataclasses.dataclass
class SequenceShape:
    """The shape fitted to a sequence's keyframes (metres; measurements and std in mm).

    ``fits`` holds each keyframe fitted with the shared shape (its own pose); their measurements are
    the same, being of the one rest shape, and their std is over all the keyframes.
    """

    names: list[str]  # the keyframes' frame names
    fits: list[RGBDFit]
    log: StageLog
    seconds: float

    @property
    def measurements(self):
        return self.fits[0].measurements

    @property
    def std(self) -> dict[str, float]:
        return self.fits[0].std

    def best(self) -> tuple[str, RGBDFit]:
        """The keyframe whose fit left the least residual (the one to write as the fit folder)."""
        i = int(np.argmin([f.metrics["chamfer"] for f in self.fits]))
        return self.names[i], self.fits[i]


def stack_params(params: Sequence[FitParams], detail: torch.Tensor | None = None) -> FitParams:
    """The frames' parameters as one: orient (F, 3), pose (F, J - 1, 3), transl (F, 3) per frame;
    betas (1, K) and log scale (1, 1) shared, started from the frames' means; the detail coefficients
    (1, M) shared, ``detail`` (default: the first frame's)."""
    return FitParams(
        orient=torch.cat([p.orient for p in params]).detach().clone(),
        pose=torch.cat([p.pose for p in params]).detach().clone(),
        transl=torch.cat([p.transl for p in params]).detach().clone(),
        log_scale=torch.stack([p.log_scale for p in params]).mean(dim=0).detach().clone(),
        betas=torch.stack([p.betas for p in params]).mean(dim=0).detach().clone(),
        displacements=params[0].displacements.new_zeros(1, 0, 3),
        detail=(params[0].detail if detail is None else detail).detach().clone(),
    )


def frame_params(joint: FitParams, i: int, displacements: torch.Tensor | None = None) -> FitParams:
    """Frame ``i`` of :func:`stack_params`'s parameters (views: gradients reach the joint tensors)."""
    return FitParams(joint.orient[i:i + 1], joint.pose[i:i + 1], joint.transl[i:i + 1], joint.log_scale, joint.betas,
                     joint.displacements if displacements is None else displacements, joint.detail)  # fmt: skip


def fit_sequence_shape(
    fitter: FrameFitter, keyframes: Sequence[Keyframe], stage: Stage = JOINT_STAGE, callback: Callback | None = None,
) -> SequenceShape:  # fmt: skip
    """Fit one shape (betas, scale) and a pose per keyframe to all the keyframes at once.

    Each keyframe starts from its own fit's pose; the shared shape from the mean of their shapes.
    The loss is the mean over the frames of each frame's weighted single-view terms, so the shape
    prior weighs as it does on one frame. The detail (:mod:`goatlab.model.detail_basis`) is not
    refitted: every keyframe keeps that of the keyframe whose own fit left the least chamfer (a
    sequence's tracked frames share their cold fit's, like its betas).

    Raises:
        ValueError: no keyframe.
    """
    if not keyframes:
        raise ValueError("no keyframe to fit a shape to")
    t0 = time.perf_counter()
    n = len(keyframes)
    terms = [FrameTerms(fitter.goat, k.observation) for k in keyframes]
    best = min(keyframes, key=lambda k: k.fit.metrics["chamfer"])
    joint = stack_params([k.fit.params for k in keyframes], best.fit.params.detail)
    detail = joint.detail.expand(n, -1) if joint.uses_detail() else None

    def forward(params: FitParams, st: Stage) -> SubsetOutput:
        k = fitter.model.num_betas if st.num_betas is None else st.num_betas
        return fitter.goat(params.betas[:, :k].expand(n, -1), params.full_pose(), params.transl,
                           params.scale().expand(n, 1), detail)  # fmt: skip

    def frame_terms(out: SubsetOutput, params: FitParams, st: Stage, refresh: bool) -> dict[str, torch.Tensor]:
        total: dict[str, torch.Tensor] = {}
        for i, t in enumerate(terms):
            one = SubsetOutput(out.vertices[i:i + 1], out.normals[i:i + 1], out.joints[i:i + 1], out.landmarks[i:i + 1])
            for name, value in t(one, frame_params(params, i), st, refresh).items():
                total[name] = total.get(name, 0.0) + value / n
        return total

    log = run_stage(forward, joint, stage, frame_terms, callback)
    empty = fitter.model.v_template.new_zeros(1, fitter.model.num_vertices, 3)
    per_frame = [frame_params(joint, i, empty).copy() for i in range(n)]
    shared = list(zip(per_frame, terms))
    fits = []
    for k, params, t in zip(keyframes, per_frame, terms):
        fits.append(fitter.result(k.observation, params, t, [log], {stage.name: log.seconds}, False, time.perf_counter(),
                                  frames=[]))  # fmt: skip
    # One shape, one set of measures: every keyframe's std is the joint one (the residual of the
    # frames together).
    chamfer = float(np.median([f.metrics["chamfer"] for f in fits]))
    unsure = fitter.shape_uncertainty(shared, chamfer)
    for f in fits:
        f.std, f.shape_cov = dict(unsure.std), unsure.shape_cov
    return SequenceShape([k.name for k in keyframes], fits, log, time.perf_counter() - t0)



REFINE_STAGE = dataclasses.replace(JOINT_STAGE, name="refine", max_iters=12, patience=4)
SETTLE_MM = 2.0  # a shape has settled when refinements change no measure by more than this ...
SETTLE_RUNS = 3  # ... this many times in a row


class ShapeRefiner:
    """A sequence's one shape, refined as its frames arrive (the live view).

    Each good frame is offered; when the keyframes change, a short joint stage (:data:`REFINE_STAGE`)
    refines the shape, started from the last one (each keyframe keeps its pose from the last
    refinement). The estimate has *settled* once :data:`SETTLE_RUNS` refinements in a row moved no
    measure by more than :data:`SETTLE_MM`.

    With ``background``, :meth:`offer` only keeps the keyframe (microseconds) and a thread of the
    refiner's own runs the refinement (about a second): a live tracker is never held up by it. Offers
    made while a refinement runs are folded into the next one. :meth:`close` stops the thread.
    ``on_refined`` is called (in the refining thread) after each refinement. ``duty``: the share of
    the time the background thread may refine; after a refinement of ``t`` s it rests
    ``t * (1 / duty - 1)`` s before the next, so that on two cores the tracker keeps its rate (the
    live app refining without rest fitted 1.4 frames a second, against 5.2 with no refiner:
    both threads need Python's lock for every tensor operation).

    With ``process`` (and ``background``), the refinements run in a process of their own (spawned,
    one torch thread, at a lower priority), which holds no lock of the tracker's: the keyframes
    kept are sent to it as they change (each once, a few MB), its shapes come back to a thread
    here that records them; ``duty`` is then unused (the operating system shares the cores).
    """

    def __init__(self, fitter: FrameFitter, capacity: int = MAX_KEYFRAMES, stage: Stage = REFINE_STAGE,
                 background: bool = False, on_refined: Callable[[], None] | None = None,
                 duty: float = 1.0, process: bool = False) -> None:  # fmt: skip
        if not 0.0 < duty <= 1.0:
            raise ValueError(f"duty must be in (0, 1], got {duty}")
        self.fitter, self.stage, self.on_refined, self.duty = fitter, stage, on_refined, duty
        self.keyframes = Keyframes(capacity)
        self.shape: SequenceShape | None = None
        self.changes_mm: list[float] = []  # the largest change of a measure at each refinement
        self.refinements = 0
        self._cond = threading.Condition()
        self._pending = self._closed = self._running = False
        self.error: str | None = None  # why the last background refinement failed (the thread goes on)
        self._worker: _WorkerLink | None = _WorkerLink(self) if background and process else None
        work = self._worker.receive if self._worker is not None else self._work
        self._thread = threading.Thread(target=work, name="shape-refiner", daemon=True) if background else None
        if self._thread is not None:
            self._thread.start()

    def offer(self, name: str, obs: Observation, fit: RGBDFit) -> bool:
        """Consider a frame; True when it changed the keyframes enough to refine (done now, or, in the
        background, soon)."""
        with self._cond:
            if not self.keyframes.offer(name, obs, fit) or len(self.keyframes) < 2:
                return False
            if self._worker is not None:
                self._worker.send(self.keyframes.items)
                return True
            if self._thread is not None:
                self._pending = True
                self._cond.notify_all()
                return True
        self.refine()
        return True

    def refine(self) -> None:
        """Refine the shape over the keyframes kept now."""
        with self._cond:
            items = list(self.keyframes.items)
        shape = fit_sequence_shape(self.fitter, items, self.stage)
        for k, f in zip(items, shape.fits):
            k.fit = f  # the next refinement starts from this one
        self._record(shape)

    def _record(self, shape: SequenceShape) -> None:
        """A new shape: how far it moved each measure, and the callback."""
        with self._cond:
            if self.shape is not None:
                old, new = self.shape.measurements, shape.measurements
                self.changes_mm.append(max(abs(getattr(new, k) - getattr(old, k)) for k in MEASUREMENT_KEYS))
            self.shape = shape
            self.refinements += 1
            self._cond.notify_all()
        if self.on_refined is not None:
            self.on_refined()

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Wait until no refinement is asked for or running (True), or ``timeout`` s passed (False)."""
        with self._cond:
            if self._worker is not None:
                return self._cond.wait_for(self._worker.idle, timeout)
            return self._cond.wait_for(lambda: not self._pending and not self._running, timeout)

    def close(self) -> None:
        """Stop the background thread after the refinement it is in (none to stop without one); the
        refining process is ended at once."""
        if self._thread is None:
            return
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._worker is not None:
            self._worker.close()
        if threading.current_thread() is not self._thread:
            self._thread.join()

    def _work(self) -> None:
        rest_until = 0.0  # time.monotonic() before which the thread rests (the duty cycle)
        while True:
            with self._cond:
                while not self._closed and not (self._pending and time.monotonic() >= rest_until):
                    self._cond.wait(max(rest_until - time.monotonic(), 0.0) if self._pending else None)
                if self._closed:
                    return
                self._pending, self._running = False, True
            started = time.monotonic()
            try:
                self.refine()
            except Exception as e:  # a bug or a degenerate keyframe set: shown by the app, the next offer retries
                self.error = f"{type(e).__name__}: {e}"
            finally:
                now = time.monotonic()
                rest_until = now + (now - started) * (1.0 / self.duty - 1.0)
                with self._cond:
                    self._running = False
                    self._cond.notify_all()

    @property
    def settled(self) -> bool:
        recent = self.changes_mm[-SETTLE_RUNS:]
        return len(recent) == SETTLE_RUNS and max(recent) <= SETTLE_MM


class _WorkerLink:
    """A :class:`ShapeRefiner`'s refining process (:func:`_refine_in_process`) and the pipe to it:
    the keyframes go out as they change (each keyframe once), the shapes come back."""

    def __init__(self, refiner: ShapeRefiner) -> None:
        self.refiner = refiner
        ctx = multiprocessing.get_context("spawn")  # no fork of a process with threads (the server's)
        self._conn, theirs = ctx.Pipe()
        self._process = ctx.Process(target=_refine_in_process, args=(theirs, refiner.fitter.model.data, refiner.stage),
                                    name="shape-refiner", daemon=True)  # fmt: skip
        self._process.start()
        theirs.close()
        self._sent: set[int] = set()  # the keyframes (by index) the process holds
        self.asked = self.answered = 0  # keyframe sets sent, and answered (refined or refused)
        # A pipe's send blocks until the process reads (it does between refinements): a thread of
        # its own sends, so an offer never waits.
        self._outbox: queue.SimpleQueue[tuple | None] = queue.SimpleQueue()
        self._sender = threading.Thread(target=self._send_all, name="shape-refiner-send", daemon=True)
        self._sender.start()

    def idle(self) -> bool:
        """Every keyframe set sent has been answered (call with the refiner's condition held)."""
        return self.answered >= self.asked

    def send(self, items: Sequence[Keyframe]) -> None:
        """The keyframes kept now (the new ones in full, the others by index); call with the
        refiner's condition held."""
        new = [k for k in items if k.index not in self._sent]
        self._sent = {k.index for k in items}
        self.asked += 1
        self._outbox.put((self.asked, [k.index for k in items], new))

    def _send_all(self) -> None:
        """The sending thread: the keyframe sets in order, until :meth:`close`."""
        while (message := self._outbox.get()) is not None:
            try:
                self._conn.send(message)
            except (BrokenPipeError, OSError) as e:  # the process ended: shown as the refiner's error
                self.refiner.error = f"the refining process ended ({e})"
                return

    def receive(self) -> None:
        """The thread here: record each shape the process sends back, until it ends."""
        r = self.refiner
        while True:
            try:
                asked, shape, error = self._conn.recv()
            except (EOFError, OSError):
                with r._cond:
                    self.answered = self.asked
                    r._cond.notify_all()
                return
            if shape is not None:
                r._record(shape)
            r.error = error or r.error
            with r._cond:
                self.answered = max(self.answered, asked)
                r._cond.notify_all()

    def close(self) -> None:
        """End the process now (a refinement it is in is lost), the sending thread and the pipe."""
        self._outbox.put(None)
        self._process.terminate()
        self._process.join(5.0)
        self._sender.join(5.0)  # its send, if any, fails on the ended process
        self._conn.close()


def _refine_in_process(conn, model_data, stage: Stage) -> None:
    """The refining process: hold the keyframes sent, refine after each set (sets that arrived
    meanwhile folded into one), send back ``(set number, shape or None, error or None)``."""
    os.nice(10)  # the tracker's process first when the cores are busy
    torch.set_num_threads(1)
    fitter = FrameFitter(GoatModel(model_data))
    held: dict[int, Keyframe] = {}
    while True:
        try:
            message = conn.recv()
            while conn.poll():  # fold the sets that arrived while refining into the newest
                _merge(held, message)
                message = conn.recv()
            asked, items = _merge(held, message)
        except (EOFError, OSError):
            return
        try:
            shape = fit_sequence_shape(fitter, items, stage)
            for k, f in zip(items, shape.fits):
                k.fit = f  # the next refinement starts from this one
            conn.send((asked, shape, None))
        except Exception as e:  # a degenerate keyframe set: reported, the next set retries
            conn.send((asked, None, f"{type(e).__name__}: {e}"))


def _merge(held: dict[int, Keyframe], message: tuple[int, list[int], list[Keyframe]]) -> tuple[int, list[Keyframe]]:
    """Apply a keyframe set to ``held`` (in place): the set's number and its keyframes in order."""
    asked, kept, new = message
    held.update({k.index: k for k in new})
    for index in set(held) - set(kept):
        del held[index]
    return asked, [held[i] for i in kept]
