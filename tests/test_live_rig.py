"""Live several cameras: the live combinator's matching by device timestamp (a dropped or lagging camera
left out of its moment, a sync fault stopping the stream), and the pyk4a plugin's several devices with
a fake pyk4a (sync modes and serials read, unsynchronised or foreign devices refused, subordinates
started before the master). No rendering, no browser."""

from __future__ import annotations

import json
import sys
import types

import numpy as np
import pytest

from goatlab.capture.cameras import Camera, Intrinsics
from goatlab.capture.frames import RGBDFrame
from goatlab.capture.live_rig import RigMatcher, LiveRigSource, open_live_rig
from goatlab.capture.rig import Rig, write_rig
from goatlab.capture.segment import SourceFault
from goatlab.capture.sources import NamedFrame
from goatlab.cli import main as cli_main
from goatlab.closing import Closing
from goatlab.io.errors import GoatlabInputError

K = Intrinsics(width=8, height=6, fx=5.0, fy=5.0, cx=4.0, cy=3.0)
CAMERAS = {n: Camera(n, K, np.eye(4)) for n in ("side", "top")}


def _frame(t: float) -> NamedFrame:
    return NamedFrame(f"{t:.3f}", RGBDFrame(np.full((6, 8), 1000, np.uint16), np.zeros((6, 8, 3), np.uint8), K),
                      timestamp_s=t)  # fmt: skip


def _pushed(matcher: RigMatcher, arrivals: list[tuple[str, float]]) -> list:
    out = []
    for cam, t in arrivals:
        out += matcher.push(cam, _frame(t))
    return out


def test_frames_are_matched_by_timestamp_and_a_dropped_one_left_out() -> None:
    m = RigMatcher(["side", "top"], tolerance_s=0.005, lag_s=0.1)
    # top's clock 1 ms after side's; top drops the frame at 33 ms; arrivals interleave out of step.
    got = _pushed(m, [("side", 0.0), ("side", 0.033), ("top", 0.001), ("side", 0.066), ("top", 0.067)])
    assert [sorted(c.frames) for c in got] == [["side", "top"], ["side"], ["side", "top"]]
    assert got[1].missing["top"].startswith("dropped this moment") and got[0].missing == {}
    assert got[0].time_s == pytest.approx(0.0005)
    assert m.push("side", _frame(0.1)) == []  # top is waited for: nothing later from it yet


def test_a_lagging_camera_is_left_out_and_its_late_frames_discarded() -> None:
    m = RigMatcher(["side", "top"], tolerance_s=0.005, lag_s=0.09)
    got = _pushed(m, [("top", 0.0), ("side", 0.0)] + [("side", k / 30) for k in range(1, 6)])
    # top sends nothing after 0 s: the moments more than 90 ms before side's newest go on without it
    assert [sorted(c.frames) for c in got] == [["side", "top"], ["side"], ["side"]]
    assert "lagging" in got[1].missing["top"]
    assert m.push("top", _frame(1 / 30)) == [] and m.late["top"] == 1  # too late for its moment: discarded
    rest = m.end("top") + m.end("side")  # the streams end: no one is waited for
    assert [sorted(c.frames) for c in rest] == [["side"]] * 3 and rest[0].missing["top"] == "its stream ended"


class FakeLive(Closing):
    """A camera's live stream: frames at the given device times."""

    def __init__(self, name: str, times: list[float]) -> None:
        self.description, self.times, self.closed = name, times, False

    def __iter__(self):
        return (_frame(t) for t in self.times)

    def close(self) -> None:
        self.closed = True


def test_the_live_combinator_gives_rig_frames_and_stops_on_a_sync_fault() -> None:
    times = [k / 30 for k in range(6)]
    sources = {"side": FakeLive("side", times), "top": FakeLive("top", [t + 0.001 for t in times if t != times[2]])}
    # (a long lag: the fake streams run at no pace, one thread may be far ahead of the other)
    with LiveRigSource(sources, CAMERAS, lag_s=10.0) as live:
        frames = [n.frame for n in live]
    assert [sorted(f.frames) for f in frames] == [["side", "top"]] * 2 + [["side"]] + [["side", "top"]] * 3
    assert "dropped" in frames[2].missing["top"] and frames[0].cameras == CAMERAS
    assert all(s.closed for s in sources.values())
    # top's clock 15 ms off (beyond the 5 ms tolerance): no two cameras ever share a moment
    many = [k / 30 for k in range(40)]
    skewed = LiveRigSource({"side": FakeLive("side", many), "top": FakeLive("top", [t + 0.015 for t in many])}, CAMERAS,
                           lag_s=10.0)  # fmt: skip
    with skewed, pytest.raises(SourceFault, match="no two cameras' frames within 5 ms: a clock or sync fault"):
        list(skewed)


