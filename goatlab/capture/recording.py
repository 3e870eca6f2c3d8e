"""Azure Kinect recordings (``.mkv``, as written by k4arecorder or pyk4a) read with PyAV, without the SDK.

A recording is a Matroska file with a colour track (MJPG, or NV12 / YUY2), a depth track (16-bit
big-endian 'b16g' images, millimetres along the optical axis, 0 = no reading), an IR track (the
same, amplitude), an IMU track (not read) and the device's calibration as an attachment
(``calibration.json``, the format of :func:`read_calibration_json`). :func:`open_recording` indexes
the captures (one pass over the packets, nothing decoded) and gives :class:`RecordedFrame` objects,
whose ``frame`` is an ordinary :class:`goatlab.capture.frames.RGBDFrame`:

- **depth** is undistorted to a pinhole image: each pixel of the pinhole image takes the reading of
  the raw pixel its ray falls on (``cv2.remap``, nearest neighbour, so no depth is ever a mixture of
  two surfaces; the value, z along the optical axis, is the same in both images). The pinhole camera
  keeps the calibrated focal lengths and principal point (:attr:`Recording.intrinsics`), so a frame
  folder written from it has the ordinary pinhole ``intrinsics.json``. Near the image corners, where
  the lens compresses most, a few raw pixels are not used.
- **colour** is registered to the depth image: every pinhole depth pixel with a reading is
  back-projected, moved into the colour camera (``depth_to_color``) and projected with the colour
  lens model (Brown-Conrady, ``cv2.projectPoints``); the colour image is sampled there (bilinear).
  Pixels with no depth, or whose point the colour camera does not see, are black. Occlusion is not
  handled: a surface the colour camera cannot see takes the colour of what hides it.
- **IR** is undistorted like the depth.

A capture is a depth image; colour and IR images are matched to it by timestamp (nearest, within half
a frame interval); a capture without colour has a black colour image.
"""

from __future__ import annotations

import dataclasses
import json
import os
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np

from goatlab import tolerances as tol
from goatlab.capture.cameras import Intrinsics
from goatlab.capture.frames import RGBDFrame
from goatlab.closing import Closing
from goatlab.io.errors import GoatlabInputError

CALIBRATION_ATTACHMENT = "calibration.json"
BROWN_CONRADY = "CALIBRATION_LensDistortionModelBrownConrady"
DEPTH_LOCATION, COLOR_LOCATION = "CALIBRATION_CameraLocationD0", "CALIBRATION_CameraLocationPV0"
# Output (width, height) -> (calibration image binned resolution, crop offset), from the SDK's
# transformation_get_mode_specific_camera_calibration. Depth: NFOV unbinned / 2x2 binned, WFOV 2x2
# binned / unbinned (and passive IR); colour: 720p ... 3072p, for the 4096 x 3072 sensor.
DEPTH_MODES: dict[tuple[int, int], tuple[tuple[int, int], tuple[int, int]]] = {
    (640, 576): ((1024, 1024), (192, 180)), (320, 288): ((512, 512), (96, 90)),
    (512, 512): ((512, 512), (0, 0)), (1024, 1024): ((1024, 1024), (0, 0)),
}  # fmt: skip
COLOR_MODES: dict[tuple[int, int], tuple[tuple[int, int], tuple[int, int]]] = {
    (1280, 720): ((1280, 960), (0, 120)), (1920, 1080): ((1920, 1440), (0, 180)),
    (2560, 1440): ((2560, 1920), (0, 240)), (2048, 1536): ((2048, 1536), (0, 0)),
    (3840, 2160): ((3840, 2880), (0, 360)), (4096, 3072): ((4096, 3072), (0, 0)),
}  # fmt: skip
_SENSORS = {DEPTH_LOCATION: (1024, 1024), COLOR_LOCATION: (4096, 3072)}  # (width, height) the tables assume
_TRACK_TAGS = {"depth": "K4A_DEPTH_TRACK", "color": "K4A_COLOR_TRACK", "ir": "K4A_IR_TRACK"}
_DEFAULT_INTERVAL_S = 1 / 30  # the frame interval assumed for a one-capture recording


