"""Azure Kinect recordings read without the SDK (the real pyk4a test capture of a mug on a table),
colour registration and depth undistortion checked against OpenCV, and the frame sources."""

from __future__ import annotations

import json
from pathlib import Path

import av
import cv2
import numpy as np
import pytest
from scipy import ndimage

from goatlab.capture import azure_nfov_unbinned, read_frame, write_frame
from goatlab.capture.recording import DepthRegistration, open_recording, read_calibration_json
from goatlab.capture.sources import FolderSource, FrameSource, RecordingSource, open_source
from goatlab.io.errors import GoatlabInputError

from conftest import REPO, SHARED_DATA

RECORDING_DIR = SHARED_DATA / "azure_kinect_pyk4a_recording"
RECORDING = RECORDING_DIR / "recording.mkv"
SYNTH_FRAME = REPO / "sample_data" / "synth" / "goat_000" / "standing_00"
needs_recording = pytest.mark.skipif(not RECORDING.is_file(), reason="shared/data recording not present")


@pytest.fixture(scope="module")
def recording():
    with open_recording(RECORDING) as rec:
        yield rec


@pytest.fixture(scope="module")
def capture(recording):
    return recording.frame(0)


def remux(out: Path, copies: int = 1, tracks: tuple[str, ...] = ("COLOR", "DEPTH", "IR"), calibration: bool = True,
          ) -> Path:
    """A copy of the real recording: its capture repeated ``copies`` times 0.2 s apart, only the video
    tracks titled ``tracks``, the calibration attachment optional. (PyAV writes the raw 16-bit tracks
    in VFW mode, which loses their pixel-format tag but not their bytes.)"""
    src = av.open(str(RECORDING))
    dst = av.open(str(out), "w", format="matroska", options={"allow_raw_vfw": "1"})
    keep = [s for s in src.streams.video if s.metadata.get("title") in tracks]
    outs = {}
    for s in keep:
        outs[s.index] = dst.add_stream_from_template(s)
        outs[s.index].metadata.update(s.metadata)
    if calibration:
        attachment = next(s for s in src.streams if s.type == "attachment")
        dst.add_attachment("calibration.json", "application/octet-stream", attachment.data)
    for k in range(copies):
        src.seek(0)
        for packet in src.demux(*keep):
            if packet.size:
                index = packet.stream.index
                packet.pts = packet.dts = packet.pts + k * 200_000
                packet.stream = outs[index]
                dst.mux(packet)
    dst.close()
    src.close()
    return out


@needs_recording
def test_the_real_recording_has_one_capture_of_registered_frames(recording, capture) -> None:
    assert len(recording) == 1 and len(list(recording)) == 1
    frame = capture.frame
    assert frame.depth.dtype == np.uint16 and frame.depth.shape == (576, 640)
    assert frame.color.dtype == np.uint8 and frame.color.shape == (576, 640, 3)  # registered: the depth's size
    assert capture.ir.dtype == np.uint16 and capture.ir.shape == (576, 640)
    assert capture.index == 0 and capture.timestamp_s == pytest.approx(0.463945)
    assert frame.intrinsics == recording.intrinsics
    # Colour only where there is depth.
    assert not frame.color[frame.depth == 0].any() and frame.color[frame.depth > 0].any(axis=1).mean() > 0.95


@needs_recording
def test_intrinsics_are_the_calibrations_in_the_sdk_convention(recording) -> None:
    # shared/spec/sensor_stats.md: fx 504.61, fy 504.73, cx 332.78, cy 348.83; k1-k6, p1, p2.
    k = recording.intrinsics
    assert (k.width, k.height) == (640, 576)
    assert (k.fx, k.fy, k.cx, k.cy) == pytest.approx((504.61, 504.73, 332.78, 348.83), abs=0.01)
    d = recording.calibration.depth.distortion  # OpenCV order k1 k2 p1 p2 k3 k4 k5 k6
    assert d == pytest.approx([0.5479, -0.0210, 2.06e-5, -7.21e-5, -0.0027, 0.8897, 0.0861, -0.0139], abs=2e-4)
    color = recording.calibration.color.intrinsics
    assert (color.width, color.height) == (1280, 720)
    assert (color.fx, color.fy) == pytest.approx((0.4779651 * 1280, 0.6374239 * 960), rel=1e-6)
    assert color.cy == pytest.approx(0.5066176 * 960 - 120 - 0.5, abs=1e-3)
    translation = recording.calibration.depth_to_color[:3, 3]
    assert translation == pytest.approx([-0.03208, -0.00221, 0.00388], abs=1e-5)  # metres
    # The attachment is the device file shipped beside the recording.
    standalone = read_calibration_json((RECORDING_DIR / "calibration.json").read_text(), (640, 576), (1280, 720))
    assert standalone.depth.intrinsics == recording.intrinsics
    assert np.array_equal(standalone.depth_to_color, recording.calibration.depth_to_color)


