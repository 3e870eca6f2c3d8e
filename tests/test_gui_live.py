"""The live view and the studio in headless chromium (WebGL in software): live fits a generated
three-frame walk and shows its measurements, pauses and steps; the studio registers a scan with short
stages, shows the heat map, accepts the fit, refuses bad input without writing, and learns a shape
space. The browser tests skip, saying why, without /usr/bin/chromium or playwright (the fixtures are
conftest.py's, the helpers test_gui.py's)."""

from __future__ import annotations

import importlib.util
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
from browser import wait_for
from test_gui import _drawn, needs_browser

from goatlab.cli import main as cli_main
from goatlab.fit.fit_dir import read_fit_dir
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.sequence import aggregate_measurements
from goatlab.io.errors import GoatlabInputError
from goatlab.io.meshes import save_mesh
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, load_model

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_data" / "synth"
FRAME = SAMPLE / "goat_000" / "standing_00"


def _page_text(page, needle: str, timeout: float) -> str:
    """The page's text once it shows ``needle``."""
    return wait_for(lambda: next((t for t in [page.inner_text("body")] if needle in t), None), timeout,
                    f"the page to show {needle!r}", every=0.5)  # fmt: skip


def test_apps_refuse_bad_arguments_in_one_line(capsys) -> None:
    assert cli_main(["ui", "studio", "/no/such/folder"]) == 2
    assert "folder not found" in capsys.readouterr().err
    assert cli_main(["ui", "live", "/no/such/recording.mkv"]) == 2
    assert "no such file or folder" in capsys.readouterr().err
    assert cli_main(["ui", "live", "kinect:left"]) == 2
    assert "kinect:DEVICE" in capsys.readouterr().err
    for app in ("live", "studio"):
        with pytest.raises(SystemExit) as done:
            cli_main(["ui", app, "--help"])
        assert done.value.code == 0 and "--port" in capsys.readouterr().out


def test_live_sources(model_data) -> None:
    from goatlab.capture.sources import FolderSource, camera_device
    from goatlab.synth.single_view import SyntheticWalk
    from goatlab.ui.live_source import SAMPLE_WALK, source_opener

    opener = source_opener("synthetic", model_data, 5, 0)
    walk = opener()
    assert isinstance(walk, SyntheticWalk) and len(walk) == 5 and opener() is walk  # a restart replays its frames
    if SAMPLE_WALK is not None and SAMPLE_WALK.is_dir():  # a checkout ships the 2-second sample walk: the default
        sample = source_opener(None, model_data, 5, 0)()
        assert isinstance(sample, FolderSource) and len(sample) == 60 and sample.names[0] == "frame_000"
    assert camera_device("kinect") == 0 and camera_device("kinect:2") == 2 and camera_device("synthetic") is None


@pytest.mark.skipif(importlib.util.find_spec("pyk4a") is not None, reason="pyk4a is installed: no message to check")
def test_live_shows_why_the_kinect_cannot_open(model_data, served) -> None:
    from goatlab.ui.live import LiveApp
    from goatlab.ui.live_source import source_opener

    app = LiveApp(served.server, source_opener("kinect", model_data, 1, 0), FrameFitter(GoatModel(model_data)))
    served.defer(app.close)
    wait_for(lambda: "pyk4a" in app.gui.messages.content, 60, "the missing-SDK message")
    assert app.gui.messages.content.startswith("**Error:**") and "Traceback" not in app.gui.messages.content
    assert not app.player.playing


class GatedFitter(FrameFitter):
    """A fitter whose every frame (:meth:`FrameFitter.next_fit`) waits for the test to let it through,
    so the test, not the machine's speed, decides where the fitting thread is when it presses a button."""

    def __init__(self, model: GoatModel) -> None:
        super().__init__(model)
        self.started = 0  # fits begun
        self._allowed = 0
        self._cond = threading.Condition()

    def allow(self, n: int = 1) -> None:
        with self._cond:
            self._allowed += n
            self._cond.notify_all()

    def next_fit(self, *args, **kwargs):
        with self._cond:
            self.started += 1
            self._cond.notify_all()
            if not self._cond.wait_for(lambda: self._allowed > 0, timeout=600):
                raise TimeoutError("the test never let this fit through")
            self._allowed -= 1
        return super().next_fit(*args, **kwargs)


