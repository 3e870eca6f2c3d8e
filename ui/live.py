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
``synthetic``, a synthetic doe walking past a side camera, rendered as it plays (nothing is
written). The default is the sample walk shipped in ``sample_data/sequence`` (``synthetic`` where
goatlab is installed without it).

    goatlab ui live                          # the sample walk; then open http://127.0.0.1:8080
    goatlab ui live synthetic --frames 20 --seed 3
    goatlab ui live recordings/doe_17.mkv
    goatlab ui live kinect
"""

from __future__ import annotations

import collections
import dataclasses
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sized
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
import tyro
import viser
import viser.transforms as vtf

from goatlab.capture.frames import RGBDFrame
from goatlab.capture.pacing import SENSOR_FPS, LatestFrames
from goatlab.capture.sources import SYNTHETIC, FrameSource, NamedFrame, camera_device, open_source
from goatlab.fit.joint import ShapeRefiner
from goatlab.fit.keypoints2d import Keypoints2D, keypoint_finder
from goatlab.fit.result import RGBDFit
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.sequence import FrameOutcome, aggregate_measurements, fit_frames
from goatlab.herd.records import HerdDB, HerdRecord
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.measure.overlay import measurement_segments
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, ModelData
from goatlab.samples import sample_data_dir
from goatlab.ui.common import check_port, guarded, look_at_box, notify, serve_forever, start_server
from goatlab.ui.overlays import draw_measurements, measurement_table, padded_box, remove_measurements

# The 12-frame sample walk (``goatlab synth-view``) of a clone's sample data; an installed goatlab has none.
SAMPLE_SEQUENCE: Path | None = None if sample_data_dir() is None else sample_data_dir() / "sequence"
POINT_STRIDE = 3  # every third pixel of every third row: about 40,000 points of a 640x576 frame
POINT_SIZE = 0.005  # metres
CROP_MARGIN = 0.15  # metres: "around the goat" keeps the points this close to the last fit's box
MESH_OPACITY = 0.45
QUALITY_COLORS = {"good": (60, 150, 230), "poor": (245, 150, 0), "failed": (220, 40, 40)}
VIEW_DIRECTION = (-1.0, 0.4, 0.6)  # floor frame: from the camera's side, left of it and above
RATE_WINDOW = 10  # fits (and frames drawn) whose times give the rates shown
# The camera's axes (x right, y down, z forward) turned to +Z up, +X forward: the view before the
# first fit has found the floor.
_UPRIGHT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
REFINE_DUTY = 0.25  # the share of the time the one shape's refiner may take (ShapeRefiner's duty)


def source_opener(source: str | None, model: ModelData, frames: int, seed: int) -> Callable[[], FrameSource]:
    """A function opening the source named on the command line (again at each restart), through
    :func:`goatlab.capture.sources.open_source`.

    Args:
        source: what :func:`open_source` opens (a path, ``kinect``, ``kinect:DEVICE``, ``synthetic``).
            None: the sample walk :data:`SAMPLE_SEQUENCE` of a clone, else ``synthetic``.
        model: the model of the synthetic doe.
        frames, seed: the synthetic walk's.

    Raises:
        GoatlabInputError: a source that :func:`open_source` refuses (a path or a Kinect name is
            checked here, so that the command ends with one line instead of starting the server).
    """
    if source is None:
        has_sample = SAMPLE_SEQUENCE is not None and SAMPLE_SEQUENCE.is_dir()
        source = str(SAMPLE_SEQUENCE) if has_sample else SYNTHETIC
    if source == SYNTHETIC:  # rendered once, replayed at each restart
        walk = open_source(SYNTHETIC, model, frames, seed)
        return lambda: walk
    if camera_device(source) is None:
        open_source(source).close()
    return lambda: open_source(source, model, frames, seed)


def frame_points(frame: RGBDFrame, stride: int = POINT_STRIDE) -> tuple[np.ndarray, np.ndarray]:
    """The frame's points with depth, camera frame: (P, 3) float32 metres and (P, 3) uint8 RGB."""
    k = frame.intrinsics  # every stride-th pixel is a pixel of the image's intrinsics scaled by 1 / stride
    depth = frame.depth_m[::stride, ::stride]
    sparse = dataclasses.replace(k, width=depth.shape[1], height=depth.shape[0], fx=k.fx / stride, fy=k.fy / stride,
                                 cx=k.cx / stride, cy=k.cy / stride)  # fmt: skip
    xyz = sparse.unproject(depth).reshape(-1, 3)
    rgb = frame.color[::stride, ::stride].reshape(-1, 3)
    ok = np.isfinite(xyz).all(axis=1)
    return xyz[ok].astype(np.float32), rgb[ok]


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


