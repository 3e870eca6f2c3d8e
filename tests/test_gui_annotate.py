"""The annotate app in headless chromium (WebGL in software; ``tests/browser.py``), as an annotator
uses it: it opens straight into the first unfinished scan, framed beside the panel; a click into a
hole of the scan at a leg saves nothing behind the surface and says its snap distance in a
notification in sight (it was only in the panel's last line, below the fold); a click sends the new marker and
nothing else that is large; a whole scan is done with hotkeys alone; a plain drag on a marker
never moves it (a shift-drag does, along the surface); two annotators on one scan keep their own
sets. Waits are on the app's state, never on time. Skipped, saying why, without a browser."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from browser import CameraView, SentLog, chromium_missing, wait_for

from goatlab.annotate.picking import pick_visible, ray_mesh_hit
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import read_landmarks
from goatlab.model import DEFAULT_MODEL_PATH, LANDMARK_NAMES

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_data" / "synth" / "goat_000"
WIDTH, HEIGHT = BROWSER_SIZE = 1280, 800  # the size a farm laptop shows (the browser fixture's)
pytestmark = pytest.mark.skipif(chromium_missing() is not None, reason=f"no headless browser: {chromium_missing()}")


@pytest.fixture(scope="module")
def pictures(tmp_path_factory) -> Path:
    """One cache of the reference pictures for the module's apps (each picture is drawn once)."""
    return tmp_path_factory.mktemp("reference-pictures")


def _dataset(root: Path, mesh: str = "scan.ply", done: tuple[str, ...] = ()) -> Path:
    """Both sample frames of goat_000 as a dataset (``mesh``: the fused scan, or ``gt/mesh.ply``, the
    small hole-free goat); the frames in ``done`` keep their ground-truth landmarks (finished)."""
    for frame in ("standing_00", "walking_00"):
        folder = root / "goat_000" / frame
        folder.mkdir(parents=True)
        shutil.copy(SAMPLE / frame / mesh, folder / "scan.ply")
        if frame in done:
            shutil.copy(SAMPLE / frame / "scan.landmarks.json", folder / "scan.landmarks.json")
    return root


def _truth(frame: str) -> dict[str, np.ndarray]:
    return read_landmarks(SAMPLE / frame / "scan.landmarks.json").in_units("m").placed_positions()


def _drawn_at(page, u: float, v: float) -> bool:
    """Whether something is drawn at pixel (u, v) (not the white background): a small screenshot, as
    one of the whole canvas takes long in software."""
    from io import BytesIO

    from PIL import Image

    png = page.screenshot(clip={"x": u - 2, "y": v - 2, "width": 4, "height": 4})
    return bool((np.asarray(Image.open(BytesIO(png)).convert("RGB")) < 245).any())


def _saved(path: Path) -> dict:
    try:
        return {lm.name: lm for lm in read_landmarks(path)}
    except GoatlabInputError:  # absent (or, for an instant, being replaced)
        return {}


def _open_app(gui, data: Path, pictures: Path, what: str = "a scan to open", **options):
    """The annotate app on ``data`` with a tab open on it: (app, page, the tab's view, its session)
    once the scan has opened by itself."""
    from goatlab.ui.annotate import AnnotateApp

    app = AnnotateApp(gui.server, data, "tester", None, DEFAULT_MODEL_PATH, pictures, **options)
    page, client = gui.open()
    view = wait_for(lambda: app.views.get(client.client_id), 20, "the app's view of the browser")
    return app, page, view, wait_for(lambda: view.session, 60, what)


def _framed(view, client) -> CameraView:
    """The camera once the app has framed the scan and the browser has reported it back."""
    wait_for(lambda: view.aimed, 60, "the scan to be framed")
    return CameraView(client)


def _hole_pixel(session, camera: CameraView, region: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray] | None:
    """A pixel in ``region`` ((2, 2) pixel box) where the plain ray goes through a hole of the scan to a
    surface 30 mm or more behind the one seen round it, and its 8 neighbours too: (u, v, the point
    the app should place, the point behind)."""
    (u0, v0), (u1, v1) = region
    for v in np.arange(v0, v1, 3.0):
        for u in np.arange(u0, u1, 3.0):
            found = []
            for du in (-1, 0, 1):
                for dv in (-1, 0, 1):
                    d = camera.ray(u + du, v + dv)
                    behind = ray_mesh_hit(session.scan.mesh, camera.eye, d)
                    seen = pick_visible(session.scan, camera.eye, d)
                    if behind is None or seen.point is None or (behind - seen.point) @ d < 0.03:
                        break
                    found.append((seen.point, behind))
                else:
                    continue
                break
            if len(found) == 9:
                return float(u), float(v), found[4][0], found[4][1]
    return None