@dataclasses.dataclass(frozen=True)
class LensCalibration:
    """One camera of the device in one mode.

    Attributes:
        intrinsics: image size and pinhole parameters (pixels, pixel centres at integer coordinates).
        distortion: (8,) float, Brown-Conrady coefficients in OpenCV's rational order
            ``(k1, k2, p1, p2, k3, k4, k5, k6)``.
        metric_radius: the radius (on the z = 1 plane) within which the model is valid; 0 = not given.
    """

    intrinsics: Intrinsics
    distortion: np.ndarray
    metric_radius: float


@dataclasses.dataclass(frozen=True)
class KinectCalibration:
    """The calibration of an Azure Kinect in one depth mode and colour resolution.

    Attributes:
        depth: the depth (and IR) camera.
        color: the colour camera, None when there is no colour track.
        depth_to_color: (4, 4) float rigid transform from depth-camera to colour-camera coordinates
            (OpenCV frames), metres.
    """

    depth: LensCalibration
    color: LensCalibration | None
    depth_to_color: np.ndarray


def read_calibration_json(
    data: str | bytes, depth_size: tuple[int, int], color_size: tuple[int, int] | None, source: str = "calibration"
) -> KinectCalibration:
    """Parse the device calibration (the ``calibration.json`` attachment, or pyk4a's ``calibration_raw``).

    Each camera's ``ModelParameters`` are, normalised by the sensor size, ``cx, cy, fx, fy, k1-k6,
    codx, cody, p2, p1``; the mode's crop and binning (:data:`DEPTH_MODES`, :data:`COLOR_MODES`) turn
    them into pixels as the SDK does (``cx = cx_n * binned_width - crop_x - 0.5``). ``Rt`` of the colour
    camera maps depth-camera to colour-camera coordinates (translation in metres).

    Args:
        data: the JSON text.
        depth_size: (width, height) of the depth images (gives the depth mode).
        color_size: (width, height) of the colour images, or None without colour.
        source: what to name in error messages.

    Raises:
        GoatlabInputError: not JSON, a camera or field missing, an unknown image size or lens model.
    """
    try:
        cameras = json.loads(data)["CalibrationInformation"]["Cameras"]
        by_location = {c["Location"]: c for c in cameras}
    except (ValueError, KeyError, TypeError) as e:
        raise GoatlabInputError(f"{source}: not an Azure Kinect calibration ({type(e).__name__}: {e})") from None
    depth = _lens(by_location, DEPTH_LOCATION, depth_size, DEPTH_MODES, source)
    if color_size is None:
        return KinectCalibration(depth, None, np.eye(4))
    color = _lens(by_location, COLOR_LOCATION, color_size, COLOR_MODES, source)
    try:
        rt = by_location[COLOR_LOCATION]["Rt"]
        depth_to_color = np.eye(4)
        depth_to_color[:3, :3] = np.asarray(rt["Rotation"], dtype=np.float64).reshape(3, 3)
        depth_to_color[:3, 3] = np.asarray(rt["Translation"], dtype=np.float64).reshape(3)
    except (KeyError, TypeError, ValueError) as e:
        raise GoatlabInputError(f"{source}: colour camera extrinsics unreadable ({type(e).__name__}: {e})") from None
    return KinectCalibration(depth, color, depth_to_color)


