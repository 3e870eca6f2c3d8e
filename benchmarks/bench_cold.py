"""The cold one-frame command: its wall time (process start included), where the time goes, and the
fast placement against the eight-heading search.

Prints three sections:

- ``cold command``: ``goatlab fit-rgbd FRAME --out DIR`` run ``--repeats`` times as a fresh process
  (``python -m goatlab.cli``), wall and CPU seconds (min, median), and the load average of the
  machine before the runs (others' work on a shared machine lengthens the wall time);
- ``split``: one fresh process doing what the command does, step by step with a timer each:
  imports, model, reading, segmentation (the goat and the floor), the placing / pose / shape stages,
  metrics and std, writing the fit folder;
- ``agreement``: cold fits of the benchmark's frames by the fast placement (the default) and by the
  eight-heading search (``FrameFitter(search_headings=True)``): per frame the heading each kept
  (degrees, in the ground plane; the truth's for synthetic frames), the placing seconds, the chamfer
  against the observed points and against the true surface, and the largest measure difference (mm);
  every frame where they disagree (heading over 20 degrees apart, or a measure over 10 mm) is listed.
  Frames: the shipped walk (``sample_data/sequence``), in-family does (bench_rgbd's in-family row:
  every category, side and oblique), one doe per breed (bench_rgbd's breeds row), the placements
  of bench_placement (PLACEMENTS), and the foreign cow (bench_rgbd's foreign row).

Run:
    .venv/bin/python benchmarks/bench_cold.py [--repeats 3] [--goats 2] [--sections cold split agreement]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_line

ROOT = Path(__file__).resolve().parent.parent
FRAME = ROOT / "sample_data" / "sequence" / "frame_000"
DISAGREE_DEG = 20.0
DISAGREE_MM = 10.0

# The split: a fresh process doing what `goatlab fit-rgbd FRAME --out DIR` does, a timer per step.
SPLIT_SCRIPT = """
import json, sys, time
t0 = time.perf_counter()
from goatlab.cli import build_parser
build_parser()
import torch
from goatlab.capture.frames import read_frame
from goatlab.fit.fit_dir import FitSource
from goatlab.fit.observation import observe
from goatlab.fit.rgbd import FrameFitter
from goatlab.model import GoatModel
t = {"imports": time.perf_counter() - t0}
torch.set_num_threads(1)
s = time.perf_counter(); fitter = FrameFitter(GoatModel.load()); t["model"] = time.perf_counter() - s
s = time.perf_counter(); frame = read_frame(sys.argv[1]); t["reading"] = time.perf_counter() - s
s = time.perf_counter(); obs = observe(frame); t["segmentation"] = time.perf_counter() - s
fit = fitter.fit(obs)
t.update({k: v for k, v in fit.timings_s.items() if k != "total"})
s = time.perf_counter(); fit.write(sys.argv[2], FitSource(sys.argv[1], None, "frame")); t["writing"] = time.perf_counter() - s
t["total"] = time.perf_counter() - t0
t["heading"] = fit.heading["method"]
print(json.dumps(t))
"""


def env() -> dict[str, str]:
    """The environment for child processes: this checkout first on the path."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}


def cold_command(frame: Path, repeats: int) -> None:
    """Wall and CPU seconds of the command as a fresh process, ``repeats`` times."""
    print(f"cold command: goatlab fit-rgbd {frame.relative_to(ROOT)} --out DIR (a fresh process each run; "
          f"load average before: {os.getloadavg()[0]:.1f})")  # fmt: skip
    walls, cpus = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "goatlab.cli", "fit-rgbd", str(frame), "--out", f"{tmp}/fit"],
                           env=env(), check=True, capture_output=True)  # fmt: skip
            walls.append(time.perf_counter() - t)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
            fit = json.loads(Path(f"{tmp}/fit/fit.json").read_text())
    print(f"  wall {min(walls):.2f} s min, {statistics.median(walls):.2f} s median of {repeats} "
          f"({', '.join(f'{w:.2f}' for w in walls)}); CPU {min(cpus):.2f} s min, {statistics.median(cpus):.2f} s median; "
          f"heading by {fit['quality']['heading']['method']}")  # fmt: skip