def test_opens_the_first_unfinished_scan_framed_and_a_hole_click_at_a_leg_saves_nothing_wrong(
    browser, gui, pictures, tmp_path
) -> None:
    from goatlab.ui.annotate_camera import PANEL_PX

    data = _dataset(tmp_path / "synth", done=("standing_00",))
    app, page, view, session = _open_app(gui, data, pictures, "a scan to open, with no click")
    client = view.client
    walking = data / "goat_000" / "walking_00"
    assert session.scan.path == walking / "scan.ply"  # the first frame is done: the second opens
    wait_for(lambda: "Dataset: 1/2 scans done, 32 landmarks left" in view.gui.progress.content, 30, "the progress")
    camera = _framed(view, client)
    # The whole goat in view, left of the panel; its nose (the first landmark) in sight.
    px = camera.pixels(session.scan.vertices)
    inside = (px[:, 0] >= 0) & (px[:, 0] <= WIDTH - PANEL_PX) & (px[:, 1] >= 0) & (px[:, 1] <= HEIGHT)
    assert inside.mean() > 0.99
    truth = _truth("walking_00")
    nose = camera.pixels(truth["nose"])[0]
    assert 0 < nose[0] < WIDTH - PANEL_PX and 0 < nose[1] < HEIGHT
    # A hole at a leg: from the elbows down to the hooves (the fore legs, else the hind legs).
    hole = None
    for leg in (("elbow", "carpus", "fore_hoof"), ("stifle", "hock", "hind_hoof")):
        legs = camera.pixels(np.stack([truth[f"{n}_{side}"] for n in leg for side in "lr"]))
        hole = hole or _hole_pixel(session, camera, np.stack([legs.min(0) - 10, legs.max(0) + 10]))
    assert hole is not None, "no hole at the legs in this view of the sample scan"
    u, v, seen, behind = hole
    sent = SentLog(client)
    browser.dismiss_notifications(page)
    page.mouse.click(u, v)  # the canvas fills the page
    landmarks = walking / "scan.landmarks.json"
    saved = wait_for(lambda: _saved(landmarks).get("nose"), 30, "the click to be saved")
    # On the surface seen round the hole (to within the snap rings: the browser's ray is the click's
    # to a pixel), at its depth, and not on the surface behind it.
    d = camera.ray(u, v)
    assert np.linalg.norm(saved.position - seen) < 0.02 and abs((saved.position - seen) @ d) < 0.01
    assert (behind - saved.position) @ d > 0.02 and saved.source == "clicked"
    assert session.scan.closest_points(saved.position[None])[1][0] < 1e-3
    wait_for(lambda: "snapped" in view.gui.messages.content, 30, "the snap to be reported")
    # ... and shown as a notification, in sight (the panel's last line is below the fold at 1280 x 800).
    box = page.wait_for_function("""() => {
        const e = [...document.querySelectorAll("div, p, span")].find(
            e => e.children.length === 0 && /^Snapped \\d+ mm$/.test(e.textContent.trim()));
        return e ? e.getBoundingClientRect().toJSON() : null;
    }""", timeout=30_000).json_value()  # where it is as it shows (it closes itself after a few seconds)
    assert 0 <= box["y"] and box["y"] + box["height"] <= HEIGHT and 0 <= box["x"] <= WIDTH
    # What the click sent: the one new marker and its name, a few panel rows and texts; not the scan.
    wait_for(lambda: any(m[:2] == ("IcosphereMessage", "/landmarks/nose") for m in sent.log), 20,
             "the marker to be sent")  # fmt: skip
    assert not any(name.startswith("/scan") for _, name, _ in sent.log)
    assert len(sent.log) < 30 and sum(size for *_, size in sent.log) < 200_000, sent.log  # the picture is the most
    # The marker drawn where clicked (benchmarks/bench_annotate.py measures how soon).
    box = {"x": u - 12, "y": v - 12, "width": 24, "height": 24}

    def marker_drawn() -> bool:
        from io import BytesIO

        from PIL import Image

        pixels = np.asarray(Image.open(BytesIO(page.screenshot(clip=box))).convert("RGB")).astype(int)
        return bool((np.abs(pixels - [30, 150, 60]).sum(axis=2) < 90).any())

    wait_for(marker_drawn, 60, "the marker to be drawn", every=0.1)


