"""Write Azure Kinect-style Matroska recordings (``.mkv``), as k4arecorder lays them out.

The file holds what :mod:`goatlab.capture.recording` reads from a real device's recording, in the
same structure (checked against the real one in ``tests/test_mkv_writer.py``):

- EBML header (DocType ``matroska``, version 2), one Segment with a SeekHead, Info (TimestampScale
  1000 ns, so timestamps are whole microseconds, title ``Azure Kinect``), Tracks, Attachments, Tags,
  one Cluster per capture and Cues;
- tracks ``COLOR`` (``V_MS/VFW/FOURCC``, FOURCC ``MJPG``: one JPEG per frame), ``DEPTH`` and ``IR``
  (``V_MS/VFW/FOURCC``, FOURCC ``b16g``: 16-bit big-endian grey, millimetres for depth) and ``IMU``
  (``S_K4A/IMU``: 40-byte samples, accelerometer and gyroscope timestamps in ns and three float32
  values each), each with a BITMAPINFOHEADER as CodecPrivate and the SDK's tags (``K4A_DEPTH_TRACK``,
  ``K4A_DEPTH_MODE`` ...);
- the device calibration as the attachment ``calibration.json`` (tagged ``K4A_CALIBRATION_FILE``),
  and the recording tags ``K4A_DEVICE_SERIAL_NUMBER``, ``K4A_WIRED_SYNC_MODE``,
  ``K4A_START_OFFSET_NS`` (the device timestamp of the file's zero), ``K4A_DEPTH_DELAY_NS``.

Why not PyAV: FFmpeg's Matroska muxer (what PyAV writes with) fixes the timestamp scale at 1 ms,
so device timestamps would lose their microseconds; it stores MJPEG as ``V_MJPEG`` rather than the
SDK's ``V_MS/VFW/FOURCC``, and drops the ``b16g`` FOURCC of raw 16-bit tracks (it accepts them only
with ``allow_raw_vfw``, and then without the tag the SDK and this project's reader rely on). EBML
is a simple tag-length-value format (RFC 8794), so the few elements needed are written here; the
JPEG images come from OpenCV.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import struct
import zlib
from pathlib import Path
from typing import BinaryIO

import cv2
import numpy as np

from goatlab.capture.cameras import Intrinsics
from goatlab.capture.recording import (
    BROWN_CONRADY,
    CALIBRATION_ATTACHMENT,
    COLOR_LOCATION,
    COLOR_MODES,
    DEPTH_LOCATION,
    DEPTH_MODES,
)
from goatlab.closing import Closing

# Matroska element ids (RFC 8794 / the Matroska specification), as their encoded bytes' integer value.
EBML, DOC_TYPE, DOC_TYPE_VERSION, DOC_TYPE_READ_VERSION = 0x1A45DFA3, 0x4282, 0x4287, 0x4285
EBML_VERSION, EBML_READ_VERSION, EBML_MAX_ID_LENGTH, EBML_MAX_SIZE_LENGTH = 0x4286, 0x42F7, 0x42F2, 0x42F3
SEGMENT, SEEK_HEAD, SEEK, SEEK_ID, SEEK_POSITION, VOID, CRC32 = (
    0x18538067,
    0x114D9B74,
    0x4DBB,
    0x53AB,
    0x53AC,
    0xEC,
    0xBF,
)
INFO, TIMESTAMP_SCALE, MUXING_APP, WRITING_APP, DATE_UTC, TITLE, DURATION = (
    0x1549A966,
    0x2AD7B1,
    0x4D80,
    0x5741,
    0x4461,
    0x7BA9,
    0x4489,
)
TRACKS, TRACK_ENTRY, TRACK_NUMBER, TRACK_UID, TRACK_TYPE, CODEC_ID, NAME = (
    0x1654AE6B,
    0xAE,
    0xD7,
    0x73C5,
    0x83,
    0x86,
    0x536E,
)
CODEC_PRIVATE, DEFAULT_DURATION, VIDEO, PIXEL_WIDTH, PIXEL_HEIGHT = 0x63A2, 0x23E383, 0xE0, 0xB0, 0xBA
ATTACHMENTS, ATTACHED_FILE, FILE_NAME, FILE_MIME_TYPE, FILE_DATA, FILE_UID = (
    0x1941A469,
    0x61A7,
    0x466E,
    0x4660,
    0x465C,
    0x46AE,
)
TAGS, TAG, TARGETS, TARGET_TYPE, TAG_TRACK_UID, TAG_ATTACHMENT_UID = 0x1254C367, 0x7373, 0x63C0, 0x63CA, 0x63C5, 0x63C6
SIMPLE_TAG, TAG_NAME, TAG_STRING = 0x67C8, 0x45A3, 0x4487
CLUSTER, CLUSTER_TIMESTAMP, SIMPLE_BLOCK, BLOCK_GROUP, BLOCK, BLOCK_DURATION = 0x1F43B675, 0xE7, 0xA3, 0xA0, 0xA1, 0x9B
CUES, CUE_POINT, CUE_TIME, CUE_TRACK_POSITIONS, CUE_TRACK, CUE_CLUSTER_POSITION = (
    0x1C53BB6B,
    0xBB,
    0xB3,
    0xB7,
    0xF7,
    0xF1,
)

TIMESTAMP_SCALE_NS = 1000  # as k4arecorder: timestamps in microseconds
VFW = "V_MS/VFW/FOURCC"
IMU_CODEC = "S_K4A/IMU"
_SEEK_HEAD_SPACE = 120  # bytes kept for the SeekHead (filled in on close)
_MATROSKA_EPOCH = datetime.datetime(2001, 1, 1, tzinfo=datetime.timezone.utc)
_UNKNOWN_SIZE_8 = b"\x01\xff\xff\xff\xff\xff\xff\xff"


def _id(element: int) -> bytes:
    return element.to_bytes((element.bit_length() + 7) // 8, "big")


def _size(n: int, width: int | None = None) -> bytes:
    """The EBML variable-length size of ``n`` (shortest, or ``width`` bytes)."""
    length = width or next(k for k in range(1, 9) if n < (1 << (7 * k)) - 1)
    return (n | (1 << (7 * length))).to_bytes(length, "big")


def _el(element: int, payload: bytes) -> bytes:
    return _id(element) + _size(len(payload)) + payload


def _uint(element: int, value: int) -> bytes:
    return _el(element, value.to_bytes(max(1, (value.bit_length() + 7) // 8), "big"))


def _str(element: int, value: str) -> bytes:
    return _el(element, value.encode("utf-8"))


def _master(element: int, *children: bytes, crc: bool = False) -> bytes:
    """A master element; with ``crc`` its first child is a CRC-32 of the others (as libmatroska writes)."""
    body = b"".join(children)
    if crc:
        body = _el(CRC32, struct.pack("<I", zlib.crc32(body))) + body
    return _el(element, body)


def _void(total: int) -> bytes:
    """A Void element of exactly ``total`` bytes (at least 2)."""
    for width in (1, 8):
        n = total - 1 - width
        if n >= 0 and n < (1 << (7 * width)) - 1:
            return _id(VOID) + _size(n, width) + bytes(n)
    raise ValueError(f"no Void element is {total} bytes long")


def bitmap_info_header(width: int, height: int, bits: int, fourcc: str, image_size: int) -> bytes:
    """The 40-byte BITMAPINFOHEADER the SDK stores as a video track's CodecPrivate."""
    return struct.pack("<IiiHH4sIiiII", 40, width, height, 1, bits, fourcc.encode("ascii"), image_size, 0, 0, 0, 0)