# ---- the pyk4a plugin with a fake pyk4a ---------------------------------------------------------


class _Enum:
    def __getattr__(self, name: str) -> str:
        return name


def fake_pyk4a(devices: dict[int, tuple[str, bool, bool]]) -> types.ModuleType:
    """A pyk4a whose connected devices are ``{index: (serial, sync_in, sync_out)}``; ``started`` lists
    the devices started, in order, with their wired sync mode."""
    mod = types.ModuleType("pyk4a")
    mod.started = []

    class K4AException(Exception):
        pass

    class Config:
        def __init__(self, **kw) -> None:
            self.__dict__.update(kw)

    class PyK4A:
        def __init__(self, config: Config | None = None, device_id: int = 0) -> None:
            self.config, self.device_id = config, device_id

        def open(self) -> None:
            if self.device_id not in devices:
                raise K4AException(f"device {self.device_id} not found")
            self.serial, *jacks = devices[self.device_id]
            self.sync_jack_status = tuple(jacks)

        def close(self) -> None: ...

        def start(self) -> None:
            self.open()
            mod.started.append((self.device_id, self.config.wired_sync_mode))

        def stop(self) -> None: ...

    mod.K4AException, mod.Config, mod.PyK4A = K4AException, Config, PyK4A
    mod.ColorResolution = mod.DepthMode = mod.FPS = mod.ImageFormat = mod.WiredSyncMode = _Enum()
    return mod


@pytest.fixture
def rig_file(tmp_path):
    def write(serials: dict[str, str]) -> str:
        return str(write_rig(tmp_path / "rig.json", Rig(list(CAMERAS.values()), serials, {})))

    return write


def test_several_kinects_open_as_the_rig_subordinates_first(monkeypatch, rig_file) -> None:
    fake = fake_pyk4a({0: ("000111", False, True), 1: ("000222", True, False)})  # 0 the master, 1 its subordinate
    monkeypatch.setitem(sys.modules, "pyk4a", fake)
    live = open_live_rig(["kinect:0", "kinect:1"], rig_file({"side": "000222", "top": "000111"}))
    try:
        assert {c: (s.serial, s.sync_mode) for c, s in live.sources.items()} == {
            "side": ("000222", "subordinate"), "top": ("000111", "master")}  # by serial, not by index
        assert fake.started == [(1, "SUBORDINATE"), (0, "MASTER")]  # the master last, as the SDK needs
    finally:
        live.close()


@pytest.mark.parametrize("devices, serials, says", [
    ({0: ("000111", False, False), 1: ("000222", False, False)}, {},
     "kinect:0 (serial 000111) and kinect:1 (serial 000222): standalone, so the cameras' frames are not synchronised; "
     "a rig needs the wired sync cable"),
    ({0: ("000111", False, True), 1: ("000999", True, False)}, {"side": "000111", "top": "000222"},
     "kinect:1 (serial 000999): not a camera of the rig (its serials: side 000111, top 000222)"),
    ({0: ("000111", True, True), 1: ("000222", True, False)}, {}, "0 wired masters; a rig needs one"),
    ({0: ("000111", False, True)}, {}, "kinect:1: cannot open the device (device 1 not found"),
])  # fmt: skip
def test_unsynchronised_or_foreign_kinects_are_refused_in_one_line(devices, serials, says, monkeypatch, rig_file,
                                                                   capsys) -> None:  # fmt: skip
    fake = fake_pyk4a(devices)
    monkeypatch.setitem(sys.modules, "pyk4a", fake)
    monkeypatch.setattr("goatlab.ui.common.viser.ViserServer", lambda *_, **__: pytest.fail("served"))
    assert cli_main(["ui", "live", "kinect:0", "kinect:1", "--rig", rig_file(serials)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err
    assert fake.started == []  # nothing started before the refusal


def test_a_live_rig_is_every_cameras_kinect(rig_file, tmp_path) -> None:
    with pytest.raises(GoatlabInputError, match="side.mkv: mixed with live cameras"):
        open_live_rig(["kinect:0", str(tmp_path / "side.mkv")], rig_file({}))
    with pytest.raises(GoatlabInputError, match="kinect:0: named twice"):
        open_live_rig(["kinect:0", "kinect"], rig_file({}))
    doc = json.loads((tmp_path / "rig.json").read_text())
    assert [c["serial"] for c in doc["cameras"]] == ["", ""]