def _truth_proposer(scan, landmarks) -> dict[str, np.ndarray]:
    """Assisted mode's proposals: the frame's ground truth (the test is of the app, not of the fit)."""
    return _truth(scan.path.parent.name)


def test_a_full_landmark_pass_with_hotkeys_only(gui, pictures, tmp_path) -> None:
    data = _dataset(tmp_path / "synth", mesh="gt/mesh.ply")
    app, page, view, session = _open_app(gui, data, pictures, proposer=_truth_proposer)
    standing = session.scan.path
    truth = _truth("standing_00")
    # The browser has the app's key commands once it shows the scan's first prompt (sent after them).
    page.get_by_text("Click it on the scan").first.wait_for(timeout=120_000)
    page.mouse.move(200, 300)  # over the 3D view (the keys go to the page)
    page.keyboard.press("p")  # assisted proposals on
    wait_for(lambda: len(session.proposals) == len(truth), 30, "the proposals")
    page.keyboard.press("Shift+N")  # previous landmark: from the nose round to the last
    wait_for(lambda: session.current == LANDMARK_NAMES[-1], 20, "the previous landmark")
    page.keyboard.press("n")  # and back
    wait_for(lambda: session.current == LANDMARK_NAMES[0], 20, "the next landmark")
    for k in range(len(LANDMARK_NAMES)):
        name = session.current
        page.keyboard.press("Enter" if name in session.proposals else "o")  # accept, or occluded
        wait_for(lambda: session.decided == k + 1 and session.current != name, 20, f"{name} to be decided")
        if k == 3:  # a slip, undone and redone; then the one placed last marked unsure
            page.keyboard.press("Control+z")
            wait_for(lambda: session.decided == k, 20, "the undo")
            page.keyboard.press("Control+y")
            wait_for(lambda: session.decided == k + 1, 20, "the redo")
            last = session.last_placed
            page.keyboard.press("u")
            wait_for(lambda: session.get(last).status == "unsure", 20, "unsure")
    path = standing.with_name("scan.landmarks.json")

    def all_saved() -> dict:  # the file is written in the server's time, after the session changes
        saved = _saved(path)
        placed = {n for n, lm in saved.items() if lm.position is not None}
        done = placed == set(truth) and sum(lm.status == "unsure" for lm in saved.values()) == 1
        return saved if len(saved) == 32 and done else {}

    saved = wait_for(all_saved, 30, "the pass to be saved")
    wait_for(lambda: session.current is None, 20, "the pass to end")  # the file is saved first
    assert {n for n, lm in saved.items() if lm.position is not None} == set(truth)
    assert all(lm.source == "proposed-accepted" for lm in saved.values() if lm.position is not None)
    assert sum(lm.status == "unsure" for lm in saved.values()) == 1
    # The panel follows the session in the server's own time: wait on it.
    wait_for(lambda: "All 32 landmarks are done" in view.gui.current.content, 30, "the done message")
    page.keyboard.press("PageDown")  # the next unfinished scan
    wait_for(lambda: view.session is not session and view.session.scan.path.parent.name == "walking_00", 30,
             "the next scan")  # fmt: skip
    page.keyboard.press("l")  # names off
    wait_for(lambda: not view.gui.names.value, 20, "the names to be hidden")


def test_an_accidental_drag_never_moves_a_point_and_a_shift_drag_slides_it_on_the_surface(browser, gui, pictures, tmp_path) -> None:
    data = _dataset(tmp_path / "synth", mesh="gt/mesh.ply")
    app, page, view, session = _open_app(gui, data, pictures)
    client = view.client
    view.gui.marker_size.value = 25.0  # a marker big enough to grab at this distance
    camera = _framed(view, client)
    truth = _truth("standing_00")
    u, v = camera.pixels(truth["withers"])[0]
    page.mouse.click(u, v)
    landmarks = session.landmarks_path
    placed = wait_for(lambda: _saved(landmarks).get("nose"), 30, "the click to be saved").position
    browser.dismiss_notifications(page)
    wait_for(lambda: _drawn_at(page, u, v), 60, "the marker to be drawn", every=0.2)
    steps = len(session._undo)
    page.keyboard.down("Shift")  # a shift-drag slides the point along the surface
    page.mouse.move(u, v)
    page.mouse.down()
    page.mouse.move(u + 12, v + 30, steps=8)
    page.mouse.up()
    page.keyboard.up("Shift")
    [moved] = wait_for(lambda: [lm.position for lm in [_saved(landmarks).get("nose")]
                                if lm is not None and not np.array_equal(lm.position, placed)], 30, "the shift-drag")  # fmt: skip
    _, distance = session.scan.closest_points(np.asarray(moved)[None])
    assert distance[0] < 1e-3 and len(session._undo) == steps + 1  # on the surface, one undoable step
    assert np.linalg.norm(np.asarray(client.camera.position) - camera.eye) < 1e-6  # the camera stayed
    u, v = camera.pixels(np.asarray(moved))[0]
    wait_for(lambda: _drawn_at(page, u, v), 60, "the moved marker to be drawn", every=0.2)
    page.mouse.move(u, v)  # a plain drag from the marker: the camera may turn, the point stays
    page.mouse.down()
    page.mouse.move(u + 80, v + 20, steps=8)
    page.mouse.up()
    page.keyboard.press("n")  # a later action, to wait on: the drag was handled before it
    wait_for(lambda: session.current == "eye_r", 20, "the next landmark")
    assert np.array_equal(_saved(landmarks)["nose"].position, moved) and len(session._undo) == steps + 1


