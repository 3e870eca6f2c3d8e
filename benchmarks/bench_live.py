"""Live tracking on CPU: time per tracked frame (segmentation, fit, measurements), fps, cold restarts,
frames the live app drops at the sensor's rate, and accuracy against cold fits and the truth.

Walks:

- the shipped 12-frame sample walk (``sample_data/sequence``; truth: its measurements);
- the single-view benchmark's 30-frame walks (``bench_rgbd.py``'s in-family row for walking: does of
  herd seed 10, a side and an oblique camera each; truth: the posed surface and the measurements),
  and again every ``--pace``-th frame with the frames' times, as the live app fits them;
- a held-out goat nobody here made walking by her own animation ("Goat+motions" by Pablo444,
  CC-BY 4.0; truth: her surface without the horns), every frame and every ``--pace``-th.

Each walk is fitted as ``goatlab fit-rgbd`` does (:func:`goatlab.fit.sequence.fit_frames`: the first
frame cold, the others tracked, a lost track recovered from the last good pose, cold only when that
fails). Per walk it prints the tracked frames' median seconds split into segmentation (finding the
goat near the last fit), fit (the tracking stage; the recovery's stages on recovered frames) and
measurements (the metrics and, when the shape changed, the measures), wall and CPU (this thread's:
what a quiet machine's wall would be, one core for the fit); fps from the wall and CPU totals; cold
restarts (cold fits after the first) and recoveries per 100 frames; accuracy of tracked frames and of
cold fits of the same frames (every ``--cold-every``-th frame): the chamfer (observed, and against the
true surface for synthetic walks) and the measurement MAE against the truth.

Then the live app (``goatlab ui live``'s :class:`LiveApp`, headless: its server, no browser) plays
what ``goatlab ui live`` plays with no argument, the shipped 2-second walk
(``sample_data/walk``, looped, the seam re-placed by the tracker), and ``synthetic`` (rendered
first), each for ``--app-seconds`` at ``--fps`` (30) as a sensor streams them, and prints how many
frames it fitted (tracked, recovered, cold; the seams' recoveries) and dropped, and its rate beside
the tracker's alone on the same walk (every frame in turn, nothing else running). With ``--browser``
a headless Chromium page watches the app meanwhile (its WebGL drawing in software, on the same cores).

With ``--rig``, a two-camera synthetic walk (``--rig-frames`` captures of one doe walking under a side +
overhead rig, :func:`goatlab.synth.rig_views.rig_cases`, written as one ``.mkv`` per camera and
``rig.json``, the overhead camera dropping every tenth capture) is fitted by the tracker alone (every
capture in turn, read from the recordings) and played by the live app as ``goatlab ui live side.mkv
overhead.mkv --rig rig.json`` plays it (looped, at ``--fps``), its fits/s beside the tracker's.

Last, the cold one-frame command's wall time (``bench_cold.py``'s first section, ``--cold-repeats``
fresh processes).

Run:
    .venv/bin/python benchmarks/bench_live.py [--walks 4] [--cold-every 10] [--no-app] [--cold-repeats 3]
    .venv/bin/python benchmarks/bench_live.py --rig --rig-only   # the two-camera rows alone
    .venv/bin/python benchmarks/bench_live.py --walks 0 --pablo-frames 0 --cold-repeats 0 --browser  # the app watched
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import itertools
import json
import socket
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
import trimesh

from goatlab.capture.frames import RGBDFrame
from goatlab.capture.pacing import SENSOR_FPS
from goatlab.capture.sources import open_source
from goatlab.eval import metrics as M
from goatlab.fit.observation import observe
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.sequence import fit_frames
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model import GoatModel
from goatlab.synth.herd import sample_herd
from goatlab.synth.single_view import single_view_cases

sys.path.insert(0, str(Path(__file__).parent))
from bench_cold import FRAME, cold_command  # noqa: E402
from common import machine_line  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "sequence"
WALK = Path(__file__).resolve().parents[1] / "sample_data" / "walk"


@dataclasses.dataclass
class Truth:
    measurements: dict[str, float]
    mesh: trimesh.Trimesh | None = None  # the posed surface, camera frame (synthetic walks)


@dataclasses.dataclass
class WalkResult:
    frames: int = 0
    starts: list[str] = dataclasses.field(default_factory=list)
    split: dict[str, list[float]] = dataclasses.field(default_factory=lambda: {k: [] for k in SPLIT})
    wall: list[float] = dataclasses.field(default_factory=list)
    cpu: list[float] = dataclasses.field(default_factory=list)
    tracked: list[tuple[float, float, float]] = dataclasses.field(default_factory=list)  # chamfer, true chamfer, MAE
    cold: list[tuple[float, float, float]] = dataclasses.field(default_factory=list)  # cold fits of the same frames
    cold_refused: list[str] = dataclasses.field(default_factory=list)  # those frames a cold fit refused, and why


SPLIT = ("segmentation", "fit", "measurements")


def accuracy(fit, truth: Truth) -> tuple[float, float, float]:
    """(observed chamfer, chamfer against the true surface (NaN without one), measurement MAE), mm."""
    true = float("nan")
    if truth.mesh is not None:
        mesh = trimesh.Trimesh(fit.posed_vertices, fit.faces, process=False)
        true = 0.5 * (M.scan_to_mesh(truth.mesh, mesh) + M.mesh_to_scan(mesh, truth.mesh))
    known = [(v, truth.measurements[k]) for k, v in fit.measurements.as_dict().items() if k in truth.measurements]
    mae = float(np.mean([abs(v - t) for v, t in known])) if known else float("nan")
    return fit.metrics["chamfer"], true, mae


def run_walk(fitter: FrameFitter, frames: Sequence[tuple[str, RGBDFrame, Truth]], cold_every: int,
             pace: int = 1) -> WalkResult:  # fmt: skip
    """Fit a walk's frames as fit-rgbd does; ``pace`` P > 1: every P-th frame only, each with its
    capture time at 30 frames a second, as the live app fits them (the tracker predicting the goat
    across the frames left out)."""
    frames = frames[::pace]
    res = WalkResult(frames=len(frames))
    timed = pace > 1
    outcomes = fit_frames(((n, f, True, i * pace / SENSOR_FPS if timed else None) for i, (n, f, _) in enumerate(frames)),
                          fitter)  # fmt: skip
    for i, (name, frame, truth) in enumerate(frames):
        t, c = time.perf_counter(), time.thread_time()
        o = next(outcomes)
        wall, cpu = time.perf_counter() - t, time.thread_time() - c
        # (getattr: the same figures from a goatlab before recoveries, whose outcomes say warm or not)
        start = getattr(o, "start", "tracked" if o.warm else "cold")
        res.starts.append(start if o.fit is not None else "refused")
        if o.fit is None or start == "cold":
            continue
        tm = o.fit.timings_s
        res.split["segmentation"].append(getattr(o, "observe_s", float("nan")))
        res.split["fit"].append(sum(v for k, v in tm.items() if k not in ("measure", "metrics", "total")))
        res.split["measurements"].append(tm["metrics"])
        res.wall.append(wall)
        res.cpu.append(cpu)
        res.tracked.append(accuracy(o.fit, truth))
        if cold_every and i % cold_every == 0:
            try:
                res.cold.append(accuracy(fitter.fit(observe(frame)), truth))
            except GoatlabInputError as e:  # the whole frame's segmentation refused it: a result here
                res.cold_refused.append(f"{name}: {e}")
    return res


def report(label: str, results: Sequence[WalkResult]) -> None:
    n = sum(r.frames for r in results)
    starts = [s for r in results for s in r.starts]
    cold = starts.count("cold") - len(results)  # after each walk's first frame
    med = statistics.median
    wall = [x for r in results for x in r.wall]
    cpu = [x for r in results for x in r.cpu]
    print(f"{label}: {len(results)} walk(s), {n} frames: {starts.count('tracked')} tracked, "
          f"{starts.count('recovered')} recovered, {starts.count('cold')} cold, {starts.count('refused')} refused")  # fmt: skip
    if not wall:
        return
    split = {k: med([x for r in results for x in r.split[k]]) for k in SPLIT}
    print("  per tracked frame (median, wall s): " + ", ".join(f"{k} {v:.3f}" for k, v in split.items())
          + f"; total wall {med(wall):.3f}, CPU {med(cpu):.3f}")  # fmt: skip
    print(f"  fps: {1 / med(wall):.1f} (wall), {1 / med(cpu):.1f} (CPU, a quiet core); "
          f"mean over the tracked frames {len(wall) / sum(wall):.1f} wall")  # fmt: skip
    print(f"  cold restarts per 100 frames: {100 * cold / n:.1f}; recoveries per 100 frames: "
          f"{100 * starts.count('recovered') / n:.1f}")  # fmt: skip
    for refusal in (x for r in results for x in r.cold_refused):
        print(f"  a cold fit of the same frame refused: {refusal}")
    for what, rows in (("tracked", [x for r in results for x in r.tracked]), ("cold, same frames", [x for r in results for x in r.cold])):
        if rows:
            a = np.array(rows)
            true = f", true {np.nanmean(a[:, 1]):.2f}" if np.isfinite(a[:, 1]).any() else ""
            mae = f"; measurement MAE {np.nanmean(a[:, 2]):.1f} mm" if np.isfinite(a[:, 2]).any() else ""
            print(f"  {what} ({len(rows)}): chamfer observed {a[:, 0].mean():.2f}{true} mm{mae}")


def sample_walk() -> list[tuple[str, RGBDFrame, Truth]]:
    rows = []
    with open_source(str(SAMPLE)) as source:
        for named in source:
            doc = json.loads((SAMPLE / named.name / "gt" / "measurements.json").read_text())
            rows.append((named.name, named.frame, Truth({k: doc[k] for k in MEASUREMENT_KEYS})))
    return rows


def pablo_walk(frames: int, seed: int) -> list[tuple[str, RGBDFrame, Truth]] | None:
    """A goat nobody here made ("Goat+motions" by Pablo444, CC-BY 4.0,
    :mod:`goatlab.synth.gltf_goat`) walking by her own walk animation, ``frames`` frames at 30 a
    second past a side camera drawn from ``seed``, through the project's sensor model; truth: her
    surface without the horns (no measurements: the file has none). None without the third-party data."""
    from goatlab.synth.gltf_goat import GLTF_GOAT_DATA, gltf_goat_cases, load_gltf_goat

    if not GLTF_GOAT_DATA.is_dir():
        return None
    goat = load_gltf_goat()
    duration = goat.duration("walk")
    shares = [(i / SENSOR_FPS) % duration / duration for i in range(frames)]
    cases = gltf_goat_cases(goat, seed, ("side",), {"walk": shares})
    return [(f"{i:03d}", c.view.frame, Truth({}, c.gt_mesh_no_horns)) for i, c in enumerate(cases)]


def synthetic_walks(model: GoatModel, count: int, frames: int, seed: int) -> list[list[tuple[str, RGBDFrame, Truth]]]:
    """The in-family row's walking sequences of ``bench_rgbd.py --seed SEED``: two does... each from
    a side and an oblique camera."""
    rng = np.random.default_rng(seed)
    goats = sample_herd(max(1, (count + 1) // 2), rng, model.data)
    cases = single_view_cases(model.data, goats, ["walking"], frames, rng, ["side", "oblique"])
    walks = []
    for _, group in itertools.groupby(cases, key=lambda c: (c.goat_id, c.view)):
        walks.append([(f"{i:03d}", c.frame, Truth(c.gt_measurements.as_dict(), c.gt_mesh))
                      for i, c in enumerate(group)])  # fmt: skip
        if len(walks) == count:
            break
    return walks


def live_app(fitter: FrameFitter, label: str, opener, fps: float, seconds: float, browser=None) -> None:
    """Play the source ``opener()`` opens through the live app at ``fps`` for ``seconds`` (looped, as
    ``goatlab ui live`` plays it; ``browser``: with a page of this headless Chromium watching, its
    WebGL drawing in software on the same cores) and print what it fitted and dropped."""
    from goatlab.ui.common import start_server
    from goatlab.ui.live import LiveApp

    with socket.socket() as s:  # a free port on this machine
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = start_server(port=port)
    app = LiveApp(server, opener, fitter, playing=False, sensor_fps=fps)
    page = None
    try:
        while app.sensor is None:  # a rendered source renders first
            time.sleep(0.05)  # a benchmark polling the app's state, not a test
        if browser is not None:
            page, _ = browser.open(server)
            label += ", a headless Chromium page watching"
        app.set_playing(True)
        t = time.perf_counter()
        first = None  # when the first (cold) fit was shown
        while time.perf_counter() - t < seconds:
            if first is None and app.outcomes:
                first = (time.perf_counter(), app.outcomes, app.sensor.dropped, app.starts["tracked"])
            time.sleep(0.05)
        end, sensor, starts = time.perf_counter(), app.sensor, app.starts
        print(f"  live app, {label} at {fps:.0f} frames/s: {sensor.received} frames arrived in {end - t:.1f} s, "
              f"{app.outcomes} fitted ({starts['tracked']} tracked, {starts['recovered']} recovered, "
              f"{starts['cold']} cold, {starts['refused']} refused), {sensor.dropped} dropped; {app.passes} passes, "
              f"at the seams {dict(app.seams)}; {app.refiner.refinements} one-shape refinements"
              f"{', settled' if app.refiner.settled else ''}")  # fmt: skip
        if first is not None and end > first[0]:
            n, dropped, tracked = app.outcomes - first[1], sensor.dropped - first[2], starts["tracked"] - first[3]
            print(f"    after the first (cold) fit: {n / (end - first[0]):.1f} fits/s, {100 * tracked / max(n, 1):.0f} % "
                  f"tracked, {dropped} of {n + dropped} frames dropped ({100 * dropped / max(n + dropped, 1):.0f} %)")  # fmt: skip
    finally:
        if page is not None:
            page.close()
        app.close()
        server.stop()


@contextlib.contextmanager
def watching(browser: bool):
    """The tests' headless Chromium driver (``tests/browser.py``) when ``browser``, else None."""
    if not browser:
        yield None
        return
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' driver, not the package's
    from browser import Browser, chromium_missing

    missing = chromium_missing()
    if missing is not None:
        raise SystemExit(f"bench_live.py --browser: no headless browser: {missing}")
    with Browser(1280, 800) as b:
        yield b


