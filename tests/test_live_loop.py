"""The live app keeps going and lets its measurements go: a finite source loops with its seam
recovered (not fitted cold), frames are decoded only when fitted, the session's measurements are
exported and read back with the same numbers, the synthetic walk is rendered before it plays, and
bad sources are refused before the server starts. No browser: each test waits on the app's state."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from browser import wait_for

from goatlab.capture import sources
from goatlab.capture.pacing import LatestFrames
from goatlab.capture.sources import open_source
from goatlab.cli import main as cli_main
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.sequence import read_session, write_session
from goatlab.io.errors import GoatlabInputError
from goatlab.model import GoatModel

REPO = Path(__file__).resolve().parents[1]
SEQUENCE = REPO / "sample_data" / "sequence"
needs_sequence = pytest.mark.skipif(not SEQUENCE.is_dir(), reason="no sample walk in this install")


class Counted:
    """``read_frame`` with a count of its calls (frame folders decoded)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.calls: list[Path] = []
        real = sources.read_frame

        def read(folder):
            self.calls.append(Path(folder))
            return real(folder)

        monkeypatch.setattr(sources, "read_frame", read)


def _three_frames(tmp_path: Path) -> Path:
    """Three frames of the sample walk, a walk short enough to loop in a test."""
    walk = tmp_path / "walk"
    for name in ("frame_000", "frame_001", "frame_002"):
        shutil.copytree(SEQUENCE / name, walk / name)
    return walk


@needs_sequence
def test_the_dropped_frames_are_never_decoded(monkeypatch) -> None:
    counted = Counted(monkeypatch)
    with open_source(str(SEQUENCE)) as source:
        sensor = LatestFrames(source, fps=None)  # as fast as the folder gives them
        try:
            wait_for(lambda: sensor.received == 12, 30, "the twelve frames to arrive")
            assert counted.calls == []  # arrived, none read
            [newest] = list(sensor)  # the source has ended: only the newest is left to take
            assert sensor.dropped == 11 and newest.name == "frame_011" and not newest.decoded
            assert newest.frame.depth.shape == (576, 640) and counted.calls == [SEQUENCE / "frame_011"]
        finally:
            sensor.close()


@needs_sequence
def test_live_loops_recovers_at_the_seam_and_exports(model_data, served, tmp_path) -> None:
    """Every frame in turn (no dropping: the same frames on every machine), over and over: the
    first frame of the second pass does not follow the last of the first, and is recovered; the
    session's export holds the estimate shown and every frame, and reads back the same."""
    from goatlab.ui.live import LiveApp

    walk = _three_frames(tmp_path)
    export = tmp_path / "session.json"
    app = LiveApp(served.server, lambda: open_source(str(walk)), FrameFitter(GoatModel(model_data)), drop_frames=False,
                  refine_process=False, export=export)  # fmt: skip
    served.defer(app.close)
    app.set_playing(True)
    wait_for(lambda: app.outcomes >= 5, 300, "the walk's second pass", every=0.1)
    app.set_playing(False)
    wait_for(lambda: not app.player.playing, 30, "the pause")
    app.close()  # the fitting thread ends after the frame in flight at the pause: the session stays as read
    assert app.passes >= 2 and app.starts["cold"] == 1  # the first frame only
    # every seam recovered, none cold (fits a few tens of ms long may reach a third pass before the pause)
    seams = app.seams["recovered"]
    assert seams >= 1 and sum(app.seams.values()) == seams
    assert [r["frame"] for r in app.rows[:5]] == ["frame_000", "frame_001", "frame_002", "frame_000", "frame_001"]
    assert [r["start"] for r in app.rows[2:4]] == ["tracked", "recovered"]
    assert f"where it starts again: {seams} recovered, 0 cold" in app.gui.quality.content
    assert app.gui.save.disabled and "--herd HERD.sqlite" in app.gui.herd_note.content  # why it is off

    session = app.session()
    assert session.measured_by in ("one shape", "median") and set(session.values) == set(session.std)
    assert len(session.frames) == len(app.rows) and session.frames[0]["chamfer_mm"] > 0
    for suffix in (".csv", ".json"):
        path = write_session(tmp_path / f"s{suffix}", session)
        assert read_session(path) == session  # the same numbers, exactly
        assert app.gui.download(None, suffix) == path.read_text()  # what the panel's button sends
    assert read_session(export) == app.session()  # --export: written when the app stops
    with pytest.raises(GoatlabInputError, match="session.txt: a session is written as .csv or .json"):
        write_session(tmp_path / "session.txt", session)


