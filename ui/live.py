"""Live: fit the goat model to RGBD frames as they come, and measure, in the browser.

Shows each frame as a coloured point cloud, the fitted goat over it (see-through, coloured by the
fit's quality), and the six measurements drawn on the goat with their values in centimetres; the
panel lists each measurement for the frame, its running median over the sequence
(:func:`goatlab.fit.sequence.aggregate_measurements`) and the sequence's one shape, refined as
keyframes arrive and marked when it has settled (:class:`goatlab.fit.joint.ShapeRefiner`), the
quality flag and the fit rate. Play,
pause, step and restart control the sequence (playing starts when the first browser connects); the panel
shows the frames drawn per second and the fits per second apart; with ``--herd DB``, a goat ID and
"Save to herd" record the one shape (or, before it, the running median) in the herd's file (:class:`goatlab.herd.records.HerdDB`). The fitting (:func:`goatlab.fit.sequence.fit_frames`,
each frame warm-started from the last good fit) runs in a background thread, so the page stays
responsive; frames arrive as from a live sensor (a recording played at ``--fps``, 30 by default) and
the fit takes the newest, the panel counting the frames it dropped beside the sensor's rate
(``--every-frame`` fits each in turn instead); the one shape is refined in a thread of its own. The scene is turned from the camera's axes (OpenCV: y down, z forward) to the floor's
(+Z up, the fitted ground plane at z = 0), so the goat stands upright.

Sources: a frame folder, a folder of frame folders, a synthetic frame's ``views/`` or an Azure
Kinect ``.mkv`` recording (:func:`goatlab.capture.sources.open_source`); a live Azure Kinect
(``kinect``, ``kinect:DEVICE``; the ``source.azure_kinect`` plugin, which needs pyk4a); or
``synthetic``, a synthetic doe walking past a side camera, rendered before it plays (nothing is
written). The default is the 2-second sample walk past the camera shipped in ``sample_data/walk``, looped
(``synthetic`` where goatlab is installed without it; benchmarks/bench_live.py measures the app
on it). A recording or frame folders play over and
over (``--once``: to the end), the tracker re-placing the goat where the source starts again; a
frame is decoded only when it is fitted. The session's measurements (the running estimate with its
sd, every frame's values) download from the panel as CSV or JSON, and ``--export FILE`` writes them.

This module is the fitting thread and its state (:class:`LiveApp`) and the command line
(:func:`main`); ``live_source`` opens the source and paces it (:class:`Player`), ``live_scene``
draws the points, the goat and its measurements, ``live_panel`` holds the widgets and their texts.

    goatlab ui live                          # the sample walk; then open http://127.0.0.1:8080
    goatlab ui live synthetic --frames 20 --seed 3 --export session.csv
    goatlab ui live recordings/doe_17.mkv
    goatlab ui live kinect
    goatlab ui live top.mkv side.mkv --rig rig.json   # a rig's recordings, matched by timestamp
    goatlab ui live kinect:0 kinect:1 --rig rig.json  # wired-synced Kinects (the rig file's serials checked)

With ``--rig``, the sources are the rig's cameras (one each: recordings or frame folders named by their
camera, :func:`goatlab.capture.rig_sources.open_rig_source`, or live Kinects matched as they arrive,
:func:`goatlab.capture.live_rig.open_live_rig`): each capture is fitted at once in the rig's world
frame (floor z = 0), each camera drawn (its frustum and its points in its colour), the panel naming
the cameras each fit used and those missing.
"""

from __future__ import annotations

import collections
import itertools
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sized
from pathlib import Path
from typing import Annotated

import torch
import tyro
import viser

from goatlab.capture.frames import RGBDFrame
from goatlab.capture.pacing import SENSOR_FPS, LatestFrames
from goatlab.capture.rig_frames import RigFrame
from goatlab.capture.sources import FrameSource, NamedFrame, camera_device
from goatlab.fit.joint import ShapeRefiner
from goatlab.fit.keypoints2d import Keypoints2D, keypoint_finder
from goatlab.fit.result import RGBDFit
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.sequence import (FrameOutcome, Session, aggregate_measurements, fit_frames, frame_row, session_suffix,
                                  write_session)  # fmt: skip
from goatlab.herd.goat_prior import choose_prior
from goatlab.herd.records import HerdDB, HerdRecord, check_goat_id
from goatlab.io.errors import GoatlabInputError
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel
from goatlab.ui.common import check_port, guarded, notify, report, serve_forever, start_server
from goatlab.ui.live_panel import LivePanel
from goatlab.ui.live_scene import LiveScene
from goatlab.ui.live_source import Player, each_frame, rig_opener, source_opener


