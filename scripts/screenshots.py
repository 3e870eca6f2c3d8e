"""Screenshots of the browser apps for the docs: ``docs/img/ui_*.png``.

Runs each app on 127.0.0.1 on sample data copied to a temporary folder (nothing in the repository is
changed but the pictures) and photographs it in headless chromium (``tests/browser.py``):

- annotate: as it opens, half way through a scan (its first landmarks taken from the sample's ground
  truth, one marked unsure) with the model's proposals for the others, its landmark table, its View
  tab with the hotkeys, another annotator's set in grey, a second tab asking who is annotating;
- rig: the right elbow selected, bent, and its weights as a heat map (the gizmo's arrows move it,
  its rings bend it);
- live: its default source, the sample walk of ``sample_data/walk``, paused once four frames
  have fitted well and the one shape is in: the point cloud, the fitted goat, the six measurements
  in 3D and the panel with the running medians, the export and why "Save to herd" is off;
- studio: the sample dataset (without its RGBD views), its first scan registered with the full
  stages and accepted, the fit's error heat map and its colour bar.

    .venv/bin/python scripts/screenshots.py [--out docs/img] [annotate rig live studio]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from goatlab.annotate.dataset import landmarks_path_for
from goatlab.annotate.resume import write_resume
from goatlab.fit.rgbd import FrameFitter
from goatlab.io.landmarks import LandmarkSet, read_landmarks, write_landmarks
from goatlab.model import DEFAULT_MODEL_PATH, LANDMARK_NAMES, GoatModel, load_model
from goatlab.threads import torch_threads
from goatlab.ui.annotate import AnnotateApp
from goatlab.ui.annotate_camera import VIEWS
from goatlab.ui.live import LiveApp
from goatlab.ui.live_source import source_opener
from goatlab.ui.rig import RigApp
from goatlab.ui.studio import StudioApp

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # the browser driver of the tests (not part of the package)
from browser import Browser, Served, wait_for  # noqa: E402

SAMPLE = REPO / "sample_data" / "synth"
FRAME = SAMPLE / "goat_000" / "standing_00"
ANNOTATED = 20  # landmarks already placed in the annotate picture
GOOD_FRAMES = 4  # fitted well before the live picture is taken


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
    paths = []
    with contextlib.closing(Served(browser)) as served:
        app = AnnotateApp(served.server, work / "synth", "anna", None, DEFAULT_MODEL_PATH)
        page, client = served.open()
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
        second, _ = served.open()
        second.get_by_role("dialog").get_by_role("button", name="ben").wait_for()
        browser.settle(second, 2.0)
        paths.append(_shot(second, out / "ui_annotate_who.png"))
    return paths


def rig_pictures(browser: Browser, work: Path, out: Path) -> list[Path]:
    """The rig app with the right elbow selected and bent, its weights as a heat map."""
    with contextlib.closing(Served(browser)) as served:
        app = RigApp(served.server, load_model(DEFAULT_MODEL_PATH), DEFAULT_MODEL_PATH, selected="elbow_r")
        page, _ = served.open()
        pose = np.zeros_like(app.pose)
        pose[app.selected, 1] = np.radians(45)
        app.set_pose(pose)
        browser.settle(page, 6.0)
        return [_shot(page, out / "ui_rig.png")]


def live_pictures(browser: Browser, work: Path, out: Path) -> list[Path]:
    """The live view paused once four frames of its default source, the sample walk, have fitted well."""
    goat = GoatModel.load(DEFAULT_MODEL_PATH)
    with contextlib.closing(Served(browser)) as served:
        # Every frame fitted in turn: the same picture on any machine, with a few good fits and the
        # one shape in its table.
        app = LiveApp(served.server, source_opener(None, goat.data, 12, 0), FrameFitter(goat), drop_frames=False)
        served.defer(app.close)
        page, _ = served.open()
        wait_for(lambda: len(app.fits) >= GOOD_FRAMES and app.refiner.shape is not None, 600,
                 f"{GOOD_FRAMES} good fits and the one shape", every=1.0)  # fmt: skip
        app.set_playing(False)
        wait_for(lambda: "fitted" in app.gui.messages.content, 120, "the frame in progress", every=0.5)
        browser.settle(page, 5.0)
        return [_shot(page, out / "ui_live.png")]


def studio_pictures(browser: Browser, work: Path, out: Path) -> list[Path]:
    """The studio with the sample dataset's first scan registered with the full stages and accepted."""
    data = work / "synth"
    shutil.copytree(SAMPLE, data, ignore=shutil.ignore_patterns("views"))
    with contextlib.closing(Served(browser)) as served:
        app = StudioApp(served.server, data, DEFAULT_MODEL_PATH, work / "fits")
        page, _ = served.open()
        app.register().join()
        if app.fitted is None:
            raise RuntimeError(f"the registration failed: {app.gui.messages.content}")
        app.accept()
        browser.settle(page, 6.0)
        return [_shot(page, out / "ui_studio.png")]


def _shot(page, path: Path) -> Path:
    page.screenshot(path=str(path))
    return path


# app -> (what photographs it, the browser's viewport (width, height), the torch threads it runs with:
# the fitting apps one, as they do; None the process's own, with which the annotate pictures were
# taken: the drawn copy of the scan is decimated by Open3D, whose OpenMP threads torch's setting changes).
PICTURES: dict[str, tuple[Callable[[Browser, Path, Path], list[Path]], tuple[int, int], int | None]] = {
    "annotate": (annotate_pictures, (1440, 860), None),
    "rig": (rig_pictures, (1440, 860), None),
    "live": (live_pictures, (1440, 1400), 1),
    "studio": (studio_pictures, (1440, 1000), 1),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "img"), help="folder for the PNGs")
    ap.add_argument("apps", nargs="*", metavar="APP", help=f"the apps to photograph: {', '.join(PICTURES)} (default: all)")
    args = ap.parse_args()
    unknown = [name for name in args.apps if name not in PICTURES]
    if unknown:
        ap.error(f"unknown app {unknown[0]!r} (apps: {', '.join(PICTURES)})")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with Browser() as browser:
        for name in args.apps or PICTURES:
            photograph, (width, height), threads = PICTURES[name]
            browser.viewport = {"width": width, "height": height}
            with tempfile.TemporaryDirectory() as work, (
                contextlib.nullcontext() if threads is None else torch_threads(threads)
            ):  # fmt: skip
                for path in photograph(browser, Path(work), out):
                    print(path)


if __name__ == "__main__":
    main()