def test_two_annotators_on_one_scan_keep_both_sets(browser, gui, pictures, tmp_path) -> None:
    from goatlab.ui.annotate import AnnotateApp

    data = _dataset(tmp_path / "synth", mesh="gt/mesh.ply")
    pages = []
    app = AnnotateApp(gui.server, data, "anna", None, DEFAULT_MODEL_PATH, pictures, own_sets=True)

    def tab():
        page, client = gui.open()
        pages.append(page)
        return page, client, wait_for(lambda: app.views.get(client.client_id), 20, "the app's view of the browser")

    page, _, anna = tab()  # the server's annotator, alone: straight into the first unfinished scan
    wait_for(lambda: anna.session, 60, "a scan to open")
    assert anna._question is None
    standing = anna.session.scan.path
    # A second tab while anna annotates: it asks who is annotating, and a new name is typed.
    page, _, ben = tab()
    dialog = page.get_by_role("dialog")
    dialog.get_by_text("anna is annotating in another tab").wait_for()
    assert ben.session is None and dialog.get_by_role("button", name="anna").count() == 0  # she is busy
    for name in ("anna", "ben"):  # her name, typed, is refused: two tabs never share one
        dialog.locator("input").fill(name)
        wait_for(lambda: ben._question.typed.value == name, 20, "the name typed to reach the app")
        dialog.get_by_role("button", name="Start as this name").click()
        if name == "anna":
            dialog.get_by_text("anna is annotating in another tab: choose your own name").wait_for()
    wait_for(lambda: ben.session, 60, "ben's scan to open")
    assert ben.annotator == "ben" and ben.session.scan.path == standing  # his own set of the same scan
    assert ben.session.landmarks_path != anna.session.landmarks_path
    truth = _truth("standing_00")
    for view, page, name in ((anna, pages[0], "withers"), (ben, pages[1], "sacrum")):
        page.bring_to_front()  # the tab clicked in is the one in front, as for a person
        browser.dismiss_notifications(page)  # nothing over the goat
        u, v = _framed(view, view.client).pixels(truth[name])[0]
        page.mouse.click(u, v)
        try:
            wait_for(lambda: _saved(view.session.landmarks_path).get("nose"), 30, "the click to be saved")
        except TimeoutError as e:
            raise TimeoutError(f"{e}; the panel says: {view.gui.messages.content!r}") from None
    sets = {p.name: _saved(p)["nose"].position for p in (standing.parent / "scan.annotators").glob("*.landmarks.json")}
    assert set(sets) == {"anna.landmarks.json", "ben.landmarks.json"}
    assert np.linalg.norm(sets["anna.landmarks.json"] - sets["ben.landmarks.json"]) > 0.1  # each their own
    anna._list_others()  # "Reload the other sets"
    assert "ben" in anna.gui.others.options
    anna.gui.others.value = "ben"
    anna.show_other()
    assert "In grey: the 1 points of ben" in anna.gui.messages.content
    # Ben's tab closed and opened again: his name is offered, and he is back on his scan, undo history too.
    pages.pop().close()
    wait_for(lambda: ben.client.client_id not in app.views, 30, "ben's tab to be closed")
    page, _, again = tab()
    page.get_by_role("dialog").get_by_role("button", name="ben").click()
    wait_for(lambda: again.session, 60, "ben's scan to open again")
    assert again.annotator == "ben" and again.session.scan.path == standing and again.session.can_undo