RATE_WINDOW = 10  # fits (and frames drawn) whose times give the rates shown
REFINE_DUTY = 0.25  # the share of the time a refiner thread may take (ShapeRefiner's duty; no process)


class LiveApp:
    """The live view on a server (one shared state: every browser sees the same sequence): the
    fitting thread, wired to its parts (:class:`LivePanel`, :class:`LiveScene`, :class:`Player`).

    A finite source is played over and over unless ``loop`` is False (``--once``); where it starts
    again its first frame does not follow its last, and the tracker re-places the goat (a recovery,
    counted in :attr:`seams`). The one shape is refined in a thread sharing the tracker's lock a share
    of the time, or in a process of its own (``refine_process``; slower on two cores). With ``export``, the session's
    measurements (:meth:`session`) are written there at each new one-shape estimate and when the
    app closes.

    Attributes:
        fits: the last ``window`` fits that did not fail (the running median's frames).
        outcomes: how many frames were fitted (or refused) since the last (re)start.
        last: the last frame's outcome.
        rows: every fitted frame's row since the last (re)start (:func:`goatlab.fit.sequence.frame_row`).
        passes: passes over the source begun since the last (re)start.
        seams: how the frames at the loop's seams started (tracked, recovered, cold, refused).
    """

    def __init__(self, server: viser.ViserServer, open_frames: Callable[[], FrameSource], fitter: FrameFitter,
                 window: int = 100, playing: bool = True,
                 keypoints: Callable[[RGBDFrame], Keypoints2D] | None = None, herd: Path | None = None,
                 drop_frames: bool = True, sensor_fps: float | None = SENSOR_FPS, loop: bool = True,
                 export: Path | None = None, refine_process: bool = False) -> None:  # fmt: skip
        # refine_process: on the 2-core machine the refiner's own process took a core from the tracker
        # (bench_live, quiet, the looped sequence: 3.2 fits/s with it, 7.2 in a thread at REFINE_DUTY).
        self.server, self.open_frames, self.fitter, self.keypoints = server, open_frames, fitter, keypoints
        self.loop, self.export, self.refine_process = loop, export, refine_process
        # As a live sensor: frames arrive at sensor_fps (None: at the source's own pace, a camera's)
        # and the fit takes the newest, the others dropped (goatlab.capture.pacing); without
        # drop_frames every frame is fitted in turn.
        self.drop_frames, self.sensor_fps = drop_frames, sensor_fps
        self.sensor: LatestFrames | None = None  # the frames arriving, while a source plays with drop_frames
        self.herd = herd
        self.player = Player(False)  # playing waits for a browser to watch
        self._play_on_connect = playing
        self.drawn: collections.deque[float] = collections.deque(maxlen=RATE_WINDOW + 1)  # when frames were drawn
        self.fits: collections.deque[RGBDFit] = collections.deque(maxlen=window)
        self.refiner = self._new_refiner()  # the sequence's one shape, refined beside the fit
        self.outcomes = self.passes = 0
        self.starts: collections.Counter[str] = collections.Counter()  # frames tracked, recovered, fitted cold
        self.seams: collections.Counter[str] = collections.Counter()  # the same, of the frames at a seam
        self.rows: list[dict] = []
        self.missing: collections.Counter[str] = collections.Counter()  # a rig's fits each camera was missing from
        self.rig_fits = 0  # a rig's fits since the last (re)start
        self.last: FrameOutcome | None = None
        self._at_seam = False  # the frame being fitted is the first of a later pass
        self.seconds: collections.deque[float] = collections.deque(maxlen=RATE_WINDOW)  # the last fits' times
        self.finished: collections.deque[float] = collections.deque(maxlen=RATE_WINDOW + 1)  # when fits ended
        self._source_description = ""
        self.safe = guarded(self.error)
        self.scene = LiveScene(self)
        self.gui = LivePanel(self, herd)
        server.on_client_connect(self.connect)
        self._thread = threading.Thread(target=self._run, name="live-fit", daemon=True)
        self._thread.start()

    # ---- controls -------------------------------------------------------------------------------

    def _new_refiner(self) -> ShapeRefiner:
        """The sequence's one shape, refined beside the tracking: in a process of its own, or in a
        thread a share of the time."""
        return ShapeRefiner(self.fitter, background=True, on_refined=self._shape_refined, duty=REFINE_DUTY,
                            process=self.refine_process)  # fmt: skip

    def set_playing(self, playing: bool) -> None:
        self.player.set(playing=playing)
        self.gui.buttons()

    def step(self) -> None:
        """Fit the next frame, then pause."""
        self.player.set(step=True)
        self.gui.buttons()

    def restart(self) -> None:
        """Start the source again from its first frame, with a new running median, playing."""
        self.player.set(restart=True, playing=True)
        self.gui.buttons()

    def save_to_herd(self) -> int:
        """Record the goat typed in, in the herd file: the sequence's one shape so far (its measures and
        std), or the running median of the frames before two keyframes are in.

        Returns:
            The record's number in the file.
        """
        if self.herd is None:
            raise GoatlabInputError("no herd file: start the app with --herd DB")
        fits = list(self.fits)
        if not fits:
            raise GoatlabInputError("no good fit yet: nothing to save")
        shape = self.refiner.shape
        if shape is not None:  # the sequence's one shape, as fit-rgbd records it
            values = shape.measurements.as_dict()
            std, quality = shape.std, shape.best()[1].quality
            what = f"one shape fitted to {len(shape.names)} keyframes"
        else:
            agg = aggregate_measurements(fits)
            values, std, what = agg.values, agg.std, f"median of {agg.frames_used} frames"
            quality = self.last.fit.quality if self.last is not None and self.last.fit is not None else fits[-1].quality
        record = HerdRecord.from_fit(self.gui.goat_id.value.strip(), self._source_description,
                                     "live", values, std, quality)  # fmt: skip
        with HerdDB(self.herd) as db:
            number = db.add(record)
        self.gui.messages.content = f"Saved goat {record.goat_id} ({what}) to {self.herd}."
        notify(self.server, "Saved", self.gui.messages.content)
        return number

    def session(self) -> Session:
        """The session's measurements: the running estimate (the one shape with its std, or before it
        the median of the good frames) and every frame fitted since the last (re)start."""
        shape, fits, rows = self.refiner.shape, list(self.fits), list(self.rows)
        if shape is not None:
            return Session(self._source_description, "one shape", shape.measurements.as_dict(), dict(shape.std),
                           len(shape.names), self.refiner.settled, rows)  # fmt: skip
        if fits:
            agg = aggregate_measurements(fits)
            return Session(self._source_description, "median", agg.values, agg.std, frames=rows)
        return Session(self._source_description, "none", {}, {}, frames=rows)

    def export_session(self) -> Path | None:
        """Write :meth:`session` to the ``export`` file (atomically), if one was given."""
        return None if self.export is None else write_session(self.export, self.session())

    def close(self, timeout: float = 60.0) -> None:
        """Stop the fitting thread (after the fit it is in) and wait for it; write the export file."""
        self.player.set(stop=True)
        self._thread.join(timeout)
        self.refiner.close()
        self.export_session()

    # ---- reporting ------------------------------------------------------------------------------

    def error(self, message: str) -> None:
        """Show an error in every browser (a notification and the messages panel) and on stderr."""
        report(self.server, self.gui.messages, message, error=True)
        print(f"goatlab ui live: {message}", file=sys.stderr)

    def connect(self, client: viser.ClientHandle) -> None:
        """A browser connected (or the first goat was found): the first browser starts playing; aim it."""
        if self._play_on_connect:  # the first browser: play
            self._play_on_connect = False
            self.set_playing(True)
        self.scene.aim(client)

    # ---- the fitting thread ---------------------------------------------------------------------

    def _run(self) -> None:
        while not self.player.stop_asked:
            self.player.begin()
            self.fits.clear()
            self.refiner.close()
            self.refiner = self._new_refiner()
            self.seconds.clear()
            self.finished.clear()
            self.drawn.clear()
            self.sensor = None
            self.scene.crop_box = None
            self.outcomes, self.passes, self.last = 0, 0, None
            self.starts.clear()
            self.seams.clear()
            self.missing.clear()
            self.rig_fits = 0
            self.rows = []
            guarded(self.error)(self._play_source)()  # a bad source or frame, or a bug, is shown; the thread lives on
            if not self.player.restart_asked:
                self.set_playing(False)
                if not self.player.wait_restart():
                    return

    def _play_source(self) -> None:
        with self.open_frames() as source:
            self._source_description = source.description
            self.gui.source.content = f"**Source:** {source.description}"
            prerender = getattr(source, "prerender", None)  # a rendered source (synthetic): all its frames first
            if prerender is not None:
                prerender(self._rendered)
            for outcome in fit_frames(self._frames(source), self.fitter, self.keypoints, self.refiner):
                self.outcomes += 1
                start = outcome.start if outcome.fit is not None else "refused"
                self.starts[start] += 1
                if self._at_seam:
                    self.seams[start] += 1
                if outcome.fit is not None:
                    self.rows.append(frame_row(outcome))
                self.finished.append(time.monotonic())
                self.last = outcome
                self._show_outcome(outcome)
            if not self.player.restart_asked and not self.player.stop_asked:
                self.gui.messages.content = f"End of the source after {self.outcomes} frames: Restart plays it again."

    def _rendered(self, done: int, total: int) -> None:
        """Progress of a source rendering its frames before playing."""
        self.gui.messages.content = (f"Rendering the walk before playing it at the sensor's rate: {done} of "
                                     f"{total} frames...")  # fmt: skip

    def _frames(self, source: FrameSource) -> Iterator[tuple[str, RGBDFrame, bool, float | None]]:
        """The source's frames as the player lets them through, ``(name, frame, follows, time_s)``; each is
        read (decoded) only when it is to be fitted, and drawn before it is fitted.

        With :attr:`drop_frames`, frames arrive at the sensor's rate and the newest is fitted
        (:class:`goatlab.capture.pacing.LatestFrames`: the others are dropped unread); else each in
        turn. A source of known length is played again from its first frame with :attr:`loop`
        (that frame marked as not following the last), else it ends after its last frame without
        waiting for the player.
        """
        finite = isinstance(source, Sized)
        frames = self._passes(source, finite and self.loop)
        remaining = len(source) if finite and not self.loop else None

        def let_through() -> bool:
            nonlocal remaining
            if remaining == 0 or not self.player.next_frame():
                return False
            remaining = None if remaining is None else remaining - 1
            return True

        if self.drop_frames:
            self.sensor = LatestFrames(frames, self.sensor_fps, let_through)
            arriving: Iterator[NamedFrame] = iter(self.sensor)
        else:
            arriving = each_frame(frames, let_through)
        try:
            for named in arriving:
                frame = named.frame
                self.show_points(frame)
                self.gui.messages.content = f"Fitting frame {named.name}..."
                self._at_seam = not named.follows
                yield named.name, frame, named.follows, named.timestamp_s
        finally:
            if self.sensor is not None:
                self.sensor.close()

    def _passes(self, source: FrameSource, loop: bool) -> Iterator[NamedFrame]:
        """The source's frames, over and over with ``loop`` (the first of each later pass marked as
        not following the one before); one pass without."""
        for n in itertools.count():
            self.passes = n + 1
            empty = True
            for named in source:
                if n and empty:
                    named.follows = False
                empty = False
                yield named
            if not loop or empty:
                return

    # ---- display --------------------------------------------------------------------------------

    def show_points(self, frame: RGBDFrame | RigFrame) -> None:
        """Draw a frame's points (counted in the rate of frames drawn)."""
        self.drawn.append(time.monotonic())
        self.scene.show_points(frame)

    def _show_outcome(self, outcome: FrameOutcome) -> None:
        fit = outcome.fit
        if fit is None:
            self.scene.clear_fit()
            self.gui.messages.content = f"Frame {outcome.name}: {outcome.error}"
            return
        if fit.quality["flag"] != "failed":
            self.fits.append(fit)
        if fit.rig is not None:
            self.rig_fits += 1
            self.missing.update(fit.rig["missing"].keys())
        self.seconds.append(fit.timings_s["total"])
        self.scene.show_fit(fit)
        self.gui.show_measurements(outcome.name, fit)
        self.gui.show_quality(outcome, fit)
        self.gui.messages.content = f"Frame {outcome.name} fitted."

    def _shape_refined(self) -> None:
        """The refiner's thread has a new shape: the table shows it beside the last frame's; the
        export file (if any) is written again."""
        last = self.last
        if last is not None and last.fit is not None:
            self.gui.show_measurements(last.name, last.fit)
        self.safe(lambda: self.export_session())()