@dataclasses.dataclass
class _Gui:
    source: viser.GuiMarkdownHandle
    play: viser.GuiButtonHandle
    pause: viser.GuiButtonHandle
    show_points: viser.GuiCheckboxHandle
    crop: viser.GuiCheckboxHandle
    show_mesh: viser.GuiCheckboxHandle
    show_measures: viser.GuiCheckboxHandle
    measurements: viser.GuiMarkdownHandle
    quality: viser.GuiMarkdownHandle
    goat_id: viser.GuiTextHandle
    save: viser.GuiButtonHandle
    messages: viser.GuiMarkdownHandle


class LiveApp:
    """The live view on a server (one shared state: every browser sees the same sequence).

    Attributes:
        fits: the last ``window`` fits that did not fail (the running median's frames).
        outcomes: how many frames were fitted (or refused) since the last (re)start.
        last: the last frame's outcome.
    """

    def __init__(self, server: viser.ViserServer, open_frames: Callable[[], FrameSource], fitter: FrameFitter,
                 window: int = 100, playing: bool = True,
                 keypoints: Callable[[RGBDFrame], Keypoints2D] | None = None, herd: Path | None = None,
                 drop_frames: bool = True, sensor_fps: float | None = SENSOR_FPS) -> None:  # fmt: skip
        self.server, self.open_frames, self.fitter, self.keypoints = server, open_frames, fitter, keypoints
        # As a live sensor: frames arrive at sensor_fps (None: at the source's own pace, a camera's)
        # and the fit takes the newest, the others dropped (goatlab.capture.pacing); without
        # drop_frames every frame is fitted in turn.
        self.drop_frames, self.sensor_fps = drop_frames, sensor_fps
        self.sensor: LatestFrames | None = None  # the frames arriving, while a source plays with drop_frames
        self.herd = herd
        self.player = Player(False)  # playing waits for a browser to watch
        self._play_on_connect = playing
        self._drawn: collections.deque[float] = collections.deque(maxlen=RATE_WINDOW + 1)  # when frames were drawn
        self.fits: collections.deque[RGBDFit] = collections.deque(maxlen=window)
        self.refiner = self._new_refiner()  # the sequence's one shape, refined beside the fit
        self.outcomes = 0
        self.starts: collections.Counter[str] = collections.Counter()  # frames tracked, recovered, fitted cold
        self.last: FrameOutcome | None = None
        self._seconds: collections.deque[float] = collections.deque(maxlen=RATE_WINDOW)
        self._view_box: tuple[np.ndarray, np.ndarray] | None = None  # the first goat's box, floor frame
        self._crop_box: tuple[np.ndarray, np.ndarray] | None = None  # the last goat's box, floor frame
        self._to_floor = np.eye(4)  # camera -> floor frame (4, 4), the last fit's floor
        self._frame: RGBDFrame | None = None  # the frame shown
        self._source_description = ""
        safe = guarded(self.error)

        gui = server.gui
        source = gui.add_markdown("Opening the source...")
        with gui.add_folder("Playback"):
            play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE, disabled=True)
            step = gui.add_button("Step", icon=viser.Icon.PLAYER_TRACK_NEXT, hint="fit the next frame, then pause")
            restart = gui.add_button("Restart", icon=viser.Icon.REFRESH, hint="from the first frame, a new median")
        with gui.add_folder("Show"):
            show_points = gui.add_checkbox("Point cloud", True)
            crop = gui.add_checkbox("Only around the goat", True, hint="hide the points far from the last fit")
            show_mesh = gui.add_checkbox("Fitted goat", True)
            show_measures = gui.add_checkbox("Measurements", True)
        with gui.add_folder("Measurements (cm)"):
            measurements = gui.add_markdown("No frame fitted yet.")
        with gui.add_folder("Fit"):
            quality = gui.add_markdown("")
        with gui.add_folder("Herd"):
            goat_id = gui.add_text("Goat ID", "", hint="the ear tag of the goat in view")
            save = gui.add_button("Save to herd", icon=viser.Icon.DEVICE_FLOPPY, disabled=herd is None,
                                  hint=f"record the running median in {herd}" if herd else "start with --herd DB")  # fmt: skip
        messages = gui.add_markdown("")
        self.gui = _Gui(source, play, pause, show_points, crop, show_mesh, show_measures, measurements, quality,
                        goat_id, save, messages)  # fmt: skip
        save.on_click(safe(lambda _: self.save_to_herd()))

        play.on_click(safe(lambda _: self.set_playing(True)))
        pause.on_click(safe(lambda _: self.set_playing(False)))
        step.on_click(safe(lambda _: self.step()))
        restart.on_click(safe(lambda _: self.restart()))
        crop.on_update(safe(lambda _: self._frame is not None and self._show_points(self._frame)))
        for box, node in ((show_points, "points"), (show_mesh, "fit"), (show_measures, "measures")):
            box.on_update(safe(lambda _, box=box, node=node: self._show(node, box.value)))

        scene = server.scene
        scene.set_up_direction("+z")
        self.camera_frame = scene.add_frame("/camera", show_axes=False, wxyz=vtf.SO3.from_matrix(_UPRIGHT).wxyz)
        self.nodes = {n: scene.add_frame(f"/camera/{n}", show_axes=False) for n in ("points", "fit", "measures")}
        self.grid: viser.GridHandle | None = None
        server.on_client_connect(self._connect)
        self._thread = threading.Thread(target=self._run, name="live-fit", daemon=True)
        self._thread.start()

    # ---- controls -------------------------------------------------------------------------------

    def _new_refiner(self) -> ShapeRefiner:
        """The sequence's one shape, refined in a thread beside the tracking, a share of the time."""
        return ShapeRefiner(self.fitter, background=True, on_refined=self._shape_refined, duty=REFINE_DUTY)

    def set_playing(self, playing: bool) -> None:
        self.player.set(playing=playing)
        self._buttons()

    def step(self) -> None:
        """Fit the next frame, then pause."""
        self.player.set(step=True)
        self._buttons()

    def restart(self) -> None:
        """Start the source again from its first frame, with a new running median, playing."""
        self.player.set(restart=True, playing=True)
        self._buttons()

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

    def close(self, timeout: float = 60.0) -> None:
        """Stop the fitting thread (after the fit it is in) and wait for it."""
        self.player.set(stop=True)
        self._thread.join(timeout)
        self.refiner.close()

    def _buttons(self) -> None:
        self.gui.play.disabled = self.player.playing
        self.gui.pause.disabled = not self.player.playing

    def _show(self, node: str, visible: bool) -> None:
        self.nodes[node].visible = visible

    # ---- reporting ------------------------------------------------------------------------------

    def error(self, message: str) -> None:
        """Show an error in every browser (a notification and the messages panel) and on stderr."""
        self.gui.messages.content = f"**Error:** {message}"
        notify(self.server, "Not done", message, error=True)
        print(f"goatlab ui live: {message}", file=sys.stderr)

    def _connect(self, client: viser.ClientHandle) -> None:
        if self._play_on_connect:  # the first browser: play
            self._play_on_connect = False
            self.set_playing(True)
        if self._view_box is not None:
            look_at_box(client.camera, *self._view_box, direction=VIEW_DIRECTION)

    # ---- the fitting thread ---------------------------------------------------------------------

    def _run(self) -> None:
        while not self.player.stop_asked:
            self.player.begin()
            self.fits.clear()
            self.refiner.close()
            self.refiner = self._new_refiner()
            self._seconds.clear()
            self._drawn.clear()
            self.sensor = None
            self._crop_box = None
            self.outcomes, self.last = 0, None
            self.starts.clear()
            guarded(self.error)(self._play_source)()  # a bad source or frame, or a bug, is shown; the thread lives on
            if not self.player.restart_asked:
                self.set_playing(False)
                if not self.player.wait_restart():
                    return

    def _play_source(self) -> None:
        with self.open_frames() as source:
            self._source_description = source.description
            self.gui.source.content = f"**Source:** {source.description}"
            for outcome in fit_frames(self._frames(source), self.fitter, self.keypoints, self.refiner):
                self.outcomes += 1
                self.starts[outcome.start if outcome.fit is not None else "refused"] += 1
                self.last = outcome
                self._show_outcome(outcome)
            if not self.player.restart_asked and not self.player.stop_asked:
                self.gui.messages.content = f"End of the source after {self.outcomes} frames: Restart plays it again."

    def _frames(self, source: FrameSource) -> Iterator[tuple[str, RGBDFrame]]:
        """The source's frames as the player lets them through; each is drawn before it is fitted.

        With :attr:`drop_frames`, frames arrive at the sensor's rate and the newest is fitted
        (:class:`goatlab.capture.pacing.LatestFrames`); else each in turn. A source of known length
        ends after its last frame without waiting for the player.
        """
        frames = iter(source)
        remaining = len(source) if isinstance(source, Sized) else None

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
                self._show_points(named.frame)
                self.gui.messages.content = f"Fitting frame {named.name}..."
                yield named.name, named.frame
        finally:
            if self.sensor is not None:
                self.sensor.close()

    # ---- display --------------------------------------------------------------------------------

    def _show_points(self, frame: RGBDFrame) -> None:
        self._frame = frame
        self._drawn.append(time.monotonic())
        points, colors = frame_points(frame)
        if self.gui.crop.value and self._crop_box is not None:
            lo, hi = self._crop_box
            floor = points @ self._to_floor[:3, :3].T + self._to_floor[:3, 3]
            near = ((floor >= lo - CROP_MARGIN) & (floor <= hi + CROP_MARGIN)).all(axis=1) & (floor[:, 2] > -0.05)
            points, colors = points[near], colors[near]
        self.server.scene.add_point_cloud("/camera/points/cloud", points, colors, point_size=POINT_SIZE,
                                          point_shape="circle")  # fmt: skip

    def _place_floor(self, fit: RGBDFit) -> None:
        """Turn the scene so the fit's floor is z = 0 and +Z up; aim the browsers at the first goat."""
        to_floor = self._to_floor = fit.ground.camera_to_floor()
        self.camera_frame.wxyz = vtf.SO3.from_matrix(to_floor[:3, :3]).wxyz
        self.camera_frame.position = tuple(to_floor[:3, 3])
        goat = fit.posed_vertices @ to_floor[:3, :3].T + to_floor[:3, 3]
        lo, hi = goat.min(axis=0), goat.max(axis=0)
        self._crop_box = (lo, hi)
        if self.grid is None:
            centre = (float(lo[0] + hi[0]) / 2, float(lo[1] + hi[1]) / 2, 0.0)
            self.grid = self.server.scene.add_grid("/floor", width=3.0, height=2.0, cell_size=0.1, position=centre)
        if self._view_box is None:
            self._view_box = padded_box(goat)
            for client in self.server.get_clients().values():
                self._connect(client)

    def _show_outcome(self, outcome: FrameOutcome) -> None:
        fit = outcome.fit
        scene = self.server.scene
        if fit is None:
            scene.remove_by_name("/camera/fit/mesh")
            remove_measurements(scene, "/camera/measures")
            self.gui.messages.content = f"Frame {outcome.name}: {outcome.error}"
            return
        flag = fit.quality["flag"]
        if flag != "failed":
            self.fits.append(fit)
        self._seconds.append(fit.timings_s["total"])
        self._place_floor(fit)
        scene.add_mesh_simple("/camera/fit/mesh", fit.posed_vertices.astype(np.float32), fit.faces,
                              color=QUALITY_COLORS[flag], opacity=MESH_OPACITY, cast_shadow=False,
                              receive_shadow=False)  # fmt: skip
        values = fit.measurements.as_dict()
        ground = fit.ground  # labels on the side the camera (the origin) sees
        segments = measurement_segments(self.fitter.model.data, fit.posed_vertices, ground.normal, ground.offset,
                                        viewpoint=np.zeros(3))  # fmt: skip
        draw_measurements(scene, "/camera/measures", segments, values)
        self._show_measurements(outcome.name, fit)
        rate = len(self._seconds) / sum(self._seconds)
        drawn = self._drawn
        frame_rate = (f"{(len(drawn) - 1) / (drawn[-1] - drawn[0]):.2f} frames/s drawn"
                      if len(drawn) > 1 and drawn[-1] > drawn[0] else "frame rate: after two frames")  # fmt: skip
        reasons = "; ".join(fit.quality["reasons"])
        sensor = self.sensor
        arrivals = ("every frame fitted" if sensor is None else
                    f"sensor {sensor.sensor_fps:.1f} frames/s · **{sensor.dropped} dropped**")  # fmt: skip
        start = {"tracked": "tracked", "recovered": "recovered from the last good pose"}.get(outcome.start, "cold fit")
        self.gui.quality.content = (
            f"**Quality: {flag}**" + (f" ({reasons})" if reasons else "") + "  \n"
            f"chamfer {fit.metrics['chamfer']:.1f} mm · {start} · "
            f"{fit.timings_s['total']:.2f} s  \n**{rate:.2f} fits/s** (fit time, last {len(self._seconds)}) · "
            f"**{frame_rate}**  \n{arrivals}  \n"
            f"{self.outcomes} frames ({self.starts['tracked']} tracked, {self.starts['recovered']} recovered, "
            f"{self.starts['cold']} cold), {len(self.fits)} in the median"
        )
        self.gui.messages.content = f"Frame {outcome.name} fitted."

    def _show_measurements(self, name: str, fit: RGBDFit) -> None:
        """The measurements table: this frame's, the running median's, the one shape's."""
        columns = {"this frame": fit.measurements.as_dict()}
        std: dict[str, dict[str, float]] = {}
        note = f"This frame: {name}. No good fit yet, so no running value."
        if self.fits:
            agg = aggregate_measurements(list(self.fits))
            columns["median"], std["median"] = agg.values, agg.std
            note = (f"This frame: {name}. Median of {agg.frames_used} frame{'s' * (agg.frames_used != 1)} "
                    "± its standard error (outliers left out per measure).")  # fmt: skip
        shape = self.refiner.shape
        if shape is not None:  # one shape fitted to the keyframes so far
            columns["one shape"] = shape.measurements.as_dict()
            std["one shape"] = shape.std
            state = "**settled**" if self.refiner.settled else "refining"
            note += f" One shape fitted to {len(shape.names)} keyframes ± its std: {state}."
        self.gui.measurements.content = measurement_table(columns, note, std)

    def _shape_refined(self) -> None:
        """The refiner's thread has a new shape: the table shows it beside the last frame's."""
        last = self.last
        if last is not None and last.fit is not None:
            self._show_measurements(last.name, last.fit)