def _lens(
    by_location: dict[str, Any], location: str, size: tuple[int, int], modes: dict, source: str
) -> LensCalibration:
    """One camera's mode-specific calibration (see :func:`read_calibration_json`)."""
    if location not in by_location:
        raise GoatlabInputError(f"{source}: no camera {location}")
    if size not in modes:
        raise GoatlabInputError(f"{source}: no Azure Kinect mode makes {size[0]}x{size[1]} images ({location})")
    cam = by_location[location]
    try:
        model, params = cam["Intrinsics"]["ModelType"], [float(p) for p in cam["Intrinsics"]["ModelParameters"]]
        sensor, radius = (int(cam["SensorWidth"]), int(cam["SensorHeight"])), float(cam["MetricRadius"])
    except (KeyError, TypeError, ValueError) as e:
        raise GoatlabInputError(f"{source}: camera {location} unreadable ({type(e).__name__}: {e})") from None
    if model != BROWN_CONRADY or len(params) != 14:
        raise GoatlabInputError(f"{source}: camera {location} has lens model {model!r} with {len(params)} "
                                f"parameters, expected {BROWN_CONRADY!r} with 14")  # fmt: skip
    if sensor != _SENSORS[location]:
        raise GoatlabInputError(f"{source}: camera {location} is calibrated for a {sensor[0]}x{sensor[1]} "
                                f"sensor, expected {_SENSORS[location][0]}x{_SENSORS[location][1]}")  # fmt: skip
    cx, cy, fx, fy, k1, k2, k3, k4, k5, k6, codx, cody, p2, p1 = params
    if codx != 0 or cody != 0:
        raise GoatlabInputError(f"{source}: camera {location} has a centre of distortion off the axis, not supported")
    (bw, bh), (ox, oy) = modes[size]
    intrinsics = Intrinsics(size[0], size[1], fx * bw, fy * bh, cx * bw - ox - 0.5, cy * bh - oy - 0.5)
    return LensCalibration(intrinsics, np.array([k1, k2, p1, p2, k3, k4, k5, k6]), radius)