@needs_recording
def test_table_and_mug_distances_are_those_of_the_capture(capture) -> None:
    # sensor_stats.md: mug 0.25-0.31 m, table 0.17-0.33 m, walls 0.6-2.2 m.
    d = capture.frame.depth_m
    table, mug, wall = d[530:575, 250:450], d[350:450, 150:230], d[100:250, 350:550]
    assert 0.17 <= np.nanmedian(table) <= 0.33
    assert 0.24 <= np.nanmedian(mug) <= 0.31
    assert 1.8 <= np.nanmedian(wall) <= 2.2


@needs_recording
def test_undistortion_moves_each_reading_to_its_pinhole_pixel(recording) -> None:
    raw = next(p for p in av.open(str(RECORDING)).demux(video=1) if p.size)
    raw = np.frombuffer(bytes(raw), ">u2").reshape(576, 640).astype(np.uint16)
    pinhole = recording.frame(0).frame.depth
    lens = recording.calibration.depth
    rng = np.random.default_rng(0)
    rows, cols = rng.integers(100, 476, 400), rng.integers(100, 540, 400)
    ray = cv2.undistortPoints(np.stack([cols, rows], 1)[:, None].astype(np.float64), lens.intrinsics.matrix,
                              lens.distortion).reshape(-1, 2)  # fmt: skip
    uv = np.round(recording.intrinsics.project(np.c_[ray, np.ones(len(ray))])).astype(int)
    got, want = pinhole[uv[:, 1], uv[:, 0]].astype(float), raw[rows, cols].astype(float)
    smooth = (want > 0) & (got > 0)
    assert smooth.mean() > 0.8
    assert np.median(np.abs(got[smooth] - want[smooth])) <= 2.0  # mm: the same surface point


@needs_recording
def test_colour_edges_lie_on_depth_edges(recording, capture) -> None:
    """Registration against cv2.projectPoints, and the extrinsics' direction: the mug's outline in
    the registered colour image sits on its depth outline (the inverse transform misses by ~10 px)."""
    frame = capture.frame
    color = next(f for p in av.open(str(RECORDING)).demux(video=0) for f in p.decode()).to_ndarray(format="rgb24")
    reg = DepthRegistration(recording.calibration)
    rows, cols = np.nonzero(frame.depth)
    points = recording.intrinsics.pixel_rays()[rows, cols] * (frame.depth[rows, cols] * 1e-3)[:, None]
    t = recording.calibration.depth_to_color
    lens = recording.calibration.color
    uv = cv2.projectPoints(points @ t[:3, :3].T + t[:3, 3], np.zeros(3), np.zeros(3), lens.intrinsics.matrix,
                           lens.distortion)[0].reshape(-1, 2)  # fmt: skip
    inside = (uv[:, 0] > 1) & (uv[:, 0] < 1278) & (uv[:, 1] > 1) & (uv[:, 1] < 718)
    direct = np.stack([ndimage.map_coordinates(color[..., c].astype(float), uv[inside, ::-1].T, order=1)
                       for c in range(3)], axis=1)  # fmt: skip
    registered = reg.register_color(frame.depth, color)[rows[inside], cols[inside]]
    assert np.abs(registered.astype(int) - direct.astype(int)).max() <= 2

    z = frame.depth.astype(float)
    jump = np.zeros(z.shape, bool)
    jump[:, 1:] |= (np.abs(np.diff(z, axis=1)) > 30) & (z[:, 1:] > 0) & (z[:, :-1] > 0)
    jump[1:] |= (np.abs(np.diff(z, axis=0)) > 30) & (z[1:] > 0) & (z[:-1] > 0)
    edges = cv2.Canny(cv2.cvtColor(frame.color, cv2.COLOR_RGB2GRAY), 40, 120)
    distance = cv2.distanceTransform((edges == 0).astype(np.uint8), cv2.DIST_L2, 3)
    assert np.median(distance[jump & frame.color.any(axis=2)]) < 1.5