@dataclasses.dataclass(frozen=True)
class ImuSample:
    """One IMU reading (the track ``S_K4A/IMU``): accelerometer (m/s^2) and gyroscope (rad/s), each
    with its device timestamp (microseconds, as the recording's timestamps)."""

    timestamp_us: int
    accel: tuple[float, float, float]
    gyro: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def pack(self, start_offset_ns: int) -> bytes:
        ts_ns = self.timestamp_us * 1000 + start_offset_ns
        return struct.pack("<Q3fQ3f", ts_ns, *self.accel, ts_ns, *self.gyro)


@dataclasses.dataclass(frozen=True)
class RecordingInfo:
    """What a recording says about its device.

    Attributes:
        calibration_json: the device calibration (``calibration.json``, the SDK's format).
        depth_size: (width, height) of depth and IR images; color_size: of colour images, None = no colour.
        fps: frame rate (the tracks' default duration).
        serial: the device serial number.
        start_offset_ns: device timestamp of the file's time zero, nanoseconds.
        sync_mode: ``STANDALONE``, ``MASTER`` or ``SUBORDINATE``.
        depth_mode, color_mode: the SDK's names of the modes.
        date: the recording's start (UTC).
    """

    calibration_json: str
    depth_size: tuple[int, int] = (640, 576)
    color_size: tuple[int, int] | None = (1280, 720)
    fps: float = 30.0
    serial: str = "000000000000"
    start_offset_ns: int = 0
    sync_mode: str = "STANDALONE"
    depth_mode: str = "NFOV_UNBINNED"
    color_mode: str = "MJPG_720P"
    date: datetime.datetime = datetime.datetime(2026, 1, 1, tzinfo=datetime.timezone.utc)