def rig_walk(model: GoatModel, frames: int, folder: Path) -> tuple[list[str], Path, list[Truth]]:
    """A doe walking under a side + overhead rig: one recording per camera (the overhead camera dropping
    every tenth capture) and rig.json in ``folder``; returns the recordings, the rig and each capture's truth."""
    from goatlab.synth.rig_views import rig_cases, write_rig_recordings

    rng = np.random.default_rng(3)
    cases = list(rig_cases(model.data, sample_herd(1, rng, model.data), ["walking"], frames, rng, "side+overhead"))
    top = [n for n in cases[0].frame.cameras if n != next(iter(cases[0].frame.cameras))][0]
    paths = write_rig_recordings(folder, cases, drop={top: set(range(5, frames, 10))})
    return [str(p) for p in paths], folder / "rig.json", [Truth(c.gt_measurements.as_dict(), c.gt_mesh) for c in cases]


def rig_rows(model: GoatModel, fitter: FrameFitter, frames: int, fps: float, seconds: float) -> None:
    """The two-camera rows: the tracker alone on the rig's recordings, then the live app playing them."""
    import tempfile

    from goatlab.capture.rig_sources import open_rig_source
    from goatlab.ui.live_source import rig_opener

    with tempfile.TemporaryDirectory() as tmp:
        paths, rig, truths = rig_walk(model, frames, Path(tmp))
        with open_rig_source(paths, rig) as source:
            walk = [(n.name, n.frame, t) for n, t in zip(source, truths)]
        missing = sum(len(f.missing) > 0 for _, f, _ in walk)
        report(f"two-camera walk (side + overhead, {frames} captures, {missing} without the overhead camera), "
               "tracker alone", [run_walk(fitter, walk, 0)])  # fmt: skip
        live_app(fitter, "the two-camera walk's recordings with --rig, looped", rig_opener(paths, rig), fps, seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--walks", type=int, default=4, help="synthetic 30-frame walks (two per doe: side, oblique)")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--pace", type=int, default=3, help="the live pace's rows fit every P-th frame, timed")
    ap.add_argument("--pablo-frames", type=int, default=60, help="frames of the held-out goat's walk (0: none)")
    ap.add_argument("--seed", type=int, default=10)
    ap.add_argument("--cold-every", type=int, default=10, help="fit every N-th tracked frame cold too (0: none)")
    ap.add_argument("--fps", type=float, default=30.0, help="the sensor rate the live app is fed at")
    ap.add_argument("--app-seconds", type=float, default=20.0, help="seconds of sensor stream the live app is fed")
    ap.add_argument("--walk", type=Path, default=WALK, help="the walk the live app plays (default: the shipped one)")
    ap.add_argument("--no-app", action="store_true", help="leave out the live app's dropped frames")
    ap.add_argument("--cold-repeats", type=int, default=3, help="runs of the cold one-frame command (0: none)")
    ap.add_argument("--rig", action="store_true", help="also the two-camera rows (a side + overhead rig's recordings)")
    ap.add_argument("--rig-frames", type=int, default=30, help="captures of the two-camera walk")
    ap.add_argument("--rig-only", action="store_true", help="only the two-camera rows")
    ap.add_argument("--browser", action="store_true",
                    help="the live app's rows with a headless Chromium page watching (needs Debian's chromium)")
    args = ap.parse_args()
    torch.set_num_threads(1)  # as the live app: one fit at a time, the other core draws and serves
    print(machine_line())
    model = GoatModel.load()
    fitter = FrameFitter(model)
    if args.rig or args.rig_only:
        rig_rows(model, fitter, args.rig_frames, args.fps, args.app_seconds)
        if args.rig_only:
            return
    sample = sample_walk()
    report("sample walk (sample_data/sequence)", [run_walk(fitter, sample, max(1, args.cold_every // 3) if args.cold_every else 0)])
    walks = synthetic_walks(model, args.walks, args.frames, args.seed)
    report(f"synthetic walks ({args.walks} x {args.frames} frames, herd seed {args.seed})",
           [run_walk(fitter, w, args.cold_every) for w in walks])  # fmt: skip
    if args.walks:
        report(f"synthetic walks, 1 frame in {args.pace} (the live app's pace, the frames timed)",
               [run_walk(fitter, w, 0, args.pace) for w in walks])  # fmt: skip
    pablo = pablo_walk(args.pablo_frames, args.seed) if args.pablo_frames else None
    if pablo is not None:
        label = f"held-out goat walking ({len(pablo)} frames, Goat+motions by Pablo444, CC-BY 4.0, side camera)"
        report(label, [run_walk(fitter, pablo, args.cold_every)])
        report(f"{label}, 1 frame in {args.pace}", [run_walk(fitter, pablo, 0, args.pace)])
    if not args.no_app:
        from goatlab.synth.single_view import SyntheticWalk

        where = args.walk
        with open_source(str(where)) as source:
            walk = [(n.name, n.frame, Truth({k: json.loads((where / n.name / "gt" / "measurements.json").read_text())[k]
                                             for k in MEASUREMENT_KEYS})) for n in source]  # fmt: skip
        report(f"the walk {where}, tracker alone", [run_walk(fitter, walk, 0)])
        with watching(args.browser) as browser:
            live_app(fitter, f"the walk {where}, looped", lambda: open_source(str(where)), args.fps, args.app_seconds,
                     browser)  # fmt: skip
            synthetic = SyntheticWalk(model.data, frames=30, seed=0)
            live_app(fitter, "synthetic (30 frames, seed 0), looped", lambda: synthetic, args.fps, args.app_seconds,
                     browser)  # fmt: skip
    if args.cold_repeats:
        cold_command(FRAME, args.cold_repeats)  # bench_cold.py has its split and the placement's agreement


if __name__ == "__main__":
    main()