def main(
    source: Annotated[str | None, tyro.conf.arg(metavar="[SOURCE]")] = None,
    /,
    model: Path = DEFAULT_MODEL_PATH,
    port: int = 8080,
    host: str = "127.0.0.1",
    frames: int = 12,
    seed: int = 0,
    window: int = 100,
    paused: bool = False,
    keypoints: Path | None = None,
    detector: str | None = None,
    herd: Path | None = None,
    fps: float = SENSOR_FPS,
    every_frame: bool = False,
) -> None:
    """Fit and measure RGBD frames live in the browser.

    Args:
        source: a frame folder, a folder of frame folders, a synthetic frame (its views/), an Azure Kinect
            .mkv recording, "kinect" / "kinect:DEVICE" for a live Azure Kinect (needs pyk4a), or "synthetic" for
            a doe walking past a side camera, rendered as it plays; default: the sample walk of sample_data/sequence.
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
        fps: the rate a recording or frame folder is played at, as its sensor gave it (a live camera keeps
            its own); the fit takes the newest frame and the panel counts those it dropped.
        every_frame: fit every frame in turn, dropping none (stepping through a recording at the fit's pace).
    """
    check_port(host, port)  # a bad port, model file or source is refused here, not in the browser
    goat = GoatModel.load(model)
    opener = source_opener(source, goat.data, frames, seed)
    if camera_device(source or "") is not None:  # the camera opens (its SDK and the device are there)
        opener().close()
    if herd is not None:
        HerdDB(herd).close()  # an unreadable or foreign file
    finder = keypoint_finder(keypoints, detector, source)  # a frame folder's own keypoints.json, if any
    torch.set_num_threads(1)  # one fit at a time; the other core draws and serves
    server = start_server(host, port, "goatlab live")
    camera = camera_device(source or "") is not None
    app = LiveApp(server, opener, FrameFitter(goat), window, playing=not paused, keypoints=finder, herd=herd,
                  drop_frames=not every_frame, sensor_fps=None if camera else fps)  # fmt: skip
    try:
        serve_forever(server)
    finally:
        app.close(timeout=0.0)  # the thread is a daemon: the fit it may be in ends with the process


if __name__ == "__main__":
    tyro.cli(main)