def test_synthetic_is_rendered_before_it_plays(model_data, served) -> None:
    from goatlab.synth.single_view import SyntheticWalk
    from goatlab.ui.live import LiveApp

    walk = SyntheticWalk(model_data, frames=2, seed=0)
    app = LiveApp(served.server, lambda: walk, FrameFitter(GoatModel(model_data)), playing=False,
                  refine_process=False)  # fmt: skip
    served.defer(app.close)
    # Not playing (no browser): the walk is rendered all the same, the panel counting.
    wait_for(lambda: "2 of 2 frames" in app.gui.messages.content, 120, "the walk rendered", every=0.1)
    assert len(walk._frames) == 2 and app.outcomes == 0 and "Rendering the walk" in app.gui.messages.content


def _recording(path: Path, captures: int) -> Path:
    """A small Azure Kinect recording (random images)."""
    from goatlab.capture.cameras import azure_nfov_unbinned
    from goatlab.capture.sim.mkv_writer import KinectMkvWriter, RecordingInfo, calibration_json
    from goatlab.synth.recordings import COLOR_INTRINSICS, DEPTH_TO_COLOR

    rng = np.random.default_rng(0)
    depth = azure_nfov_unbinned()
    info = RecordingInfo(calibration_json(depth, COLOR_INTRINSICS, DEPTH_TO_COLOR, "000000000042"), serial="000000000042")
    with KinectMkvWriter(path, info) as w:
        for k in range(captures):
            d = rng.integers(500, 3000, depth.shape, dtype=np.uint16)
            w.write_capture(100_000 + 33_333 * k, d, d, rng.integers(0, 256, (720, 1280, 3), dtype=np.uint8))
    return path


def test_a_recording_decodes_only_the_captures_asked_for(tmp_path, monkeypatch) -> None:
    from goatlab.capture.recording import Recording

    decoded = []
    real = Recording._decode
    monkeypatch.setattr(Recording, "_decode", lambda self, name, packet: decoded.append(name) or real(self, name, packet))
    with open_source(_recording(tmp_path / "cam.mkv", 4)) as source:
        frames = list(source)  # the index: no image decoded
        assert [f.name for f in frames] == ["00000", "00001", "00002", "00003"] and decoded == []
        assert frames[2].frame.depth.shape == (576, 640) and sorted(decoded) == ["color", "depth", "ir"]


@pytest.fixture
def no_server(monkeypatch):
    """The live app's server must not start."""
    import goatlab.ui.live as live

    def refuse(*args, **kwargs):
        raise AssertionError("the server started")

    monkeypatch.setattr(live, "start_server", refuse)


def _refused(capsys, argv: list[str]) -> str:
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    return err


def test_live_refuses_bad_sources_before_serving(tmp_path, capsys, no_server) -> None:
    whole = _recording(tmp_path / "whole.mkv", 6)
    cut = tmp_path / "cut.mkv"
    data = whole.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.7)])
    err = _refused(capsys, ["ui", "live", str(cut)])
    assert str(cut) in err and "cut short" in err

    if SEQUENCE.is_dir():  # frame folders whose depth is 8-bit
        folder = tmp_path / "eight_bit"
        shutil.copytree(SEQUENCE / "frame_000", folder / "frame_000")
        depth = cv2.imread(str(folder / "frame_000" / "depth.png"), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(folder / "frame_000" / "depth.png"), (depth // 16).astype(np.uint8))
        err = _refused(capsys, ["ui", "live", str(folder)])
        assert str(folder / "frame_000" / "depth.png") in err

    err = _refused(capsys, ["ui", "live", "synthetic", "--frames", "0"])
    assert err.startswith("goatlab: error: synthetic:") and "1 or more" in err
    err = _refused(capsys, ["ui", "live", "--export", str(tmp_path / "out.txt")])
    assert "out.txt" in err and ".csv or .json" in err