@needs_browser
def test_live_fits_a_sequence_and_shows_its_measurements(browser, gui, model_data, tmp_path) -> None:
    from goatlab.synth.single_view import SyntheticWalk
    from goatlab.ui.live import LiveApp

    walk = SyntheticWalk(model_data, frames=3, seed=0)
    fitter = GatedFitter(GoatModel(model_data))
    herd = tmp_path / "herd.sqlite"
    app = LiveApp(gui.server, lambda: walk, fitter, herd=herd, drop_frames=False, loop=False)  # every frame, once
    gui.defer(app.close)
    gui.defer(lambda: fitter.allow(10))  # a fit still waiting ends, so the thread can stop
    # No browser yet: the source is open, and waits to play until one connects.
    wait_for(lambda: app.gui.source.content.startswith("**Source:**"), 60, "the source to open")
    assert fitter.started == 0 and not app.player.playing
    page, _ = gui.open()
    # Playing: the first frame is being fitted when Pause is pressed, so it is the only one.
    wait_for(lambda: fitter.started == 1, 150, "the first fit to begin", every=0.1)
    page.get_by_role("button", name="Pause", exact=True).click()
    wait_for(lambda: not app.player.playing, 20, "the pause")
    fitter.allow()
    wait_for(lambda: app.outcomes == 1, 150, "the first frame fitted", every=0.2)
    assert page.get_by_role("button", name="Play", exact=True).is_enabled()
    page.get_by_role("button", name="Step", exact=True).click()  # one more frame, then paused again
    wait_for(lambda: fitter.started == 2, 60, "the stepped fit to begin", every=0.1)
    assert not app.player.playing
    fitter.allow()
    wait_for(lambda: app.outcomes == 2, 150, "the stepped frame fitted", every=0.2)
    assert fitter.started == 2  # paused after the step
    page.get_by_role("button", name="Play", exact=True).click()
    wait_for(lambda: fitter.started == 3, 60, "the last fit to begin", every=0.1)
    fitter.allow()
    wait_for(lambda: "End of the source" in app.gui.messages.content, 150, "the end of the walk", every=0.2)
    assert app.outcomes == 3 and not app.player.playing and fitter.started == 3
    if app.last.fit is not None:  # the panel shows the last frame's measurements
        text = _page_text(page, f"This frame: {app.last.name}.", 60)
        assert f"{app.last.fit.measurements.body_height / 10:.1f}" in text
    text = _page_text(page, "withers height (BH)", 60)
    assert "fits/s" in text and "frames/s drawn" in text and "Quality:" in text and "measure (cm)" in text
    assert ("median" in text) == bool(app.fits)  # the running median of the frames that fitted well
    # The sequence's one shape, once two good frames are in, beside it (refined in its own thread).
    assert app.refiner.wait_idle(300)
    if app.refiner.shape is not None:
        _page_text(page, "One shape fitted to", 60)
    else:
        assert "One shape fitted to" not in text
    assert _drawn(browser.canvas_pixels(page))
    if app.fits:  # the running median, saved to the herd under the goat ID typed in
        from goatlab.herd.records import HerdDB

        app.gui.goat_id.value = "DE-0417"  # as typed into the Goat ID field
        page.get_by_role("button", name="Save to herd", exact=True).click()
        wait_for(lambda: "Saved goat DE-0417" in app.gui.messages.content, 30, "the herd record")
        [record] = HerdDB(herd).records("DE-0417")
        shape = app.refiner.shape
        expected = (shape.measurements.body_height if shape is not None
                    else aggregate_measurements(list(app.fits)).values["body_height"])  # fmt: skip
        assert record.command == "live" and record.values["body_height"] == pytest.approx(expected)
    page.get_by_role("button", name="Restart", exact=True).click()  # at the end: plays again from the first
    wait_for(lambda: fitter.started == 4, 60, "the restarted walk's first fit", every=0.1)
    assert app.player.playing and app.outcomes == 0


