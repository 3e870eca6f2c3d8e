"""What the live app plays: the source named on the command line, opened again at each restart, and
the player (play, pause, step, restart, stop) the fitting thread waits on."""

from __future__ import annotations

import threading
import warnings
from collections.abc import Callable, Iterator, Sequence, Sized
from pathlib import Path

from goatlab.capture.live_rig import open_live_rig
from goatlab.capture.recording import RecordingWarning
from goatlab.capture.rig_sources import open_rig_source
from goatlab.capture.sources import SYNTHETIC, FrameSource, NamedFrame, camera_device, open_source
from goatlab.io.errors import GoatlabInputError
from goatlab.model import ModelData
from goatlab.samples import sample_data_dir

# The sample walks (``goatlab synth-view``) of a clone's sample data; an installed goatlab has none:
# the 2-second walk past the camera that the app plays by default, and the 12-frame sequence the
# tests and fingerprints fit (benchmarks/bench_live.py measures the app on the walk).
SAMPLE_SEQUENCE: Path | None = None if sample_data_dir() is None else sample_data_dir() / "sequence"
SAMPLE_WALK: Path | None = None if sample_data_dir() is None else sample_data_dir() / "walk"


def source_opener(source: str | None, model: ModelData, frames: int, seed: int) -> Callable[[], FrameSource]:
    """A function opening the source named on the command line (again at each restart), through
    :func:`goatlab.capture.sources.open_source`.

    Args:
        source: what :func:`open_source` opens (a path, ``kinect``, ``kinect:DEVICE``, ``synthetic``).
            None: the sample walk :data:`SAMPLE_WALK` of a clone, else ``synthetic``.
        model: the model of the synthetic doe.
        frames, seed: the synthetic walk's.

    Raises:
        GoatlabInputError: a source that :func:`open_source` refuses, a recording cut short, or a
            first or last frame that does not read (a path or a Kinect name is checked here, so
            that the command ends with one line instead of starting the server).
    """
    if source is None:
        has_sample = SAMPLE_WALK is not None and SAMPLE_WALK.is_dir()
        source = str(SAMPLE_WALK) if has_sample else SYNTHETIC
    if source == SYNTHETIC:  # rendered once, replayed at each restart
        walk = open_source(SYNTHETIC, model, frames, seed)
        return lambda: walk
    if camera_device(source) is None:
        check_source(source)
    return lambda: open_source(source, model, frames, seed)


def rig_opener(sources: Sequence[str], rig: Path | None) -> Callable[[], FrameSource]:
    """A function opening several cameras' sources as the rig's captures (again at each restart):
    recordings or frame folders matched by :func:`goatlab.capture.rig_sources.open_rig_source`
    (played over and over), or live Azure Kinects (``kinect:N`` each) matched as they arrive
    (:func:`goatlab.capture.live_rig.open_live_rig`). What a fit would be misaligned by is refused
    here, before serving: a camera not in the rig, intrinsics not the rig's (the first and last
    captures read; a live rig's first), a sync fault, unsynchronised or foreign devices.

    Raises:
        GoatlabInputError: several sources without a rig, and the refusals above (one line each).
    """
    if rig is None:
        raise GoatlabInputError(f"{len(sources)} sources ({', '.join(sources)}): several cameras need the rig "
                                "that took them (--rig rig.json, or a dataset's cameras.json)")  # fmt: skip
    if any(camera_device(s) is not None for s in sources):
        with open_live_rig(sources, rig) as live:  # the devices, their sync and serials; the first capture's intrinsics
            _ = next(iter(live)).frame
        return lambda: open_live_rig(sources, rig)
    check_source(lambda: open_rig_source(sources, rig))
    return lambda: open_rig_source(sources, rig)


def check_source(spec: str | Callable[[], FrameSource]) -> None:
    """Open a recording or frame folders (a path, or a function opening them) and read their first
    and last frames: the live view plays a source over and over, so one that is cut short (its
    recording's end damaged) or whose frames do not read (8-bit depth, intrinsics not the rig's, ...)
    is refused before it starts.

    Raises:
        GoatlabInputError: the source's own message, naming the file.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecordingWarning)
        try:
            with (spec() if callable(spec) else open_source(spec)) as opened:
                if isinstance(opened, Sized) and hasattr(opened, "frame"):
                    for index in {0, len(opened) - 1}:
                        _ = opened.frame(index).frame
        except RecordingWarning as cut:
            raise GoatlabInputError(f"{str(cut).split('; reading')[0]}: the live view plays a recording over "
                                    "and over and refuses one cut short") from None  # fmt: skip


def each_frame(frames: Iterator[NamedFrame], let_through: Callable[[], bool]) -> Iterator[NamedFrame]:
    """Every frame in turn, each once ``let_through()`` says so (False, or the source's end, ends it)."""
    while let_through():
        named = next(frames, None)
        if named is None:
            return
        yield named


class Player:
    """Play, pause, step, restart and stop, for the fitting thread to wait on."""

    def __init__(self, playing: bool) -> None:
        self.playing = playing
        self._steps = 0
        self.restart_asked = self.stop_asked = False
        self._cond = threading.Condition()

    def set(self, *, playing: bool | None = None, step: bool = False, restart: bool = False,
            stop: bool = False) -> None:  # fmt: skip
        """Play or pause; ask for one more frame (pausing after it), a restart or the end."""
        with self._cond:
            if playing is not None:
                self.playing = playing
            if step:
                self.playing, self._steps = False, self._steps + 1
            self.restart_asked |= restart
            self.stop_asked |= stop
            self._cond.notify_all()

    def next_frame(self) -> bool:
        """Wait until a frame may be fitted (True) or a restart or stop is asked (False)."""
        with self._cond:
            self._cond.wait_for(lambda: self.playing or self._steps or self.restart_asked or self.stop_asked)
            if self.restart_asked or self.stop_asked:
                return False
            self._steps = max(self._steps - 1, 0)
            return True

    def wait_restart(self) -> bool:
        """At the source's end: wait for a restart (True) or a stop (False)."""
        with self._cond:
            self._cond.wait_for(lambda: self.restart_asked or self.stop_asked)
            return not self.stop_asked

    def begin(self) -> None:
        """A (re)start has begun: clear the request (and steps asked for before it)."""
        with self._cond:
            self.restart_asked, self._steps = False, 0