@needs_recording
def test_several_captures_iterate_in_order_and_seek(tmp_path) -> None:
    path = remux(tmp_path / "three.mkv", copies=3)
    with open_recording(path) as rec:
        assert len(rec) == 3
        assert np.diff(rec.timestamps_s) == pytest.approx([0.2, 0.2])
        frames = list(rec)
        assert [f.index for f in frames] == [0, 1, 2]
        assert np.array_equal(frames[2].frame.depth, frames[0].frame.depth)
        last = rec.frame(-1)
        assert last.index == 2 and np.array_equal(last.frame.color, frames[2].frame.color)
        assert rec.frame(1).timestamp_s == pytest.approx(frames[1].timestamp_s)
        with pytest.raises(IndexError):
            rec.frame(3)


@needs_recording
def test_a_recording_without_colour_gives_black_colour(tmp_path) -> None:
    with open_recording(remux(tmp_path / "depth_only.mkv", tracks=("DEPTH",))) as rec:
        captured = rec.frame(0)
        assert rec.calibration.color is None and captured.ir is None
        assert captured.frame.depth.any() and not captured.frame.color.any()


@needs_recording
def test_bad_recordings_are_refused_naming_the_file(tmp_path) -> None:
    not_mkv = tmp_path / "notes.mkv"
    not_mkv.write_text("not a video\n")
    cases = {
        tmp_path / "missing.mkv": "file not found",
        not_mkv: "not a readable Matroska",
        remux(tmp_path / "colour_only.mkv", tracks=("COLOR",)): "no Azure Kinect depth track",
        remux(tmp_path / "no_calibration.mkv", calibration=False): "no calibration.json attachment",
    }
    for path, reason in cases.items():
        with pytest.raises(GoatlabInputError) as e:
            open_recording(path)
        message = str(e.value)
        assert str(path) in message and reason in message and "\n" not in message


def test_bad_calibration_json_is_refused() -> None:
    with pytest.raises(GoatlabInputError, match="not an Azure Kinect calibration"):
        read_calibration_json("{}", (640, 576), None, "cal.json")
    cameras = {"CalibrationInformation": {"Cameras": []}}
    with pytest.raises(GoatlabInputError, match="no camera CALIBRATION_CameraLocationD0"):
        read_calibration_json(json.dumps(cameras), (640, 576), None, "cal.json")
    if RECORDING.is_file():
        with pytest.raises(GoatlabInputError, match="no Azure Kinect mode makes 600x500"):
            read_calibration_json((RECORDING_DIR / "calibration.json").read_text(), (600, 500), None, "cal.json")


def test_frame_sources_from_folders(tmp_path) -> None:
    with open_source(SYNTH_FRAME) as views:  # a synthetic frame: its cameras
        assert isinstance(views, FolderSource) and isinstance(views, FrameSource)
        names = [f.name for f in views]
        assert len(views) == 8 and names == sorted(names) and "top" in names
    assert [f.name for f in open_source(SYNTH_FRAME / "views")] == names
    one = open_source(SYNTH_FRAME / "views" / "left")
    assert len(one) == 1 and one.frame(0).name == "left" and one.frame(0).timestamp_s is None
    frame = read_frame(SYNTH_FRAME / "views" / "left")
    for name in ("b_second", "a_first"):
        write_frame(tmp_path / "frames" / name, frame.depth, frame.color, azure_nfov_unbinned())
    (tmp_path / "frames" / "notes").mkdir()
    assert [f.name for f in open_source(tmp_path / "frames")] == ["a_first", "b_second"]
    for bad, reason in {tmp_path / "nowhere": "no such file", tmp_path / "frames" / "notes": "no frame folders",
                        REPO / "README.md": "not a frame folder"}.items():  # fmt: skip
        with pytest.raises(GoatlabInputError, match=reason):
            open_source(bad)


@needs_recording
def test_frame_source_from_a_recording() -> None:
    with open_source(RECORDING) as source:
        assert isinstance(source, RecordingSource) and isinstance(source, FrameSource) and len(source) == 1
        (named,) = list(source)
        assert named.name == "00000" and named.timestamp_s == pytest.approx(0.463945)
        assert named.frame.depth.shape == (576, 640)