@needs_browser
def test_studio_registers_accepts_and_learns_a_space(browser, gui, tmp_path) -> None:
    from goatlab.ui.studio import StudioApp

    data = tmp_path / "scans"
    shutil.copytree(FRAME, data, ignore=shutil.ignore_patterns("views"))  # scan.ply, its landmarks, gt/
    fits = tmp_path / "fits"
    app = StudioApp(gui.server, data, DEFAULT_MODEL_PATH, fits)
    for i in range(len(app.stages)):
        app.set_stage(i, max_iters=10)  # as typed into the panel
    app.set_stage(0, landmark=2.0)
    assert [s.max_iters for s in app.stages] == [10] * 4 and app.stages[0].weights["landmark"] == 2.0
    page, _ = gui.open()
    browser.dismiss_notifications(page)
    page.get_by_role("button", name="Register", exact=True).click()
    wait_for(lambda: app.fitted is not None and not app.running, 120, "the registration", every=0.5)
    assert app.fitted.registration.quality["flag"] in ("good", "poor")

    def blue_pixels() -> int:
        px = browser.canvas_pixels(page).astype(int)
        return int(((px[..., 2] > 150) & (px[..., 0] < 110)).sum())

    wait_for(lambda: blue_pixels() > 2000, 30, "the heat map to be drawn", every=0.5)
    page.get_by_role("button", name="Accept", exact=True).click()
    out = fits / "scan"
    wait_for(lambda: (out / "fit.json").is_file(), 20, "the accepted fit folder")
    fit = read_fit_dir(out)
    assert fit.source.scan == str(data / "scan.ply") and "gt_chamfer" in fit.metrics
    # fit.json records the stages as edited, each with its loss per iteration; the page plots them.
    assert [s["max_iters"] for s in fit.stages] == [10] * 4 and fit.stages[0]["weights"]["landmark"] == 2.0
    assert all(len(s["run"]["history"]) == s["run"]["iterations"] for s in fit.stages)
    _page_text(page, "loss per iteration", 20)  # the loss plot's title
    app.accept()  # again: the first is kept
    assert (out / "fit.prev.json").is_file() and (out / "rest.prev.ply").is_file()
    # Stop: the fit shown before comes back (not the half-fitted goat).
    finished = app.fitted
    app.register()
    app.stop()  # at its first update
    wait_for(lambda: not app.running, 120, "the stopped registration", every=0.2)
    assert app.fitted is finished and "back to the last finished fit" in app.gui.messages.content
    assert not app.gui.accept.disabled

    # Bad input is shown in the page and writes nothing.
    written = {p: p.stat().st_mtime_ns for p in out.iterdir()}
    app.gui.landmarks_path.value = str(SAMPLE / "goat_001" / "walking_00" / "scan.landmarks.json")
    page.get_by_role("button", name="Register", exact=True).click()
    _page_text(page, "off the scan", 60)  # the foreign landmarks' message
    (tmp_path / "notes.ply").write_text("not a mesh\n")
    app.gui.scan_path.value = str(tmp_path / "notes.ply")
    page.get_by_role("button", name="Register", exact=True).click()
    _page_text(page, "not a readable ply file", 30)
    assert {p: p.stat().st_mtime_ns for p in out.iterdir()} == written

    # A second goat (another shape) beside the accepted one: a one-component space.
    model = load_model(DEFAULT_MODEL_PATH)
    shutil.copytree(out, fits / "other")
    save_mesh(fits / "other" / "rest.ply", model.v_template + 1.5 * model.shapedirs[:, :, 0], model.f)
    page.get_by_role("tab", name="Shape space").click()
    page.get_by_role("button", name="Build from accepted fits", exact=True).click()
    wait_for(lambda: app.space is not None, 60, "the shape space")
    assert app.space.num_components == 1 and app.space.goat_ids == ("other", "scan")
    _page_text(page, "explained variance", 20)  # the plot's title
    app.gui.sd.value = 3.0
    d = app.space.model
    assert np.allclose(app.shape(1, 3.0), d.v_template + 3.0 * d.shapedirs[:, :, 0])
    first = app.save_space(fits / "space.npz")
    assert first == fits / "space.npz" and app.save_space(first) == fits / "space.v2.npz"
    assert load_model(first).num_betas == 1
    with pytest.raises(GoatlabInputError, match="model in use"):
        app.save_space(DEFAULT_MODEL_PATH)


