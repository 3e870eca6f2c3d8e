"""Screenshots of the browser apps for the docs: ``docs/img/ui_annotate*.png`` and ``docs/img/ui_rig.png``.

Runs each app on 127.0.0.1 on sample data copied to a temporary folder (nothing in the repository is
changed but the pictures) and photographs it in headless chromium (``tests/browser.py``):
the annotate app as it opens, half way through a scan (its first landmarks taken from the sample's
ground truth, one marked unsure) with the model's proposals for the others, its landmark table, its
View tab with the hotkeys, another annotator's set in grey, a second tab asking who is annotating;
the rig app with the right elbow selected, bent, and its weights as a heat map (the gizmo's arrows
move it, its rings bend it).

    .venv/bin/python scripts/screenshots.py [--out docs/img]
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from goatlab.annotate.dataset import landmarks_path_for
from goatlab.annotate.resume import write_resume
from goatlab.io.landmarks import LandmarkSet, read_landmarks, write_landmarks
from goatlab.model import DEFAULT_MODEL_PATH, LANDMARK_NAMES, load_model
from goatlab.ui.annotate import VIEWS, AnnotateApp
from goatlab.ui.common import start_server
from goatlab.ui.rig import RigApp

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # the browser driver of the tests (not part of the package)
from browser import Browser, free_port, wait_for

FRAME = REPO / "sample_data" / "synth" / "goat_000" / "standing_00"
ANNOTATED = 20  # landmarks already placed in the annotate picture


def annotate_pictures(browser: Browser, work: Path, out: Path) -> list[Path]:
    """The annotate app as it opens, half way through a scan, with the model's proposals for the rest;
    then its Landmarks table, its View tab with the hotkeys (from the front), another annotator's
    set in grey, and a second tab asking who is annotating."""
    frame = work / "synth" / "goat_000" / "standing_00"
    frame.mkdir(parents=True)
    shutil.copy(FRAME / "scan.ply", frame / "scan.ply")
    truth = read_landmarks(FRAME / "scan.landmarks.json")
    kept = [lm for lm in truth if lm.name in LANDMARK_NAMES[:ANNOTATED]]
    kept = [lm if lm.name != "withers" else dataclasses.replace(lm, status="unsure") for lm in kept]
    write_landmarks(frame / "scan.landmarks.json", LandmarkSet(kept, "m", "scan.ply"))
    # A second annotator's set, a centimetre or so off the first's, to review in grey.
    rng = np.random.default_rng(0)
    other = [dataclasses.replace(lm, position=lm.position + rng.normal(0, 0.006, 3)) for lm in kept if lm.position is not None]
    write_landmarks(landmarks_path_for(frame / "scan.ply", "ben"), LandmarkSet(other, "m", "scan.ply", annotator="ben"))
    server = start_server(port=free_port())
    paths = []
    try:
        app = AnnotateApp(server, work / "synth", "anna", None, DEFAULT_MODEL_PATH)
        page, client = browser.open(server)
        view = wait_for(lambda: app.views.get(client.client_id), 20, "the app's view")
        wait_for(lambda: view.session, 60, "the scan to open")
        wait_for(lambda: view.aimed, 60, "the framing")
        view.show_proposals(True)  # the goat model's fit proposes the other twelve
        wait_for(lambda: view.gui.picture.image.shape[0] > 8, 60, "the reference picture")
        browser.settle(page, 6.0)
        paths.append(_shot(page, out / "ui_annotate.png"))
        page.get_by_role("tab", name="Landmarks").click()
        browser.settle(page, 2.0)
        paths.append(_shot(page, out / "ui_annotate_landmarks.png"))
        page.get_by_role("tab", name="View").click()
        view.frame(VIEWS["Front"])
        browser.settle(page, 4.0)
        paths.append(_shot(page, out / "ui_annotate_view.png"))
        view.show_proposals(False)
        view.frame(VIEWS["Left"])
        view.gui.others.value = "ben"
        view.show_other()
        browser.settle(page, 4.0)
        paths.append(_shot(page, out / "ui_annotate_review.png"))
        # A second tab, after ben has worked on the dataset too: it asks who is annotating.
        write_resume(work / "synth", "ben", frame / "scan.ply")
        second, _ = browser.open(server)
        second.get_by_role("dialog").get_by_role("button", name="ben").wait_for()
        browser.settle(second, 2.0)
        paths.append(_shot(second, out / "ui_annotate_who.png"))
        second.close()
        page.close()
    finally:
        server.stop()
    return paths


def _shot(page, path: Path) -> Path:
    page.screenshot(path=str(path))
    return path


def rig_picture(browser: Browser, out: Path) -> Path:
    server = start_server(port=free_port())
    try:
        app = RigApp(server, load_model(DEFAULT_MODEL_PATH), DEFAULT_MODEL_PATH, selected="elbow_r")
        page, _ = browser.open(server)
        pose = np.zeros_like(app.pose)
        pose[app.selected, 1] = np.radians(45)
        app.set_pose(pose)
        browser.settle(page, 6.0)
        page.screenshot(path=str(out))
        page.close()
    finally:
        server.stop()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "img"), help="folder for the PNGs")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with Browser(width=1440, height=860) as browser, tempfile.TemporaryDirectory() as work:
        for path in annotate_pictures(browser, Path(work), out):
            print(path)
        print(rig_picture(browser, out / "ui_rig.png"))


if __name__ == "__main__":
    main()
