"""Synthetic Azure Kinect recordings of the corridor rig (what ``goatlab synth OUT --mkv`` writes).

Besides the dataset (:mod:`goatlab.synth.dataset`, made with one fixed rig for every goat), ``OUT/recordings/``
holds:

- ``<camera>.mkv``: each camera's recording of the session (:mod:`goatlab.capture.sim.mkv_writer`): first
  :attr:`RecordingConfig.background_captures` captures of the empty corridor, then every dataset frame
  as one capture, goat after goat with a gap of :attr:`RecordingConfig.gap_s` between goats' passes;
- ``calibration/<camera>.mkv``: the calibration sequence, a ChArUco board carried through the corridor
  (:func:`board_path`) toward +X, turning so that each camera sees it with its neighbours;
- ``truth.json`` (``goatlab.synth-recordings/1``): the true cameras, the frame rate, each capture's
  true time and the dataset frame it shows (null = empty corridor), the board and its true poses.

Each capture is rendered once per camera: the depth camera's view (the dataset's noisy depth; the IR
image is the sensor model's amplitude with shot noise) and the colour camera's own view (1280 x 720,
mounted :data:`DEPTH_TO_COLOR` from the depth camera, as on the device). The device is ideal: zero
lens distortion in its calibration attachment, so the raw images are the pinhole images.

Timestamps: capture k is taken at true time t_k (``1 / fps`` apart, gaps between passes); camera c
stamps it ``t_k + offset_c + jitter`` (microseconds; offset_c drawn once per camera, std
:attr:`RecordingConfig.clock_offset_ms`; jitter std :attr:`RecordingConfig.jitter_ms`), plus any
fault of :attr:`RecordingConfig.extra_offset_ms`. :attr:`RecordingConfig.late_start` drops a
camera's first captures (a recorder started late).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from goatlab.capture.cameras import Camera, Intrinsics, write_cameras
from goatlab.capture.charuco import BoardSpec
from goatlab.capture.sim.board_render import BoardTexture, board_object, print_board
from goatlab.capture.sim.corridor import corridor_cameras, corridor_scene
from goatlab.capture.sim.mkv_writer import ImuSample, KinectMkvWriter, RecordingInfo, calibration_json
from goatlab.capture.sim.raycast import Raycaster, RenderedView
from goatlab.capture.sim.sensor import amplitude, fov_mask, simulate_depth
from goatlab.io.atomic import atomic_write_text
from goatlab.model.model_file import ModelData
from goatlab.synth.dataset import SynthConfig, write_dataset

TRUTH_FORMAT = "goatlab.synth-recordings/1"
# The colour camera of the device (MJPG 720p), pinhole, as measured on a real Azure Kinect DK.
COLOR_INTRINSICS = Intrinsics(1280, 720, 611.8, 611.9, 639.3, 365.9)
DEPTH_TO_COLOR = np.array(
    [
        [1.0, 0.00118, -0.00045, -0.03208],
        [-0.00114, 0.99628, 0.08616, -0.00221],
        [0.00055, -0.08616, 0.99628, 0.00388],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
GRAVITY = 9.81
_START_US = 200_000  # the first capture's true time


def _orthonormal(m: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(m[:3, :3])
    out = m.copy()
    out[:3, :3] = u @ vt
    return out


DEPTH_TO_COLOR = _orthonormal(DEPTH_TO_COLOR)


@dataclasses.dataclass(frozen=True)
class RecordingConfig:
    """What the recordings hold (see the module docstring).

    Attributes:
        board: the calibration board; board_poses: captures of the calibration sequence.
        background_captures: empty-corridor captures before the goats.
        fps: frame rate; gap_s: pause between two goats' passes.
        clock_offset_ms, jitter_ms: std of each camera's constant clock offset and of its per-capture jitter.
        extra_offset_ms: camera name -> a further clock offset (a fault: a camera out of sync).
        late_start: camera name -> how many of its first goat-recording captures are missing.
        color: write the colour track (the colour camera's render) of the goats' recordings;
            calibration_color: of the board's (the board is found in the IR images).
        seed: of the offsets, jitter and IR noise.
    """

    board: BoardSpec = BoardSpec()
    board_poses: int = 48
    background_captures: int = 4
    fps: float = 30.0
    gap_s: float = 1.0
    clock_offset_ms: float = 0.5
    jitter_ms: float = 0.1
    extra_offset_ms: tuple[tuple[str, float], ...] = ()
    late_start: tuple[tuple[str, int], ...] = ()
    color: bool = True
    calibration_color: bool = True
    seed: int = 0


def board_path(spec: BoardSpec, n: int) -> list[np.ndarray]:
    """``n`` board-to-world poses (4, 4) of a board carried along the corridor from x = -0.6 to 0.6 m
    (toward +X), its printed face turning two full turns about the vertical, tilted 25-45 degrees
    toward the sky, at 0.8-1.25 m (over the fence's rails for the side cameras at times)."""
    poses = []
    w, h = spec.size
    for k in range(n):
        s = k / max(n - 1, 1)
        azim = 4 * np.pi * s
        elev = np.radians(35 + 10 * np.sin(6 * np.pi * s))
        normal = np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
        zb = -normal
        xb = np.cross(normal, [0.0, 0.0, 1.0])
        xb /= np.linalg.norm(xb)
        yb = np.cross(zb, xb)
        roll = 0.3 * np.sin(5 * np.pi * s)
        rot = np.stack([xb, yb, zb], axis=1) @ np.array(
            [[np.cos(roll), -np.sin(roll), 0], [np.sin(roll), np.cos(roll), 0], [0, 0, 1]]
        )
        centre = np.array([-0.6 + 1.2 * s, 0.05 * np.sin(3 * np.pi * s), 1.02 + 0.22 * np.sin(4 * np.pi * s)])
        pose = np.eye(4)
        pose[:3, :3] = rot
        pose[:3, 3] = centre - rot @ [w / 2, h / 2, 0.0]
        poses.append(pose)
    return poses


class _Recorder:
    """One writer per camera; renders the colour camera and the IR image of each view and writes it."""

    def __init__(self, folder: Path, cameras: list[Camera], cfg: RecordingConfig, seed: int) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        self.offset_us = {
            c.name: self.rng.normal(0.0, 1e3 * cfg.clock_offset_ms) + 1e3 * dict(cfg.extra_offset_ms).get(c.name, 0.0)
            for c in cameras
        }
        self.skip = dict(cfg.late_start)
        self.count = {c.name: 0 for c in cameras}
        self.writers = {}
        for i, cam in enumerate(cameras):
            serial = f"{seed % 1000:03d}{i:09d}"
            info = RecordingInfo(
                calibration_json(cam.intrinsics, COLOR_INTRINSICS if cfg.color else None, DEPTH_TO_COLOR, serial),
                depth_size=(cam.intrinsics.width, cam.intrinsics.height),
                color_size=(COLOR_INTRINSICS.width, COLOR_INTRINSICS.height) if cfg.color else None,
                fps=cfg.fps,
                serial=serial,
                start_offset_ns=int(self.rng.integers(2e8, 6e8)),
            )
            self.writers[cam.name] = KinectMkvWriter(folder / f"{cam.name}.mkv", info, uid_seed=seed * 100 + i)

    def write(self, cam: Camera, view: RenderedView, depth_mm: np.ndarray, caster: Raycaster, t_us: int) -> None:
        n = self.count[cam.name]
        self.count[cam.name] += 1
        if n < self.skip.get(cam.name, 0):
            return
        amp = amplitude(view) * fov_mask(*depth_mm.shape)
        ir = np.clip(np.round(amp + self.rng.normal(0.0, 1.0, amp.shape) * (0.02 * amp + 2.0)), 0, 65535).astype(
            np.uint16
        )
        color = None
        if self.cfg.color:
            color_cam = Camera(
                f"{cam.name}_color", COLOR_INTRINSICS, cam.camera_to_world @ np.linalg.inv(DEPTH_TO_COLOR)
            )
            color = caster.render(color_cam).color
        stamp = int(round(t_us + self.offset_us[cam.name] + self.rng.normal(0.0, 1e3 * self.cfg.jitter_ms)))
        accel = tuple(float(a) for a in cam.camera_to_world[:3, :3].T @ [0.0, 0.0, GRAVITY])
        self.writers[cam.name].write_capture(stamp, depth_mm, ir, color, imu=ImuSample(stamp, accel))

    def close(self) -> None:
        for w in self.writers.values():
            w.close()


def _times(start_us: float, fps: float) -> Iterator[int]:
    k = 0
    while True:
        yield int(round(start_us + 1e6 * k / fps))
        k += 1


def write_calibration_recordings(folder: Path, cameras: list[Camera], cfg: RecordingConfig, seed: int) -> list[dict]:
    """The board sequence, one recording per camera in ``folder``; returns the board poses for truth.json."""
    texture = BoardTexture.of(cfg.board)
    rng = np.random.default_rng([seed, 1])
    recorder = _Recorder(
        folder, cameras, dataclasses.replace(cfg, late_start=(), color=cfg.calibration_color), seed + 1
    )
    poses = []
    try:
        for pose, t_us in zip(board_path(cfg.board, cfg.board_poses), _times(_START_US, cfg.fps)):
            caster = Raycaster(corridor_scene(None, extra=[board_object(cfg.board, pose)]))
            for cam in cameras:
                view = print_board(caster.render(cam), texture, pose)
                recorder.write(cam, view, simulate_depth(view, rng), caster, t_us)
            poses.append({"time_s": t_us * 1e-6, "board_to_world": pose.tolist()})
    finally:
        recorder.close()
    return poses


def write_synth_recordings(
    out: str | os.PathLike, model: ModelData, cfg: SynthConfig, rec: RecordingConfig = RecordingConfig()
) -> tuple[dict, list[dict[str, float]]]:
    """The dataset (one rig for all goats) and its recordings under ``out/recordings``; returns what
    :func:`goatlab.synth.dataset.write_dataset` returns."""
    root = Path(out)
    folder = root / "recordings"
    cameras = corridor_cameras(cfg.views, np.random.default_rng([cfg.seed, 7]))
    board = write_calibration_recordings(folder / "calibration", cameras, rec, cfg.seed)
    recorder = _Recorder(folder, cameras, rec, cfg.seed)
    captures: list[dict] = []
    clock = _times(_START_US, rec.fps)
    try:
        empty = Raycaster(corridor_scene(None))
        rng = np.random.default_rng([cfg.seed, 2])
        for _ in range(rec.background_captures):
            t_us = next(clock)
            for cam in cameras:
                view = empty.render(cam)
                recorder.write(cam, view, simulate_depth(view, rng), empty, t_us)
            captures.append({"time_s": t_us * 1e-6, "frame": None})
        last_goat: list[str | None] = [None]

        def on_frame(rel: str):
            nonlocal clock
            goat = rel.split("/")[0]
            if last_goat[0] is not None and goat != last_goat[0]:
                t_next = next(clock)
                clock = _times(t_next + 1e6 * rec.gap_s, rec.fps)
            last_goat[0] = goat
            t_us = next(clock)
            captures.append({"time_s": t_us * 1e-6, "frame": rel})
            return lambda cam, view, depth, caster: recorder.write(cam, view, depth, caster, t_us)

        index, timings = write_dataset(root, model, cfg, cameras=cameras, on_frame=on_frame)
    finally:
        recorder.close()
    write_cameras(folder / "cameras.json", cameras, keep_previous=False)
    truth = {
        "format": TRUTH_FORMAT,
        "fps": rec.fps,
        "cameras": [c.to_json() for c in cameras],
        "clock_offsets_ms": {k: v * 1e-3 for k, v in recorder.offset_us.items()},
        "captures": captures,
        "board": rec.board.to_json(),
        "board_poses": board,
    }
    atomic_write_text(folder / "truth.json", json.dumps(truth, indent=1) + "\n", keep_previous=False)
    return index, timings