class DepthRegistration:
    """Undistortion of depth images and registration of colour to them, for one calibration.

    The colour camera's lens model is tabulated once: a pinhole canvas spanning its field of view
    holds, per canvas pixel, where that ray lands in the colour image (``cv2.initUndistortRectifyMap``);
    a frame's points are projected onto the canvas (pinhole) and looked up there. The same result as
    ``cv2.projectPoints`` per point (to well under a pixel), twenty times faster.

    Args:
        calibration: the device's calibration (its ``color`` may be None: then no registration).
    """

    def __init__(self, calibration: KinectCalibration) -> None:
        self.calibration = calibration
        lens = calibration.depth
        self.intrinsics = lens.intrinsics
        k = lens.intrinsics.matrix
        size = (lens.intrinsics.width, lens.intrinsics.height)
        self._maps = cv2.initUndistortRectifyMap(k, lens.distortion, None, k, size, cv2.CV_32FC1)
        if calibration.color is not None:
            to_color = calibration.depth_to_color
            self._rays_in_color = (lens.intrinsics.pixel_rays() @ to_color[:3, :3].T).astype(np.float32)
            self._canvas, self._canvas_maps = _color_canvas(calibration.color)

    def undistort(self, image: np.ndarray) -> np.ndarray:
        """(H, W) raw depth or IR image -> the pinhole image of :attr:`intrinsics` (nearest neighbour, 0 outside)."""
        return cv2.remap(image, *self._maps, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def register_color(self, depth_mm: np.ndarray, color: np.ndarray) -> np.ndarray:
        """Colour sampled at each pixel of an undistorted depth image.

        Args:
            depth_mm: (H, W) uint16, millimetres, the pinhole image of :attr:`intrinsics`.
            color: (Hc, Wc, 3) uint8 RGB, the colour camera's image.

        Returns:
            (H, W, 3) uint8 RGB; black where there is no depth or the colour camera does not see the point.
        """
        if self.calibration.color is None:
            raise ValueError("this calibration has no colour camera")
        z = depth_mm.astype(np.float32) * np.float32(1e-3)
        points = self._rays_in_color * z[..., None] + self.calibration.depth_to_color[:3, 3].astype(np.float32)
        ahead = (z > 0) & (points[..., 2] > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = self._canvas.project(points.reshape(-1, 3)).reshape(depth_mm.shape + (2,)).astype(np.float32)
        uv[~ahead] = -1.0
        where = [cv2.remap(m, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1)
                 for m in self._canvas_maps]  # fmt: skip
        registered = cv2.remap(color, where[0], where[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        registered[~ahead] = 0
        return registered


def _color_canvas(lens: LensCalibration) -> tuple[Intrinsics, tuple[np.ndarray, np.ndarray]]:
    """A pinhole canvas spanning the colour camera's field of view, and per canvas pixel the colour
    image pixel its ray lands on (two (Hn, Wn) float32 maps; -1 outside the field of view, where the
    distortion polynomial, past its valid range, could fold rays back into the image)."""
    k, w, h = lens.intrinsics.matrix, lens.intrinsics.width, lens.intrinsics.height
    edge = np.concatenate([np.stack([np.linspace(0, w - 1, 64), np.full(64, 0.0)], 1),
                           np.stack([np.full(64, w - 1.0), np.linspace(0, h - 1, 64)], 1),
                           np.stack([np.linspace(w - 1, 0, 64), np.full(64, h - 1.0)], 1),
                           np.stack([np.full(64, 0.0), np.linspace(h - 1, 0, 64)], 1)])  # fmt: skip
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, tol.UNDISTORT_EPS)
    rays = cv2.undistortPoints(edge[:, None, :], k, lens.distortion, criteria=criteria).reshape(-1, 2)
    fx, fy = lens.intrinsics.fx, lens.intrinsics.fy
    lo, hi = rays.min(axis=0), rays.max(axis=0)
    canvas = Intrinsics(int(np.ceil((hi[0] - lo[0]) * fx)) + 3, int(np.ceil((hi[1] - lo[1]) * fy)) + 3,
                        fx, fy, 1.0 - lo[0] * fx, 1.0 - lo[1] * fy)  # fmt: skip
    size = (canvas.width, canvas.height)
    maps = cv2.initUndistortRectifyMap(k, lens.distortion, None, canvas.matrix, size, cv2.CV_32FC1)
    inside = np.zeros(canvas.shape, dtype=np.uint8)
    cv2.fillPoly(inside, [np.round(canvas.project(np.c_[rays, np.ones(len(rays))])).astype(np.int32)], 1)
    for m in maps:
        m[inside == 0] = -1.0
    return canvas, maps


@dataclasses.dataclass(eq=False)
class RecordedFrame:
    """One capture of a recording.

    Attributes:
        index: its position in the recording (0 = first capture with depth).
        timestamp_s: its depth image's timestamp, seconds on the recording's clock.
        frame: undistorted depth, registered colour (black without a colour image), pinhole intrinsics.
        ir: (H, W) uint16 IR amplitude, undistorted like the depth; None without an IR image.
    """

    index: int
    timestamp_s: float
    frame: RGBDFrame
    ir: np.ndarray | None


class RecordingWarning(UserWarning):
    """A recording was read in part (it ends in a damaged or cut-off part)."""


class Recording(Closing):
    """An opened Azure Kinect recording: ``len()``, iteration and :meth:`frame` give :class:`RecordedFrame`.

    Use :func:`open_recording`; close with :meth:`close` or a ``with`` block.

    Attributes:
        path: the file.
        calibration: the device calibration, for this recording's modes.
        intrinsics: the pinhole intrinsics of the frames' depth images.
        timestamps_s: (N,) float, each capture's depth timestamp, seconds.
    """

    def __init__(self, path: Path, container: av.container.InputContainer, streams: dict[str, av.stream.Stream],
                 calibration: KinectCalibration) -> None:  # fmt: skip
        self.path = path
        self.calibration = calibration
        self._container = container
        self._streams = streams
        self._registration = DepthRegistration(calibration)
        self.intrinsics = self._registration.intrinsics
        pts: dict[str, list[int]] = {name: [] for name in streams}
        kind = {s.index: name for name, s in streams.items()}
        try:
            for packet in container.demux(*streams.values()):
                if packet.size and packet.pts is not None:
                    pts[kind[packet.stream.index]].append(packet.pts)
        except av.error.FFmpegError as e:  # a recording cut short (a crash, a full disk): keep what is whole
            warnings.warn(f"{path}: the file ends in a damaged or cut-off part ({e.strerror}); reading "
                          f"the {len(pts['depth'])} captures before it", RecordingWarning, stacklevel=3)  # fmt: skip
        self._pts = {name: np.array(sorted(p), dtype=np.int64) for name, p in pts.items()}
        if len(self._pts["depth"]) == 0:
            raise GoatlabInputError(f"{path}: the depth track holds no image")
        base = streams["depth"].time_base
        self.timestamps_s = self._pts["depth"] * float(base)
        interval = np.median(np.diff(self.timestamps_s)) if len(self.timestamps_s) > 1 else _DEFAULT_INTERVAL_S
        # A file cut at a packet's end reads whole: its header's duration (the last capture and at most
        # one interval, as written) tells (not for one capture: no interval to go by).
        header_s = None if container.duration is None else container.duration / av.time_base
        if len(self) > 1 and header_s is not None and header_s > self.timestamps_s[-1] + 1.5 * interval:
            warnings.warn(f"{path}: the file ends at {self.timestamps_s[-1]:.3f} s, before the {header_s:.3f} s "
                          f"its header gives (cut short); reading the {len(self)} captures before it",
                          RecordingWarning, stacklevel=3)  # fmt: skip
        self._match = {name: self._nearest(name, interval / 2) for name in streams if name != "depth"}

    def _nearest(self, name: str, tolerance_s: float) -> np.ndarray:
        """(N,) int64: pts of the ``name`` image nearest each capture's depth image, -1 where none is
        within ``tolerance_s``."""
        theirs = self._pts[name] * float(self._streams[name].time_base)
        if len(theirs) == 0:
            return np.full(len(self), -1, dtype=np.int64)
        after = np.clip(np.searchsorted(theirs, self.timestamps_s), 0, len(theirs) - 1)
        before = np.clip(after - 1, 0, len(theirs) - 1)
        gap_before, gap_after = np.abs(theirs[before] - self.timestamps_s), np.abs(theirs[after] - self.timestamps_s)
        nearest = np.where(gap_before <= gap_after, before, after)
        return np.where(np.minimum(gap_before, gap_after) <= tolerance_s, self._pts[name][nearest], -1)

    def __len__(self) -> int:
        return len(self._pts["depth"])

    def __iter__(self) -> Iterator[RecordedFrame]:
        """The captures in order (one pass over the file; one iteration at a time)."""
        return self._read(0, len(self))

    def frame(self, index: int) -> RecordedFrame:
        """The capture at ``index`` (negative counts from the end; IndexError outside the recording)."""
        if not -len(self) <= index < len(self):
            raise IndexError(f"{self.path}: capture {index} of {len(self)}")
        return next(self._read(index % len(self), index % len(self) + 1))

    def close(self) -> None:
        """Close the file."""
        self._container.close()

    def _read(self, start: int, stop: int) -> Iterator[RecordedFrame]:
        """Captures ``start`` to ``stop - 1`` in order, from one pass over the file's packets."""
        wanted: dict[tuple[str, int], list[int]] = {}  # (track, pts) -> the captures that use that image
        for i in range(start, stop):
            wanted.setdefault(("depth", int(self._pts["depth"][i])), []).append(i)
            for name, match in self._match.items():
                if match[i] >= 0:
                    wanted.setdefault((name, int(match[i])), []).append(i)
        need = {i: 1 + sum(int(match[i] >= 0) for match in self._match.values()) for i in range(start, stop)}
        self._rewind(start)
        kind = {s.index: name for name, s in self._streams.items()}
        parts: dict[int, dict[str, np.ndarray]] = {}
        i = start
        try:
            for packet in self._container.demux(*self._streams.values()):
                name = kind[packet.stream.index]
                users = wanted.get((name, packet.pts), []) if packet.size else []
                if not users:
                    continue
                image = self._decode(name, packet)
                for user in users:
                    parts.setdefault(user, {})[name] = image
                while i < stop and len(parts.get(i, {})) == need[i]:
                    yield self._assemble(i, parts.pop(i))
                    i += 1
                if i == stop:
                    return
        except av.error.FFmpegError as e:
            raise GoatlabInputError(f"{self.path}: capture {i} does not read ({e.strerror}; "
                                    "the file may be truncated)") from None  # fmt: skip
        raise GoatlabInputError(f"{self.path}: capture {i} is incomplete (the file may be truncated)")

    def _rewind(self, start: int) -> None:
        """Go back to just before capture ``start``: to the previous capture's depth image (a seek
        lands on the depth packet itself, and the colour and IR images of capture ``start`` may be
        stored just before its depth image). A file without a usable index (cut short) is opened
        again and read from its start instead."""
        try:
            if start == 0:
                self._container.seek(0)
            else:
                self._container.seek(int(self._pts["depth"][start - 1]), stream=self._streams["depth"], backward=True)
            return
        except av.error.FFmpegError:
            pass
        indices = {name: s.index for name, s in self._streams.items()}
        self._container.close()
        self._container = av.open(str(self.path))
        self._streams = {name: self._container.streams[i] for name, i in indices.items()}

    def _decode(self, name: str, packet: av.Packet) -> np.ndarray:
        """A packet's image: (H, W) uint16 for depth and IR (big-endian in the file), (H, W, 3) uint8 RGB colour."""
        ctx = self._streams[name].codec_context
        if name == "color":
            try:
                frames = packet.decode()
            except av.error.FFmpegError:
                frames = []
            if not frames:
                raise GoatlabInputError(f"{self.path}: the colour image at {packet.pts} does not decode")
            return frames[0].to_ndarray(format="rgb24")
        raw = bytes(packet)
        if len(raw) != 2 * ctx.width * ctx.height:
            raise GoatlabInputError(f"{self.path}: a {name} image has {len(raw)} bytes, expected "
                                    f"{2 * ctx.width * ctx.height} (16-bit {ctx.width}x{ctx.height})")  # fmt: skip
        return np.frombuffer(raw, dtype=">u2").reshape(ctx.height, ctx.width).astype(np.uint16)

    def _assemble(self, i: int, images: dict[str, np.ndarray]) -> RecordedFrame:
        depth = self._registration.undistort(images["depth"])
        if "color" in images:
            color = self._registration.register_color(depth, images["color"])
        else:
            color = np.zeros(depth.shape + (3,), dtype=np.uint8)
        ir = self._registration.undistort(images["ir"]) if "ir" in images else None
        return RecordedFrame(i, float(self.timestamps_s[i]), RGBDFrame(depth, color, self.intrinsics), ir)


def open_recording(path: str | os.PathLike) -> Recording:
    """Open an Azure Kinect ``.mkv`` recording (see the module docstring).

    Raises:
        GoatlabInputError: missing file, not a Matroska file, no depth track, no or a bad calibration
            attachment, an image size no Azure Kinect mode makes. The message names the file.
    """
    p = Path(path)
    if not p.is_file():
        raise GoatlabInputError(f"{p}: file not found")
    try:
        container = av.open(str(p))
    except av.error.FFmpegError as e:
        raise GoatlabInputError(f"{p}: not a readable Matroska (.mkv) recording ({e.strerror})") from None
    try:
        if "matroska" not in container.format.name:
            raise GoatlabInputError(f"{p}: a {container.format.name} file, not a Matroska (.mkv) recording")
        streams = {name: s for s in container.streams.video for name, tag in _TRACK_TAGS.items() if tag in s.metadata}
        if "depth" not in streams:
            raise GoatlabInputError(f"{p}: no Azure Kinect depth track (a stream tagged {_TRACK_TAGS['depth']})")
        attachment = next((s for s in container.streams if s.type == "attachment"
                           and s.metadata.get("filename") == CALIBRATION_ATTACHMENT), None)  # fmt: skip
        if attachment is None:
            raise GoatlabInputError(f"{p}: no {CALIBRATION_ATTACHMENT} attachment (the device calibration)")
        size = {name: (s.codec_context.width, s.codec_context.height) for name, s in streams.items()}
        source = f"{p} ({CALIBRATION_ATTACHMENT})"
        calibration = read_calibration_json(attachment.data, size["depth"], size.get("color"), source)
        return Recording(p, container, streams, calibration)
    except BaseException:
        container.close()
        raise