class KinectMkvWriter(Closing):
    """Write one recording, capture by capture (:meth:`write_capture`), then :meth:`close`.

    Args:
        path: the ``.mkv`` to write (replaced if it exists).
        info: the device and its modes.
        uid_seed: seed of the tracks' and attachment's random 64-bit UIDs.
    """

    def __init__(self, path: str | os.PathLike, info: RecordingInfo, uid_seed: int = 0) -> None:
        self.path = Path(path)
        self.info = info
        rng = np.random.default_rng(uid_seed)
        self._uids = {k: int(rng.integers(1, 2**63 - 1)) for k in ("color", "depth", "ir", "imu", "attachment")}
        self._tracks = {
            name: i + 1 for i, name in enumerate((["color"] if info.color_size else []) + ["depth", "ir", "imu"])
        }
        self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 (closed by close())
        self._cues: list[tuple[int, int]] = []  # (cluster timestamp us, position in the segment)
        self._last_us = 0
        self._header()

    def _header(self) -> None:
        f = self._file
        f.write(
            _master(
                EBML,
                _uint(EBML_VERSION, 1),
                _uint(EBML_READ_VERSION, 1),
                _uint(EBML_MAX_ID_LENGTH, 4),
                _uint(EBML_MAX_SIZE_LENGTH, 8),
                _str(DOC_TYPE, "matroska"),
                _uint(DOC_TYPE_VERSION, 2),
                _uint(DOC_TYPE_READ_VERSION, 2),
            )
        )
        f.write(_id(SEGMENT) + _UNKNOWN_SIZE_8)
        self._segment_start = f.tell()
        f.write(_void(_SEEK_HEAD_SPACE))
        self._positions: dict[int, int] = {}
        date_ns = int((self.info.date - _MATROSKA_EPOCH).total_seconds() * 1e9)
        self._positions[INFO] = f.tell() - self._segment_start
        info = [
            _uint(TIMESTAMP_SCALE, TIMESTAMP_SCALE_NS),
            _str(MUXING_APP, "goatlab"),
            _str(WRITING_APP, "goatlab synth"),
            _el(DATE_UTC, struct.pack(">q", date_ns)),
            _str(TITLE, "Azure Kinect"),
        ]
        body = b"".join(info)
        # Duration (float64) is the last child, patched on close; no CRC (it would go stale).
        self._duration_at = f.tell() + len(_id(INFO)) + len(_size(len(body) + 11)) + len(body) + 3
        f.write(_el(INFO, body + _el(DURATION, struct.pack(">d", 0.0))))
        self._positions[TRACKS] = f.tell() - self._segment_start
        f.write(_master(TRACKS, *self._track_entries(), crc=True))
        self._positions[ATTACHMENTS] = f.tell() - self._segment_start
        f.write(
            _master(
                ATTACHMENTS,
                _master(
                    ATTACHED_FILE,
                    _str(FILE_NAME, CALIBRATION_ATTACHMENT),
                    _str(FILE_MIME_TYPE, "application/octet-stream"),
                    _el(FILE_DATA, self.info.calibration_json.encode("utf-8")),
                    _uint(FILE_UID, self._uids["attachment"]),
                ),
            )
        )
        self._positions[TAGS] = f.tell() - self._segment_start
        f.write(_master(TAGS, *self._tags(), crc=True))

    def _track_entries(self) -> list[bytes]:
        info, entries = self.info, []
        frame_ns = int(round(1e9 / info.fps))
        w, h = info.depth_size
        video = {
            "depth": ("DEPTH", bitmap_info_header(w, h, 16, "b16g", 2 * w * h), (w, h)),
            "ir": ("IR", bitmap_info_header(w, h, 16, "b16g", 2 * w * h), (w, h)),
        }
        if info.color_size:
            cw, ch = info.color_size
            video["color"] = ("COLOR", bitmap_info_header(cw, ch, 24, "MJPG", 0), (cw, ch))
        for name, number in self._tracks.items():
            head = [_uint(TRACK_NUMBER, number), _uint(TRACK_UID, self._uids[name])]
            if name == "imu":
                entries.append(
                    _master(TRACK_ENTRY, *head, _uint(TRACK_TYPE, 0x11), _str(CODEC_ID, IMU_CODEC), _str(NAME, "IMU"))
                )
                continue
            title, private, (pw, ph) = video[name]
            entries.append(
                _master(
                    TRACK_ENTRY,
                    *head,
                    _uint(TRACK_TYPE, 1),
                    _str(CODEC_ID, VFW),
                    _str(NAME, title),
                    _el(CODEC_PRIVATE, private),
                    _uint(DEFAULT_DURATION, frame_ns),
                    _master(VIDEO, _uint(PIXEL_WIDTH, pw), _uint(PIXEL_HEIGHT, ph)),
                )
            )
        return entries

    def _tags(self) -> list[bytes]:
        info = self.info

        def tag(name: str, value: str, target: bytes = b"") -> bytes:
            return _master(
                TAG, _master(TARGETS, target), _master(SIMPLE_TAG, _str(TAG_NAME, name), _str(TAG_STRING, value))
            )

        def track(name: str) -> bytes:
            return _str(TARGET_TYPE, "TRACK") + _uint(TAG_TRACK_UID, self._uids[name])

        tags = []
        if info.color_size:
            tags += [
                tag("K4A_COLOR_TRACK", str(self._uids["color"]), track("color")),
                tag("K4A_COLOR_MODE", info.color_mode, track("color")),
            ]
        tags += [
            tag("K4A_DEPTH_TRACK", str(self._uids["depth"]), track("depth")),
            tag("K4A_DEPTH_MODE", info.depth_mode, track("depth")),
            tag("K4A_IR_TRACK", str(self._uids["ir"]), track("ir")),
            tag("K4A_IR_MODE", "ACTIVE", track("ir")),
            tag("K4A_DEPTH_DELAY_NS", "0"),
            tag("K4A_WIRED_SYNC_MODE", info.sync_mode),
            tag("K4A_DEVICE_SERIAL_NUMBER", info.serial),
            tag(
                "K4A_CALIBRATION_FILE",
                CALIBRATION_ATTACHMENT,
                _str(TARGET_TYPE, "ATTACHMENT") + _uint(TAG_ATTACHMENT_UID, self._uids["attachment"]),
            ),
            tag("K4A_IMU_TRACK", str(self._uids["imu"]), track("imu")),
            tag("K4A_IMU_MODE", "ON", track("imu")),
            tag("K4A_START_OFFSET_NS", str(info.start_offset_ns)),
        ]
        return tags

    def write_capture(
        self,
        timestamp_us: int,
        depth_mm: np.ndarray,
        ir: np.ndarray,
        color_rgb: np.ndarray | None = None,
        color_timestamp_us: int | None = None,
        imu: ImuSample | None = None,
        jpeg_quality: int = 95,
    ) -> None:
        """Append one capture as one cluster.

        Args:
            timestamp_us: the depth (and IR) image's timestamp, microseconds from the file's zero (>= 0,
                increasing).
            depth_mm: (H, W) uint16 depth, millimetres, the raw (distorted) image of the depth camera.
            ir: (H, W) uint16 IR amplitude, the same camera.
            color_rgb: (Hc, Wc, 3) uint8 RGB of the colour camera, or None (no colour image this capture).
            color_timestamp_us: the colour image's timestamp (default ``timestamp_us``).
            imu: an IMU sample to store with the capture.
            jpeg_quality: of the MJPG colour image.
        """
        w, h = self.info.depth_size
        for what, image in (("depth", depth_mm), ("ir", ir)):
            if image.dtype != np.uint16 or image.shape != (h, w):
                raise ValueError(f"{what} must be uint16 ({h}, {w}), got {image.dtype} {image.shape}")
        if timestamp_us < self._last_us:
            raise ValueError(f"timestamps must not go back: {timestamp_us} after {self._last_us} us")
        self._last_us = timestamp_us
        stamps = [timestamp_us] + (
            [color_timestamp_us if color_timestamp_us is not None else timestamp_us] if color_rgb is not None else []
        )
        cluster_us = min(stamps + ([imu.timestamp_us] if imu else []))
        blocks = []
        if color_rgb is not None:
            if "color" not in self._tracks:
                raise ValueError("this recording has no colour track")
            ok, jpeg = cv2.imencode(
                ".jpg", np.ascontiguousarray(color_rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]
            )
            if not ok:
                raise ValueError("the colour image does not encode as JPEG")
            blocks.append(self._simple_block("color", stamps[1] - cluster_us, jpeg.tobytes()))
        blocks.append(self._simple_block("depth", timestamp_us - cluster_us, depth_mm.astype(">u2").tobytes()))
        blocks.append(self._simple_block("ir", timestamp_us - cluster_us, ir.astype(">u2").tobytes()))
        if imu is not None:
            payload = imu.pack(self.info.start_offset_ns)
            block = _size(self._tracks["imu"]) + struct.pack(">hB", imu.timestamp_us - cluster_us, 0) + payload
            blocks.insert(0, _master(BLOCK_GROUP, _el(BLOCK, block), _uint(BLOCK_DURATION, 1)))
        self._cues.append((cluster_us, self._file.tell() - self._segment_start))
        self._file.write(_master(CLUSTER, _uint(CLUSTER_TIMESTAMP, cluster_us), *blocks, crc=True))

    def _simple_block(self, track: str, relative_us: int, data: bytes) -> bytes:
        if not -32768 <= relative_us <= 32767:
            raise ValueError(f"a capture's images must lie within 32 ms of each other, got {relative_us} us")
        return _el(SIMPLE_BLOCK, _size(self._tracks[track]) + struct.pack(">hB", relative_us, 0x80) + data)

    def close(self) -> Path:
        """Write the Cues and SeekHead, fill in the sizes and the duration; returns the file."""
        f = self._file
        if f.closed:
            return self.path
        self._positions[CUES] = f.tell() - self._segment_start
        cue_tracks = [self._tracks[t] for t in ("color", "depth") if t in self._tracks]
        f.write(
            _master(
                CUES,
                *(
                    _master(
                        CUE_POINT,
                        _uint(CUE_TIME, t),
                        *(
                            _master(CUE_TRACK_POSITIONS, _uint(CUE_TRACK, n), _uint(CUE_CLUSTER_POSITION, pos))
                            for n in cue_tracks
                        ),
                    )
                    for t, pos in self._cues
                ),
            )
        )
        end = f.tell()
        seeks = b"".join(
            _master(SEEK, _el(SEEK_ID, _id(k)), _uint(SEEK_POSITION, v)) for k, v in self._positions.items()
        )
        head = _el(SEEK_HEAD, seeks)
        f.seek(self._segment_start)
        f.write(head + _void(_SEEK_HEAD_SPACE - len(head)))
        f.seek(self._segment_start - 8)
        f.write(_size(end - self._segment_start, 8))
        f.seek(self._duration_at)
        frame_us = 1e6 / self.info.fps
        f.write(struct.pack(">d", float(self._last_us + frame_us) if self._cues else 0.0))
        f.close()
        return self.path


