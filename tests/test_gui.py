"""The viser apps: `goatlab ui` finds them through entry points; in headless chromium (WebGL in
software) the annotate app places a landmark where the scan is clicked and the rig app deforms the
goat around a moved joint. The browser tests skip, saying why, without /usr/bin/chromium or playwright."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from browser import CameraView, chromium_missing, free_port, wait_for

from goatlab.annotate.picking import ray_mesh_hit
from goatlab.cli import main as cli_main
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import read_landmarks
from goatlab.model import DEFAULT_MODEL_PATH, load_model
from goatlab.ui.common import is_loopback, start_server

REPO = Path(__file__).resolve().parents[1]
SAMPLE_SCAN = REPO / "sample_data" / "synth" / "goat_000" / "standing_00" / "scan.ply"
needs_browser = pytest.mark.skipif(chromium_missing() is not None, reason=f"no headless browser: {chromium_missing()}")


def test_ui_command_finds_apps_through_entry_points(capsys) -> None:
    assert cli_main(["ui"]) == 0 and "annotate, live, rig, studio" in capsys.readouterr().out
    assert cli_main(["ui", "nosuch"]) == 2 and "unknown app 'nosuch'" in capsys.readouterr().err
    ui = [sys.executable, "-m", "goatlab.cli", "ui"]
    r = subprocess.run([*ui, "annotate", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "--port" in r.stdout and "--host" in r.stdout and "data" in r.stdout
    r = subprocess.run([*ui, "annotate", "/no/such/folder"], capture_output=True, text=True)
    assert r.returncode == 2 and "no such scan file or folder" in r.stderr


def test_servers_stay_on_this_machine_unless_told(capsys) -> None:
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.20")
    server = start_server("0.0.0.0", free_port())
    server.stop()
    assert "warning: serving on 0.0.0.0" in capsys.readouterr().err


def _saved(path: Path) -> dict[str, str]:
    """Landmark name -> status in the file; empty while it is absent (atomic_write keeps the replaced
    version by renaming it first, so for an instant during a save there is no file)."""
    try:
        return {lm.name: lm.status for lm in read_landmarks(path)}
    except GoatlabInputError:
        return {}


def _changed(pixels: np.ndarray, before: np.ndarray) -> list[np.ndarray]:
    """``[pixels as int]`` when they differ visibly from ``before`` (a moved mesh), else ``[]``."""
    now = pixels.astype(int)
    return [now] if np.abs(now - before).max() > 50 else []


def _drawn(pixels: np.ndarray) -> bool:
    """Whether the canvas shows something (not a blank, single-colour view)."""
    return float(pixels.astype(float).std()) > 8.0


@needs_browser
def test_annotate_places_the_clicked_point(browser, gui, tmp_path) -> None:
    from goatlab.ui.annotate import AnnotateApp

    frame = tmp_path / "synth" / "goat_000" / "standing_00"
    frame.mkdir(parents=True)
    shutil.copy(SAMPLE_SCAN, frame / "scan.ply")  # without its ground-truth landmarks
    app = AnnotateApp(gui.server, tmp_path / "synth", "tester", None, DEFAULT_MODEL_PATH, tmp_path / "cache")
    page, client = gui.open()
    view = wait_for(lambda: app.views.get(client.client_id), 20, "the app's view of the browser")
    session = wait_for(lambda: view.session, 30, "the scan to open (by itself: the first unfinished)")
    wait_for(lambda: view.aimed, 60, "the scan to be framed")
    wait_for(lambda: _drawn(browser.canvas_pixels(page)), 40, "the scan to be drawn", every=0.5)
    page.get_by_role("button", name="Unsure").click()  # nothing placed yet: refused, visibly
    page.get_by_text("only a placed landmark can be unsure").first.wait_for(timeout=20_000)
    # A click where the camera sees the withers (the sample's truth) lands where that pixel's ray meets the scan.
    camera = CameraView(client)
    withers = read_landmarks(SAMPLE_SCAN.parent / "scan.landmarks.json").in_units("m")["withers"].position
    u, v = camera.pixels(withers)[0]
    expected = ray_mesh_hit(session.scan.mesh, camera.eye, camera.ray(u, v))
    assert expected is not None
    page.mouse.click(u, v)  # the canvas fills the page
    landmarks = frame / "scan.landmarks.json"
    wait_for(lambda: _saved(landmarks), 20, "the landmarks file")
    saved = read_landmarks(landmarks)
    assert saved.scan == "scan.ply" and saved.names == ("nose",)
    assert np.linalg.norm(saved["nose"].position - expected) < 0.01
    page.get_by_role("button", name="Occluded").click()
    wait_for(lambda: _saved(landmarks).get("eye_l") == "occluded", 20, "eye_l to be marked occluded")
    wait_for(lambda: session.current == "eye_r", 20, "the next landmark")  # the file is saved first
    page.get_by_role("button", name="Undo").click()
    wait_for(lambda: _saved(landmarks) == {"nose": "placed"}, 20, "the undo")
    assert (frame / "scan.landmarks.lock").exists()
    gui.close()  # the page closed, the server stopped
    wait_for(lambda: not (frame / "scan.landmarks.lock").exists(), 10, "the lock to be released")


@needs_browser
def test_rig_deforms_around_a_moved_joint_and_saves_a_new_version(browser, gui, tmp_path) -> None:
    from goatlab.ui.rig import RigApp

    model_path = tmp_path / "goat_model.npz"
    shutil.copy(DEFAULT_MODEL_PATH, model_path)
    app = RigApp(gui.server, load_model(model_path), model_path, selected="elbow_r")
    page, _ = gui.open()
    wait_for(lambda: _drawn(browser.canvas_pixels(page)), 40, "the goat to be drawn", every=0.5)
    browser.dismiss_notifications(page)
    joint = app.selected
    pose = np.zeros_like(app.pose)
    pose[joint, 1] = np.radians(50)
    rest_pixels = browser.canvas_pixels(page).astype(int)
    app.set_pose(pose)
    assert app.gui.pose[1].value == 50  # the sliders show the selected joint's pose
    [bent_pixels] = wait_for(lambda: _changed(browser.canvas_pixels(page), rest_pixels), 60,
                             "the bent goat to be drawn", every=0.5)  # fmt: skip
    bent = app.vertices.copy()
    app.move_joint(joint, app.posed_joints[joint] + [0.0, 0.0, 0.03])  # what the gizmo does at release
    assert np.abs(app.vertices - bent).max() > 0.01  # the forearm swings about the new pivot
    wait_for(lambda: _changed(browser.canvas_pixels(page), bent_pixels), 60, "the moved goat to be drawn",
             every=0.5)  # fmt: skip
    page.get_by_role("button", name="Save model").click()  # rebinds first
    path = tmp_path / "goat_model.v2.npz"
    wait_for(lambda: path.exists() and app.gui.messages.content.startswith("Saved"), 30, "the saved model")
    saved = load_model(path)
    original = load_model(model_path)
    assert not np.array_equal(saved.weights, original.weights)
    assert np.array_equal(original.J_regressor, load_model(DEFAULT_MODEL_PATH).J_regressor)


def test_a_taken_or_impossible_port_is_refused_not_moved() -> None:
    import socket

    from goatlab.ui.common import check_port

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(GoatlabInputError, match=f"127.0.0.1:{port}: cannot serve there"):
            start_server(port=port)
    with pytest.raises(GoatlabInputError, match="--port 99999: a port is a number from 1 to 65535"):
        check_port("127.0.0.1", 99999)
    r = subprocess.run([sys.executable, "-m", "goatlab.cli", "ui", "annotate", str(SAMPLE_SCAN.parent / "cameras.json")],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and "cameras.json" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_rig_bends_a_joint_with_the_rings_mirrors_it_and_undoes(model_data, served) -> None:
    from scipy.spatial.transform import Rotation

    from goatlab.ui.rig import RigApp

    app = RigApp(served.server, model_data, DEFAULT_MODEL_PATH, selected="elbow_r")
    j, k = app.names.index("elbow_r"), app.names.index("elbow_l")
    parent = app.transforms[model_data.parents[j]][:3, :3]
    turn = Rotation.from_rotvec([0.0, 0.6, 0.0])  # the rings turn the joint's frame 0.6 rad about the goat's Y
    target = turn * Rotation.from_matrix(parent)
    x, y, z, w = target.as_quat()
    app.rotate_joint(j, np.array([w, x, y, z]))
    np.testing.assert_allclose(app.transforms[j][:3, :3], target.as_matrix(), atol=1e-6)  # the joint's frame
    assert app.gui.pose[1].value == pytest.approx(np.degrees(app.pose[j, 1]), abs=1)
    bent = app.vertices.copy()
    assert app.mirror() == "elbow_l"
    np.testing.assert_allclose(app.pose[k], app.pose[j] * [-1, 1, -1])
    # the left forearm now bends as the right one, mirrored across the midline
    right, left = model_data.weights[:, j] > 0.5, model_data.weights[:, k] > 0.5
    assert np.abs(app.vertices[left] - bent[left]).max() > 0.01 and np.allclose(app.vertices[right], bent[right], atol=1e-3)
    assert app.undo() and np.allclose(app.vertices, bent)
    assert app.undo() and not app.pose.any() and not app.undo()  # back to the rest pose, then nothing left
    with pytest.raises(GoatlabInputError, match="on the midline"):
        app.select(app.names.index("withers"))
        app.mirror()