def split(frame: Path) -> None:
    """Seconds per step of one cold run in a fresh process."""
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, "-c", SPLIT_SCRIPT, str(frame), f"{tmp}/fit"], env=env(), check=True,
                             capture_output=True, text=True).stdout  # fmt: skip
    t = json.loads(out.strip().splitlines()[-1])
    steps = ["imports", "model", "reading", "segmentation", "place", "pose", "shape", "metrics", "writing"]
    print("split (one fresh process, s): " + ", ".join(f"{k} {t[k]:.2f}" for k in steps if k in t)
          + f"; total {t['total']:.2f} (heading by {t['heading']})")  # fmt: skip


def heading_deg(model_data, vertices: np.ndarray, up: np.ndarray) -> float:
    """The direction the body faces (sacrum to withers), degrees about ``up`` in the camera frame."""
    names = list(model_data.landmark_names)
    lm = model_data.landmark_positions(vertices)
    d = lm[names.index("withers")] - lm[names.index("sacrum")]
    d -= (d @ up) * up
    e1 = np.cross(up, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    return float(np.degrees(np.arctan2(d @ np.cross(up, e1), d @ e1)))


def angle_between(a: float, b: float) -> float:
    return float(abs((a - b + 180.0) % 360.0 - 180.0))


ROWS = ("shipped", "in-family", "breeds", "placement", "foreign")


def benchmark_frames(model_data, goats: int, seed: int, rows=ROWS) -> Iterator[tuple[str, object, object]]:
    """``(label, frame, true posed mesh or None)`` of the agreement's frames (see the module doc), of
    the ``rows`` named (the same frames whichever rows are left out)."""
    from goatlab.capture.frames import read_frame
    from goatlab.io.meshes import load_mesh
    from goatlab.synth import foreign
    from goatlab.synth.breeds import BREEDS, sample_breed_herd
    from goatlab.synth.herd import sample_herd
    from goatlab.synth.sequences import CATEGORIES
    from goatlab.synth.single_view import DISTANCES_M, PLACEMENTS, single_view_camera, single_view_cases

    if "shipped" in rows:  # the shipped walk
        for f in sorted((ROOT / "sample_data" / "sequence").glob("frame_*")):
            truth = f / "gt" / "mesh.ply"  # the simulator's posed surface, camera frame
            yield f"shipped {f.name}", read_frame(f), load_mesh(truth) if truth.exists() else None
    # Every row's frames are rendered, shown or not: the later rows draw the same goats and cameras.
    rng = np.random.default_rng(seed)
    herd = sample_herd(goats, rng, model_data)
    for c in single_view_cases(model_data, herd, list(CATEGORIES), 1, rng, ["side", "oblique"]):
        if "in-family" in rows:
            yield f"in-family {c.goat_id} {c.category} {c.view}", c.frame, c.gt_mesh
    does = [g for b in BREEDS.values() for g in sample_breed_herd(b, 1, rng, model_data)]
    for c in single_view_cases(model_data, does, ["standing", "walking", "head_lowering"], 1, rng, ["side", "oblique"]):
        if "breeds" in rows:
            yield f"breeds {c.goat_id} {c.category} {c.view}", c.frame, c.gt_mesh
    herd = sample_herd(goats, rng, model_data)
    for c in single_view_cases(model_data, herd, ["standing", "walking"], 1, rng, list(PLACEMENTS)):
        if "placement" in rows:
            yield f"placement {c.goat_id} {c.category} {c.view}", c.frame, c.gt_mesh
    if "foreign" not in rows:
        return
    body = foreign.load_foreign_posed("cow")
    for i, (mesh, view) in enumerate(itertools.product([body.rest, *body.poses], ["side", "oblique"])):
        seen = foreign.render_foreign_view(mesh, single_view_camera(view, float(rng.uniform(*DISTANCES_M)), rng), rng)
        yield f"foreign cow pose {i // 2} {view}", seen.frame, None  # not the goat's topology: no true heading


def agreement(goats: int, seed: int, rows=ROWS) -> None:
    """The fast placement against the eight-heading search on the benchmark's frames."""
    import torch
    from bench_rgbd import true_chamfer

    from goatlab.fit.observation import observe
    from goatlab.fit.rgbd import FrameFitter
    from goatlab.io.errors import GoatlabInputError
    from goatlab.model import GoatModel

    torch.set_num_threads(1)
    model = GoatModel.load()
    fast, search = FrameFitter(model), FrameFitter(model, search_headings=True)
    print("agreement: fast placement (default) against the eight-heading search, cold single frames")
    print("  frame | kept by | heading fast / search / truth (deg) | place s fast / search | chamfer obs fast / search "
          "| true chamfer fast / search | largest measure diff (mm)")  # fmt: skip
    rows, methods = [], {}
    for label, frame, gt in benchmark_frames(model.data, goats, seed, rows):
        try:
            obs = observe(frame)
        except GoatlabInputError as e:
            print(f"  {label}: refused ({e})")
            continue
        a, b = fast.fit(obs), search.fit(obs)
        up = obs.ground.normal
        ha, hb = heading_deg(model.data, a.posed_vertices, up), heading_deg(model.data, b.posed_vertices, up)
        ht = heading_deg(model.data, np.asarray(gt.vertices), up) if gt is not None else float("nan")
        ta = true_chamfer(a.posed_vertices, a.faces, gt) if gt is not None else float("nan")
        tb = true_chamfer(b.posed_vertices, b.faces, gt) if gt is not None else float("nan")
        diff = {k: abs(v - b.measurements.as_dict()[k]) for k, v in a.measurements.as_dict().items()}
        worst = max(diff, key=diff.get)
        row = {"label": label, "method": a.heading["method"], "dh": angle_between(ha, hb), "ta": ta, "tb": tb,
               "ca": a.metrics["chamfer"], "cb": b.metrics["chamfer"], "diff": diff[worst], "worst": worst,
               "pa": a.timings_s["place"], "pb": b.timings_s["place"],
               "fast_off": angle_between(ha, ht), "search_off": angle_between(hb, ht)}  # fmt: skip
        rows.append(row)
        methods[row["method"]] = methods.get(row["method"], 0) + 1
        truth = f"{ht:6.0f}" if np.isfinite(ht) else "     -"
        print(f"  {label} | {row['method']} ({a.heading['why']}) | {ha:6.0f} / {hb:6.0f} / {truth} | "
              f"{row['pa']:.2f} / {row['pb']:.2f} | {row['ca']:.1f} / {row['cb']:.1f} | {ta:.1f} / {tb:.1f} | "
              f"{diff[worst]:.1f} ({worst})", flush=True)  # fmt: skip
    if not rows:
        return
    off = [r for r in rows if r["dh"] > DISAGREE_DEG or r["diff"] > DISAGREE_MM]
    true = [r for r in rows if np.isfinite(r["ta"])]
    print(f"  {len(rows)} frames; heading kept by {', '.join(f'{k} {v}' for k, v in methods.items())}; placing "
          f"{np.mean([r['pa'] for r in rows]):.2f} s fast against {np.mean([r['pb'] for r in rows]):.2f} s search "
          f"(mean); heading difference median {np.median([r['dh'] for r in rows]):.1f} deg; largest measure "
          f"difference median {np.median([r['diff'] for r in rows]):.1f} mm, max {max(r['diff'] for r in rows):.1f}")  # fmt: skip
    if true:
        print(f"  against the truth ({len(true)} synthetic goat frames): true chamfer fast "
              f"{np.mean([r['ta'] for r in true]):.2f} mm, search {np.mean([r['tb'] for r in true]):.2f} mm (mean); "
              f"heading over 45 deg off the truth: fast {sum(r['fast_off'] > 45 for r in true)}, "
              f"search {sum(r['search_off'] > 45 for r in true)}")  # fmt: skip
    print(f"  disagreements (heading over {DISAGREE_DEG:.0f} deg apart or a measure over {DISAGREE_MM:.0f} mm): "
          f"{len(off)}")  # fmt: skip
    for r in off:
        print(f"    {r['label']}: {r['method']}, heading {r['dh']:.0f} deg apart (fast {r['fast_off']:.0f}, search "
              f"{r['search_off']:.0f} deg off the truth), true chamfer {r['ta']:.1f} / {r['tb']:.1f} mm, "
              f"{r['worst']} {r['diff']:.1f} mm")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frame", type=Path, default=FRAME, help="the frame of the cold command and the split")
    ap.add_argument("--repeats", type=int, default=3, help="runs of the cold command")
    ap.add_argument("--goats", type=int, default=2, help="in-family does, and does per placement")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--sections", nargs="+", default=["cold", "split", "agreement"])
    ap.add_argument("--rows", nargs="+", default=list(ROWS), choices=ROWS, help="the agreement's frames")
    args = ap.parse_args()
    print(machine_line())
    for section in args.sections:
        if section == "cold":
            cold_command(args.frame.resolve(), args.repeats)
        elif section == "split":
            split(args.frame.resolve())
        elif section == "agreement":
            agreement(args.goats, args.seed, args.rows)
        else:
            raise SystemExit(f"unknown section {section!r}")


if __name__ == "__main__":
    main()