def calibration_json(depth: Intrinsics, color: Intrinsics | None, depth_to_color: np.ndarray, serial: str) -> str:
    """The device calibration (the SDK's ``calibration.json``) of an ideal device: pinhole depth and
    colour cameras (Brown-Conrady with zero distortion), ``depth_to_color`` (4, 4) metres.

    The inverse of :func:`goatlab.capture.recording.read_calibration_json` for the given modes: the
    pixel intrinsics are normalised by the mode's binned resolution after its crop.
    """

    def camera(
        location: str, purpose: str, intr: Intrinsics, modes: dict, sensor: tuple[int, int], rt: np.ndarray
    ) -> dict:
        (bw, bh), (ox, oy) = modes[(intr.width, intr.height)]
        params = [(intr.cx + ox + 0.5) / bw, (intr.cy + oy + 0.5) / bh, intr.fx / bw, intr.fy / bh] + [0.0] * 10
        return {
            "Intrinsics": {"ModelParameterCount": 14, "ModelParameters": params, "ModelType": BROWN_CONRADY},
            "Location": location,
            "Purpose": purpose,
            "MetricRadius": 1.74 if location == DEPTH_LOCATION else 0,
            "Rt": {"Rotation": rt[:3, :3].ravel().tolist(), "Translation": rt[:3, 3].tolist()},
            "SensorHeight": sensor[1],
            "SensorWidth": sensor[0],
            "Shutter": "CALIBRATION_ShutterTypeUndefined",
            "ThermalAdjustmentParams": {"Params": [0.0] * 12},
        }

    cameras = [camera(DEPTH_LOCATION, "CALIBRATION_CameraPurposeDepth", depth, DEPTH_MODES, (1024, 1024), np.eye(4))]
    if color is not None:
        cameras.append(
            camera(
                COLOR_LOCATION,
                "CALIBRATION_CameraPurposePhotoVideo",
                color,
                COLOR_MODES,
                (4096, 3072),
                np.asarray(depth_to_color, dtype=np.float64),
            )
        )
    doc = {
        "CalibrationInformation": {
            "Cameras": cameras,
            "InertialSensors": [],
            "Metadata": {
                "SerialId": serial,
                "DeviceName": "goatlab synthetic Azure Kinect",
                "Version": {"Major": 1, "Minor": 2},
            },
        }
    }
    return json.dumps(doc, indent=1)
