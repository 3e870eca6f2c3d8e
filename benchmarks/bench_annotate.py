"""The annotate app in headless chromium (WebGL in software, ``tests/browser.py``): how long an
annotator waits.

On a copy of a shipped fused scan (215,000 triangles), at 1280x800: the time from loading the page
to the scan being drawn, then for ``--clicks`` clicks on the goat (at its true landmarks, each
placing the current landmark) the time from the click to the landmarks file saved, to the marker
sent by the server, to the end of the first frame the browser drew after the server's answer came
(the page's changes and animation frames logged in it), and to a screenshot round the
click showing the marker, with the messages and bytes each click sent. Prints
median and worst, in seconds. A mesh scan is
drawn decimated (``goatlab.annotate.display``); ``--full-resolution`` draws it whole, as before.

Run:
    .venv/bin/python benchmarks/bench_annotate.py [--clicks 8]
"""

from __future__ import annotations

import argparse
import io
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

from common import machine_line
from goatlab.io.landmarks import read_landmarks
from goatlab.model import DEFAULT_MODEL_PATH, LANDMARK_NAMES
from goatlab.ui.annotate import AnnotateApp
from goatlab.ui.annotate_scene import STATUS_COLORS
from goatlab.ui.common import start_server

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # the browser driver of the tests (not part of the package)
from browser import Browser, CameraView, SentLog, free_port, wait_for  # noqa: E402

FRAME = REPO / "sample_data" / "synth" / "goat_000" / "walking_00"
# In the page (page clock, ms): when the page's content changed (viser's client applies a batch of
# messages: the panel's rows and texts change with the marker) and when each animation frame began.
# (viser's websocket lives in a web worker, out of the page's reach.)
TIMELINE = """
window.__changes = []; window.__frames = [];
new MutationObserver(() => window.__changes.push(performance.now()))
  .observe(document, {subtree: true, childList: true, characterData: true, attributes: true});
const frame = (t) => { window.__frames.push(t); requestAnimationFrame(frame); };
requestAnimationFrame(frame);
"""


def _frame_drawn(page, clicked_ms: float) -> float:
    """Seconds from ``clicked_ms`` (page clock) to the end of the first frame drawn after the page
    first changed after it (the frame that draws the new marker: it ends as the next begins)."""
    changes, frames = page.evaluate("[window.__changes, window.__frames]")
    first = next(m for m in changes if m > clicked_ms)
    after = [f for f in frames if f >= first]
    return (after[1] - clicked_ms) / 1000.0


def _marker_drawn(page, u: float, v: float) -> bool:
    box = {"x": u - 10, "y": v - 10, "width": 20, "height": 20}
    pixels = np.asarray(Image.open(io.BytesIO(page.screenshot(clip=box))).convert("RGB")).astype(int)
    return bool((np.abs(pixels - STATUS_COLORS["placed"]).sum(axis=2) < 90).any())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clicks", type=int, default=8)
    ap.add_argument("--full-resolution", action="store_true", help="draw the scan whole (215,000 triangles)")
    args = ap.parse_args()
    print(machine_line())
    truth = read_landmarks(FRAME / "scan.landmarks.json").in_units("m").placed_positions()
    with tempfile.TemporaryDirectory() as work, Browser(1280, 800) as browser:
        frame = Path(work) / "synth" / "goat_000" / "walking_00"
        frame.mkdir(parents=True)
        shutil.copy(FRAME / "scan.ply", frame / "scan.ply")
        server = start_server(port=free_port())
        try:
            app = AnnotateApp(server, Path(work) / "synth", "bench", None, DEFAULT_MODEL_PATH, Path(work) / "cache",
                              full_resolution=args.full_resolution)  # fmt: skip
            start = time.monotonic()
            page, client = browser.open(server, init_script=TIMELINE)
            view = wait_for(lambda: app.views.get(client.client_id), 60, "the view")
            session = wait_for(lambda: view.session, 120, "the scan to open")
            opened = time.monotonic() - start
            wait_for(lambda: view.aimed, 120, "the framing")
            wait_for(lambda: float(browser.canvas_pixels(page).std()) > 8.0, 300, "the scan drawn", every=0.5)
            drawn = time.monotonic() - start
            browser.dismiss_notifications(page)
            shot_s = []
            for _ in range(3):
                t = time.monotonic()
                _marker_drawn(page, 100.0, 100.0)
                shot_s.append(time.monotonic() - t)
            camera = CameraView(client)
            saved_s, sent_s, drawn_s, frame_s, messages, sizes = [], [], [], [], [], []
            names = [n for n in LANDMARK_NAMES if n in truth][: args.clicks]
            for k, target in enumerate(names):
                u, v = camera.pixels(truth[target])[0]
                name = session.current
                sent = SentLog(client)
                clicked_ms = page.evaluate("performance.now()")
                t0 = last_miss = time.monotonic()
                page.mouse.click(u, v)
                wait_for(lambda: any(m[:2] == ("IcosphereMessage", f"/landmarks/{name}") for m in sent.log), 60, "sent",
                         every=0.005)  # fmt: skip
                sent_s.append(time.monotonic() - t0)
                path = session.landmarks_path
                wait_for(lambda: path.exists() and name in read_landmarks(path), 60, "saved", every=0.005)
                saved_s.append(time.monotonic() - t0)
                while True:  # polled: drawn after the start of the last poll that did not see it
                    before = time.monotonic()
                    if _marker_drawn(page, u, v):
                        drawn_s.append((last_miss - t0, time.monotonic() - t0))
                        break
                    last_miss = before
                    if before - t0 > 120:
                        raise TimeoutError(f"the marker of {name} was not drawn in 120 s")
                wait_for(lambda: view.highlighted == session.current, 30, "the panel")
                frame_s.append(_frame_drawn(page, clicked_ms))
                messages.append(len(sent.log))
                sizes.append(sum(size for *_, size in sent.log))
            page.close()
        finally:
            server.stop()

    def line(label: str, values: list[float]) -> str:
        return f"  {label:<28} median {statistics.median(values):6.2f} s   worst {max(values):6.2f} s"

    print(f"scan {FRAME / 'scan.ply'}: opened {opened:.1f} s, drawn {drawn:.1f} s after the page was loaded")
    print(f"{len(names)} clicks, from the click to:")
    print(line("the marker sent", sent_s))
    print(line("the landmarks file saved", saved_s))
    print(line("the frame with the marker drawn", frame_s))
    print(line("a screenshot showing it", [b for _, b in drawn_s]))
    print(f"  (a screenshot of a page that did not change takes {statistics.median(shot_s):.2f} s; of one that "
          "did, a new frame and its read-back)")
    print(f"  messages per click: median {statistics.median(messages):.0f}, about "
          f"{statistics.median(sizes) / 1000:.0f} kB (the next landmark's reference picture most of it)")


if __name__ == "__main__":
    main()