def main(
    sources: Annotated[tuple[str, ...], tyro.conf.arg(metavar="[SOURCE ...]")] = (),
    /,
    rig: Path | None = None,
    model: Path = DEFAULT_MODEL_PATH,
    port: int = 8080,
    host: str = "127.0.0.1",
    frames: int = 30,
    seed: int = 0,
    window: int = 100,
    paused: bool = False,
    keypoints: Path | None = None,
    detector: str | None = None,
    herd: Path | None = None,
    goat: str | None = None,
    breed: str | None = None,
    fps: float = SENSOR_FPS,
    every_frame: bool = False,
    once: bool = False,
    export: Path | None = None,
) -> None:
    """Fit and measure RGBD frames live in the browser.

    Args:
        source: a frame folder, a folder of frame folders, a synthetic frame (its views/), an Azure Kinect
            .mkv recording, "kinect" / "kinect:DEVICE" for a live Azure Kinect (needs pyk4a), or "synthetic" for
            a doe walking past a side camera, rendered before it plays; default: the 2-second sample walk of sample_data/walk.
            Several: one per camera of --rig (recordings or frame folders named by their camera, or kinect:N each).
        rig: the rig (goatlab.rig/1 from goatlab calibrate, or a dataset's cameras.json) whose cameras the
            sources are: fitted at once in its world frame, each view drawn; needed for several sources.
        model: the goat model to fit.
        port: the port to serve on.
        host: the address to serve on; 127.0.0.1 keeps it on this machine (another prints a warning).
        frames: frames of the "synthetic" walk (one stride over all of them).
        seed: the "synthetic" doe and camera.
        window: the running median covers this many last good fits.
        paused: start paused (Play or Step to begin).
        keypoints: 2D keypoints (keypoints.json) of a single frame; default: a frame folder's own.
        detector: a keypoint detector plugin, NAME[:MODEL_FILE] (e.g. onnx:goat.onnx), run on every frame.
        herd: a herd file (SQLite, created if new) that "Save to herd" records the goat's measurements in.
        goat: the goat in view (fills in the Goat ID); with --herd, fit under her own shape prior from her
            earlier good records (goatlab.herd.goat_prior), --breed's or the population's when she has none.
        breed: fit under this breed's shape prior (the model's breed priors; goatlab info lists them).
        fps: the rate a recording or frame folder is played at, as its sensor gave it (a live camera keeps
            its own); the fit takes the newest frame and the panel counts those it dropped.
        every_frame: fit every frame in turn, dropping none (stepping through a recording at the fit's pace).
        once: play a recording or frame folders once and stop at the end (default: over and over, the
            tracker re-placing the goat where the source starts again).
        export: write the session's measurements (the running estimate with its sd, and every frame's
            values) to this .csv or .json file, atomically, at each new one-shape estimate and when the app stops.
    """
    check_port(host, port)  # a bad port, model file or source is refused here, not in the browser
    goat_model = GoatModel.load(model)
    source = " + ".join(sources) if sources else None
    camera = any(camera_device(s) is not None for s in sources)
    if rig is not None or len(sources) > 1:  # several cameras
        if keypoints is not None or detector is not None:
            raise GoatlabInputError("--keypoints and --detector are a single camera's; a rig's fit uses every view's depth")
        opener = rig_opener(sources, rig)  # the rig's refusals: cameras, intrinsics, sync, devices
    else:
        opener = source_opener(source, goat_model.data, frames, seed)
        if camera:  # the camera opens (its SDK and the device are there)
            opener().close()
    if herd is not None:
        HerdDB(herd).close()  # an unreadable or foreign file
    if goat is not None:
        goat = check_goat_id(goat)
    choice = choose_prior(goat_model.data, breed, herd, goat, model_source=str(model))  # an unknown breed refused here
    if choice.note is not None:
        print(f"note: {choice.note}")
    if export is not None:
        session_suffix(export)
        if not export.parent.is_dir():
            raise GoatlabInputError(f"{export}: no folder {export.parent} to write the session in")
    several = rig is not None or len(sources) > 1  # a rig's fit: no 2D keypoints
    finder = None if several else keypoint_finder(keypoints, detector, source)  # a frame folder's own keypoints.json
    torch.set_num_threads(1)  # one fit at a time; the other core draws and serves
    server = start_server(host, port, "goatlab live")
    fitter = FrameFitter(goat_model, shape_prior=choice.prior)
    app = LiveApp(server, opener, fitter, window, playing=not paused, keypoints=finder, herd=herd,
                  drop_frames=not every_frame, sensor_fps=None if camera else fps, loop=not once,
                  export=export)  # fmt: skip
    if goat is not None:
        app.gui.goat_id.value = goat
    if choice.note is not None:
        app.gui.messages.content = choice.note
    try:
        serve_forever(server)
    finally:
        app.close(timeout=0.0)  # the thread is a daemon: the fit it may be in ends with the process


if __name__ == "__main__":
    tyro.cli(main)
