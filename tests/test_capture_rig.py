"""Real capture on simulated recordings: the Azure Kinect .mkv writer (bit-exact through the reader, the
real SDK file's structure), ChArUco detection on a rendered board, timestamp matching, and the
round trip synth --mkv -> calibrate -> fuse against the simulator's true cameras and surfaces,
with the faults a rig has (a camera out of sync, a missing camera, a board seen by two cameras
at a time, a board never seen, cameras that share no view)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import av
import cv2
import numpy as np
import pytest
import trimesh

from goatlab.annotate.dataset import find_scans
from goatlab.capture.cameras import azure_nfov_unbinned, read_cameras
from goatlab.capture.charuco import BoardSpec, board_pose, detect_board
from goatlab.capture.fuse_recordings import FuseConfig, fuse_recordings
from goatlab.capture.recording import open_recording
from goatlab.capture.rig import Rig, read_rig
from goatlab.capture.sim import Raycaster, amplitude, corridor_cameras, corridor_scene, fov_mask
from goatlab.capture.sim.board_render import BoardTexture, board_object, print_board
from goatlab.capture.sim.mkv_writer import ImuSample, KinectMkvWriter, RecordingInfo, calibration_json
from goatlab.capture.sync import synchronise
from goatlab.cli import main
from goatlab.eval.metrics import accuracy_stats
from goatlab.eval.rig import rig_errors
from goatlab.fit.batch import discover_scans
from goatlab.io.meshes import load_mesh
from goatlab.synth.dataset import SynthConfig
from goatlab.synth.recordings import (
    COLOR_INTRINSICS,
    DEPTH_TO_COLOR,
    RecordingConfig,
    board_path,
    write_synth_recordings,
)

from conftest import SHARED_DATA

REAL = SHARED_DATA / "azure_kinect_pyk4a_recording" / "recording.mkv"
needs_real = pytest.mark.skipif(not REAL.is_file(), reason="shared/data recording not present")


def _write(path: Path, captures: int = 2, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    depth = azure_nfov_unbinned()
    info = RecordingInfo(
        calibration_json(depth, COLOR_INTRINSICS, DEPTH_TO_COLOR, "000000000042"),
        serial="000000000042",
        start_offset_ns=345_678_000,
    )
    images = []
    with KinectMkvWriter(path, info) as w:
        for k in range(captures):
            d = rng.integers(0, 65536, depth.shape, dtype=np.uint16)  # every bit pattern, big-endian in the file
            images.append(d)
            w.write_capture(
                100_000 + 33_333 * k,
                d,
                d[::-1].copy(),
                rng.integers(0, 256, (720, 1280, 3), dtype=np.uint8),
                imu=ImuSample(100_000 + 33_333 * k, (0.0, 0.0, -9.81)),
            )
    return images


def test_mkv_round_trip_is_bit_exact(tmp_path: Path) -> None:
    path = tmp_path / "cam.mkv"
    images = _write(path)
    with open_recording(path) as rec:
        got, want = rec.intrinsics, azure_nfov_unbinned()  # through the SDK's normalisation and back
        assert (got.width, got.height) == (want.width, want.height)
        np.testing.assert_allclose([got.fx, got.fy, got.cx, got.cy], [want.fx, want.fy, want.cx, want.cy], atol=1e-9)
        np.testing.assert_allclose(rec.calibration.depth_to_color, DEPTH_TO_COLOR, atol=1e-12)
        np.testing.assert_allclose(rec.timestamps_s, [0.1, 0.133333], atol=1e-9)  # microseconds kept
        frames = list(rec)
        assert [f.index for f in frames] == [0, 1]
        for f, d in zip(frames, images):
            assert np.array_equal(f.frame.depth, d)  # zero distortion: the pinhole image is the raw one
            assert np.array_equal(f.ir, d[::-1])
        assert np.array_equal(rec.frame(1).frame.depth, images[1])  # seeking through the Cues
    with av.open(str(path)) as c:
        depth = next(s for s in c.streams.video if "K4A_DEPTH_TRACK" in s.metadata)
        raw = [bytes(p) for p in c.demux(depth) if p.size]
    assert raw[0] == images[0].astype(">u2").tobytes()
    assert c.metadata["K4A_START_OFFSET_NS"] == "345678000"


def _structure(path: Path) -> dict:
    with av.open(str(path)) as c:
        tracks = [
            {
                "type": s.type,
                "codec": s.codec_context.name if s.type == "video" else None,
                "fourcc": s.codec_tag if s.type == "video" else None,
                "title": s.metadata.get("title"),
                "tags": sorted(k for k in s.metadata if k.startswith("K4A_")),
                "time_base": str(s.time_base),
                "size": (s.codec_context.width, s.codec_context.height) if s.type == "video" else None,
            }
            for s in c.streams
            if s.type != "attachment"
        ]
        attachments = [
            (s.metadata.get("filename"), s.metadata.get("mimetype"), s.metadata.get("K4A_CALIBRATION_FILE"))
            for s in c.streams
            if s.type == "attachment"
        ]
        tags = {k for k in c.metadata if k.startswith("K4A_")}
        return {
            "format": c.format.name,
            "title": c.metadata.get("title"),
            "tracks": tracks,
            "attachments": attachments,
            "tags": tags - {"K4A_COLOR_FIRMWARE_VERSION", "K4A_DEPTH_FIRMWARE_VERSION"},
        }


@needs_real
def test_mkv_structure_matches_the_real_sdk_recording(tmp_path: Path) -> None:
    _write(tmp_path / "cam.mkv", captures=1)
    ours, real = _structure(tmp_path / "cam.mkv"), _structure(REAL)
    assert ours == real  # tracks, codecs and FOURCCs (V_MS/VFW MJPG and b16g), titles, tags, time base, attachment
    assert [t["fourcc"] for t in real["tracks"]] == ["MJPG", "b16g", "b16g", None]


def test_board_found_and_posed_in_a_rendered_ir_image() -> None:
    spec = BoardSpec()
    pose = board_path(spec, 12)[8]
    camera = corridor_cameras(1, np.random.default_rng(0))[0]  # the top camera
    view = print_board(
        Raycaster(corridor_scene(None, extra=[board_object(spec, pose)])).render(camera), BoardTexture.of(spec), pose
    )
    ir = np.round(amplitude(view) * fov_mask(*view.depth.shape)).astype(np.uint16)
    det = detect_board(ir, spec)
    assert det is not None and len(det.ids) >= 15
    found = board_pose(det, camera.intrinsics)
    true = camera.world_to_camera @ pose
    angle = np.degrees(np.arccos(np.clip((np.trace(found[:3, :3].T @ true[:3, :3]) - 1) / 2, -1, 1)))
    assert angle < 0.3 and np.linalg.norm(found[:3, 3] - true[:3, 3]) < 0.005
    assert detect_board(np.zeros_like(ir), spec) is None


def test_sync_handles_gaps_late_starts_and_a_camera_out_of_sync() -> None:
    rng = np.random.default_rng(0)
    t = 0.2 + np.arange(60) / 30
    stamps = {
        "a": t + rng.normal(0, 1e-4, 60),
        "e": t + 0.0003,
        "b": np.delete(t + 0.0008, np.r_[10:15]),  # five dropped frames
        "c": t[20:] - 0.0006,  # started late
        "d": t + 0.040,
    }  # its clock 40 ms off: 6.7 ms from the nearest frame of the others
    rep = synchronise(stamps, tolerance_s=0.005)
    assert len(rep.captures) == 60
    assert all(c.spread_s < 0.002 for c in rep.captures)
    first = {k: [c.frames.get(k) for c in rep.captures] for k in "abc"}
    assert first["a"] == list(range(60))
    assert first["b"][9:16] == [9, None, None, None, None, None, 10]  # nothing after the gap shifts
    assert first["c"][:21] == [None] * 20 + [0]
    assert rep.matched["d"] == 0 and rep.missing == {"a": 0, "e": 0, "b": 5, "c": 20, "d": 60}
    assert len(synchronise({"a": stamps["a"], "b": stamps["b"]}, 0.005).captures) == 55  # one camera is no capture
    problems = rep.problems()
    fault = next(p for p in problems if p.startswith("d:"))
    assert "sync fault" in fault and 5.0 < float(re.search(r"nearest are ([\d.]+) ms", fault).group(1)) < 7.0
    assert any(p.startswith("b:") and "0 of 55 frames unmatched, missing from 5 of 60" in p for p in problems)
    with pytest.raises(Exception, match="half the frame interval"):
        synchronise(stamps, tolerance_s=0.02)


# --- the round trip -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def session(tmp_path_factory, model_data) -> Path:
    """Three cameras (top, left, right_low: the side cameras never see the board at once), 12 board
    captures, two of the empty corridor, one goat."""
    out = tmp_path_factory.mktemp("rig") / "synth"
    write_synth_recordings(
        out,
        model_data,
        SynthConfig(goats=1, seed=3, frames=1, views=3, categories=("standing",), fuse=False),
        RecordingConfig(board_poses=12, background_captures=2, color=False, calibration_color=False),
    )
    return out


@pytest.fixture(scope="module")
def rig_file(session: Path) -> Path:
    rig = session.parent / "rig.json"
    assert (
        main(["calibrate", *map(str, sorted((session / "recordings/calibration").glob("*.mkv"))), "--out", str(rig)])
        == 0
    )
    return rig


def _scan_errors(dataset: Path, session: Path, alignment: np.ndarray) -> dict:
    """The one fused scan of ``dataset``, moved by ``alignment``, against the true surface."""
    index = json.loads((dataset / "index.json").read_text())
    assert len(index["frames"]) == 1
    scan = load_mesh(dataset / index["frames"][0]["path"] / "scan.ply", units="m")
    scan = trimesh.Trimesh(scan.vertices @ alignment[:3, :3].T + alignment[:3, 3], scan.faces, process=False)
    truth = json.loads((session / "recordings/truth.json").read_text())
    frame = next(c["frame"] for c in truth["captures"] if c["frame"])
    return accuracy_stats(scan, load_mesh(session / frame / "gt/mesh.ply", units="m"))


def test_calibrate_then_fuse_matches_the_truth(session: Path, rig_file: Path, tmp_path: Path, capsys) -> None:
    rig = read_rig(rig_file)
    truth = read_cameras(session / "recordings/cameras.json")
    errors = rig_errors(rig.cameras, truth)
    assert max(errors.rotation_deg.values()) < 0.3, errors.rotation_deg
    assert max(errors.translation_mm.values()) < 3.0, errors.translation_mm
    # The world frame: the floor at z = 0 (tilt and height), +X along the corridor (the board's travel).
    up = errors.alignment[:3, :3] @ [0.0, 0.0, 1.0]
    assert np.degrees(np.arccos(up[2])) < 0.1 and abs(errors.alignment[2, 3]) < 0.003
    assert errors.frame_rotation_deg < 1.0 and errors.frame_translation_mm < 30
    # The board was seen by two cameras at a time, never three: left and right_low chain through top.
    shared = {tuple(s["cameras"]) for s in rig.calibration["shared_views"]}
    assert shared == {("left", "top"), ("right_low", "top")}
    assert max(rig.calibration["reprojection_rms_px"].values()) < 0.5

    dataset = tmp_path / "fused"
    recordings = sorted(map(str, (session / "recordings").glob("*.mkv")))
    assert main(["fuse", *recordings, "--rig", str(rig_file), "--out", str(dataset), "--background", "2"]) == 0
    assert "1 scans written" in capsys.readouterr().out
    known = tmp_path / "known"
    fuse_recordings(recordings, Rig(truth, {}, {}), known, FuseConfig(background=2), progress=False)
    ours, reference = _scan_errors(dataset, session, errors.alignment), _scan_errors(known, session, np.eye(4))
    assert reference["mean_mm"] < 1.5 and reference["completeness"] > 0.4
    assert ours["mean_mm"] < reference["mean_mm"] + 0.5, (ours, reference)
    assert ours["completeness"] > reference["completeness"] - 0.03
    frame = dataset / json.loads((dataset / "index.json").read_text())["frames"][0]["path"]
    assert {c.name for c in read_cameras(frame / "cameras.json")} == {"left", "right_low", "top"}
    assert (frame / "views/left/mask.png").is_file()
    # The layout of goatlab synth: the annotate app and the batch registration find the scan.
    assert find_scans(dataset) == [frame / "scan.ply"]
    assert [(e.goat_id, e.frame_id, e.landmarks) for e in discover_scans(dataset)] == [
        (frame.parent.name, frame.name, None)
    ]
    # Resumable: a second run finds the capture done.
    assert main(["fuse", *recordings, "--rig", str(rig_file), "--out", str(dataset), "--background", "2"]) == 0
    assert "0 scans written, 1 already done" in capsys.readouterr().out


def _shifted_copy(src: Path, dst: Path, offset_us: int) -> Path:
    """``src`` rewritten with every timestamp ``offset_us`` later (a camera whose clock is off)."""
    with av.open(str(src)) as c:
        calibration = next(s for s in c.streams if s.type == "attachment").data.decode()
        kinds = {
            s.index: n
            for s in c.streams.video
            for n in ("color", "depth", "ir")
            if f"K4A_{n.upper()}_TRACK" in s.metadata
        }
        captures: dict[int, dict[str, bytes]] = {}
        for p in c.demux():
            if p.size and p.stream.index in kinds:
                captures.setdefault(p.pts, {})[kinds[p.stream.index]] = bytes(p)
    has_color = any("color" in v for v in captures.values())
    with KinectMkvWriter(dst, RecordingInfo(calibration, color_size=(1280, 720) if has_color else None)) as w:
        for pts, parts in sorted(captures.items()):
            depth, ir = (np.frombuffer(parts[k], ">u2").reshape(576, 640).astype(np.uint16) for k in ("depth", "ir"))
            color = (
                cv2.imdecode(np.frombuffer(parts["color"], np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
                if has_color
                else None
            )
            w.write_capture(pts + offset_us, depth, ir, color)
    return dst


def test_a_camera_40_ms_out_of_sync_is_left_out_with_a_message(
    session: Path, rig_file: Path, tmp_path: Path, capsys
) -> None:
    rec = tmp_path / "recordings"
    rec.mkdir()
    for name in ("left", "top"):
        (rec / f"{name}.mkv").symlink_to(session / "recordings" / f"{name}.mkv")
    _shifted_copy(session / "recordings/right_low.mkv", rec / "right_low.mkv", 40_000)
    out = tmp_path / "fused"
    assert (
        main(
            [
                "fuse",
                *map(str, sorted(rec.glob("*.mkv"))),
                "--rig",
                str(rig_file),
                "--out",
                str(out),
                "--background",
                "2",
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    warning = [line for line in captured.err.splitlines() if "fusing without camera right_low" in line]
    assert len(warning) == 1 and "sync fault" in warning[0] and "right_low: right_low" not in warning[0]
    assert 5.0 < float(re.search(r"nearest are ([\d.]+) ms", warning[0]).group(1)) < 7.5  # 40 ms less a frame
    frame = out / json.loads((out / "index.json").read_text())["frames"][0]["path"]
    assert {c.name for c in read_cameras(frame / "cameras.json")} == {"left", "top"}  # not silently misaligned
    # Calibrating with it: it shares no synchronised view, and the refusal says why.
    cal = tmp_path / "calibration"
    cal.mkdir()
    (cal / "top.mkv").symlink_to(session / "recordings/calibration/top.mkv")
    _shifted_copy(session / "recordings/calibration/right_low.mkv", cal / "right_low.mkv", 40_000)
    assert (
        main(["calibrate", str(cal / "right_low.mkv"), str(cal / "top.mkv"), "--out", str(tmp_path / "rig.json")]) == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "share no synchronised view" in err and "sync fault" in err
    assert not (tmp_path / "rig.json").exists()


def test_a_missing_camera_fuses_with_the_others_and_says_so(
    session: Path, rig_file: Path, tmp_path: Path, capsys
) -> None:
    out = tmp_path / "fused"
    recs = [str(session / "recordings" / f"{n}.mkv") for n in ("left", "top")]
    assert main(["fuse", *recs, "--rig", str(rig_file), "--out", str(out), "--background", "2"]) == 0
    assert "fusing without camera right_low: no recording given" in capsys.readouterr().err


def test_calibration_refusals_are_one_line(session: Path, rig_file: Path, tmp_path: Path, capsys) -> None:
    cal = session / "recordings/calibration"
    rig = tmp_path / "rig.json"
    # The goats' recordings hold no board.
    assert main(["calibrate", *map(str, sorted((session / "recordings").glob("*.mkv"))), "--out", str(rig)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is never seen in any of the 3 recordings" in err
    # The two side cameras never see the board at the same time.
    assert main(["calibrate", str(cal / "left.mkv"), str(cal / "right_low.mkv"), "--out", str(rig)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "share no synchronised view of the board" in err
    # A camera the rig does not know.
    other = tmp_path / "rear.mkv"
    shutil.copy(session / "recordings/top.mkv", other)
    assert main(["fuse", str(other), "--rig", str(rig_file), "--out", str(tmp_path / "x")]) == 2
    assert "camera 'rear' is not in" in capsys.readouterr().err
    assert not rig.exists()
