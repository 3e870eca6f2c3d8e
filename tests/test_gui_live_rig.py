"""``goatlab ui live`` of several cameras: a short synthetic two-camera recording (side + overhead, the
overhead camera dropping the middle capture) played with its rig, in headless chromium: each capture
fitted in the rig's world frame, both cameras named, the dropped one shown missing; and the refusals
before serving (several sources without a rig, a camera not in the rig, intrinsics not the rig's, a
sync fault), each in one line."""

from __future__ import annotations

import json
import shutil

import pytest
from browser import wait_for
from test_gui import needs_browser

from goatlab.cli import main as cli_main
from goatlab.fit.rgbd import FrameFitter
from goatlab.model import GoatModel

SIDE, TOP = "cam0_side_2.0m", "overhead"


@pytest.fixture(scope="module")
def recordings(rig_walk, tmp_path_factory) -> list[str]:
    """One recording per camera and rig.json; the overhead camera drops capture 1."""
    from goatlab.synth.rig_views import write_rig_recordings

    return [str(p) for p in write_rig_recordings(tmp_path_factory.mktemp("rec"), rig_walk, drop={TOP: {1}})]


@pytest.fixture
def no_server(monkeypatch) -> None:
    monkeypatch.setattr("goatlab.ui.common.viser.ViserServer", lambda *_, **__: pytest.fail("a server was started"))


def _refused(capsys, argv: list[str]) -> str:
    assert cli_main(["ui", "live", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_a_rig_that_does_not_match_is_refused_before_serving(recordings, rig_walk, no_server, tmp_path, capsys) -> None:
    from goatlab.synth.rig_views import write_rig_recordings

    rig = str(next(iter({p.rsplit("/", 1)[0] for p in recordings}))) + "/rig.json"
    assert "several cameras need the rig" in _refused(capsys, recordings)
    nope = tmp_path / "nope.mkv"
    shutil.copy(recordings[1], nope)
    assert "camera 'nope' is not in" in _refused(capsys, [recordings[0], str(nope), "--rig", rig])
    doc = json.loads(open(rig).read())
    doc["cameras"][1]["intrinsics"]["fx"] += 5
    (tmp_path / "focal.json").write_text(json.dumps(doc))
    line = _refused(capsys, [*recordings, "--rig", str(tmp_path / "focal.json")])
    assert f"camera '{TOP}'" in line and "fx" in line
    skewed = write_rig_recordings(tmp_path / "skewed", rig_walk[:2], offset_ms={TOP: 15.0})
    line = _refused(capsys, [*map(str, skewed), "--rig", str(tmp_path / "skewed" / "rig.json")])
    assert "sync fault" in line and "15.0 ms" in line


@needs_browser
def test_live_fits_a_rigs_recordings_and_shows_each_camera(gui, recordings, model_data) -> None:
    from goatlab.ui.live import LiveApp
    from goatlab.ui.live_source import rig_opener

    rig = recordings[0].rsplit("/", 1)[0] + "/rig.json"
    opener = rig_opener(recordings, rig)  # as `goatlab ui live side.mkv overhead.mkv --rig rig.json` opens them
    app = LiveApp(gui.server, opener, FrameFitter(GoatModel(model_data)), drop_frames=False, loop=False)
    gui.defer(app.close)
    page, _ = gui.open()
    wait_for(lambda: "End of the source" in app.gui.messages.content, 600, "the three captures fitted", every=0.5)
    assert app.outcomes == 3 and app.rig_fits == 3 and dict(app.missing) == {TOP: 1}
    fit = app.last.fit
    assert fit.rig["cameras"] == [SIDE, TOP] and fit.rig["missing"] == {}
    assert abs(fit.posed_vertices[:, 2].min()) < 0.05  # in the rig's world frame: the floor at z = 0
    nodes = gui.server.scene._handle_from_node_name  # viser has no public lookup
    assert {f"/camera/points/{SIDE}", f"/camera/points/{TOP}", f"/camera/views/{TOP}"} <= set(nodes)
    text = wait_for(lambda: next((t for t in [page.inner_text("body")] if f"{TOP} missing from 1 of 3" in t), None),
                    60, "the panel to count the dropped capture", every=0.5)  # fmt: skip
    assert f"Cameras: {SIDE}, {TOP}" in text and "fits/s" in text