def test_studio_stop_after_a_restart_shows_the_fit_accepted_on_disk(model_data, served, tmp_path) -> None:
    """With no finished fit in memory (a restarted studio), Stop draws the fit accepted for the scan
    (its posed.ply), not the half-fitted goat; without one, it draws none."""
    from goatlab.fit.fit_dir import POSED_PLY
    from goatlab.ui.studio import StudioApp

    data = tmp_path / "scans"
    shutil.copytree(FRAME, data, ignore=shutil.ignore_patterns("views"))
    fits = tmp_path / "fits"
    app = StudioApp(served.server, data, DEFAULT_MODEL_PATH, fits)
    goats = served.server.scene._handle_from_node_name  # the scene's nodes, by name (viser has no public lookup)
    for accepted in (False, True):
        if accepted:  # an accepted fit of the scan on disk: a goat unlike the fitted one, to tell apart
            (fits / "scan").mkdir(parents=True)
            save_mesh(fits / "scan" / POSED_PLY, model_data.v_template + [0.0, 0.0, 5.0], model_data.f)
        app.register()
        app.stop()  # at its first update
        wait_for(lambda: not app.running, 120, "the stopped registration", every=0.1)
        assert app.fitted is None and app.gui.accept.disabled
        if accepted:
            assert "showing the fit accepted before" in app.gui.messages.content
            drawn = np.asarray(goats["/fitting/goat"].vertices)
            assert np.allclose(drawn, model_data.v_template + [0.0, 0.0, 5.0], atol=1e-5)
        else:
            assert "no fit of this scan was accepted" in app.gui.messages.content
            assert "/fitting/goat" not in goats


@needs_browser
def test_live_keeps_serving_and_drops_frames_while_a_slow_fit_runs(gui, model_data) -> None:
    """The sample walk arrives at the sensor's 30 frames a second while the first fit is held: the page
    still answers (its Pause button pauses, the panel's message reaches it), the frames that arrived
    meanwhile are dropped but the newest, which is fitted next, and the panel shows the count."""
    from goatlab.capture.sources import open_source
    from goatlab.ui.live import LiveApp
    from goatlab.ui.live_source import SAMPLE_SEQUENCE

    if SAMPLE_SEQUENCE is None or not SAMPLE_SEQUENCE.is_dir():
        pytest.skip("no sample walk in this install")
    fitter = GatedFitter(GoatModel(model_data))
    app = LiveApp(gui.server, lambda: open_source(str(SAMPLE_SEQUENCE)), fitter, sensor_fps=30.0, loop=False)
    gui.defer(app.close)
    gui.defer(lambda: fitter.allow(10))
    page, _ = gui.open()
    wait_for(lambda: fitter.started == 1, 150, "the first fit to begin", every=0.1)
    _page_text(page, "Fitting frame frame_000", 120)  # the panel reaches the page while the fit is held
    # The sensor goes on: its other 11 frames arrive; all but the newest are dropped.
    wait_for(lambda: app.sensor is not None and app.sensor.received == 12, 60, "the walk's frames to arrive")
    assert app.sensor.dropped == 10 and fitter.started == 1 and app.outcomes == 0
    page.get_by_role("button", name="Pause", exact=True).click()  # served while the fit is held
    wait_for(lambda: not app.player.playing, 30, "the pause")
    fitter.allow(2)
    wait_for(lambda: app.outcomes == 2, 300, "the first and the newest frame fitted", every=0.2)
    assert [fitter.started, app.last.name] == [2, "frame_011"]
    _page_text(page, "10 dropped", 60)
