"""Single-view RGBD fitting on synthetic frames: surface error, measurement error, speed (CPU).

Renders goats of a fresh synthetic herd (none of them in any shape space: each has its own detail)
in all five pose categories, from one camera beside the corridor, side and oblique, at 1.5-2.5 m,
with the sensor model's noise and defects, and fits each frame cold (no mask, no keypoints: the
goat and the floor are found in the depth) and then each following frame warm-started from the
last. Prints chamfer and mesh-to-scan against the ground-truth mesh (mean, std, mm), measurement
MAE and MAPE per measure for single frames and for the robust aggregate over each sequence, and
seconds per frame cold and warm, for these rows (the paper's baselines):

- ``mean template``: no shape space (betas fixed at 0; scale and pose free);
- ``initial space``: the shipped model's shape space (from the template generator);
- ``learned space``: a model from ``goatlab shape-space`` (``--learned MODEL.npz``), when given.

Run:
    .venv/bin/python benchmarks/bench_rgbd.py [--goats 3] [--frames 5] [--learned MODEL.npz]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
import trimesh

from goatlab.eval import metrics as M
from goatlab.fit.rgbd import RGBD_STAGES, TRACK_STAGE, FrameFitter
from goatlab.fit.sequence import aggregate_measurements, fit_frames
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model import GoatModel
from goatlab.synth.herd import sample_herd
from goatlab.synth.sequences import CATEGORIES
from goatlab.synth.single_view import single_view_cases

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_line  # noqa: E402

SHORT = {"body_length": "BL", "body_height": "BH", "hip_height": "HH", "chest_width": "CW", "hip_width": "HW",
         "chest_girth": "CG"}  # fmt: skip


def no_shape(stages):
    """The stages with the shape space switched off (betas stay 0)."""
    return tuple(dataclasses.replace(s, free=tuple(p for p in s.free if p != "betas"), num_betas=0) for s in stages)


def run(name: str, model: GoatModel, cases, mean_only: bool, verbose: bool = False) -> None:
    stages, track = (no_shape(RGBD_STAGES), no_shape((TRACK_STAGE,))[0]) if mean_only else (RGBD_STAGES, TRACK_STAGE)
    fitter = FrameFitter(model, stages, track)
    rows, seqs, cold_s, warm_s, refused = [], {}, [], [], 0
    for key, group in itertools.groupby(cases, key=lambda c: (c.goat_id, c.category, c.view)):
        group = list(group)
        t0 = time.perf_counter()
        for case, outcome in zip(group, fit_frames(((str(i), c.frame) for i, c in enumerate(group)), fitter)):
            seconds, t0 = time.perf_counter() - t0, time.perf_counter()
            if outcome.fit is None:
                refused += 1
                print(f"  refused {key}: {outcome.error}")
                continue
            fit = outcome.fit
            (warm_s if outcome.warm and len(fit.stages) == 1 else cold_s).append(seconds)
            mesh = trimesh.Trimesh(fit.posed_vertices, fit.faces, process=False)
            s2m = M.scan_to_mesh(case.gt_mesh, mesh)
            m2s = M.mesh_to_scan(mesh, case.gt_mesh)
            err = {k: getattr(fit.measurements, k) - getattr(case.gt_measurements, k) for k in MEASUREMENT_KEYS}
            rows.append({"chamfer": 0.5 * (s2m + m2s), "m2s": m2s, "err": err, "flag": fit.quality["flag"],
                         "truth": {k: getattr(case.gt_measurements, k) for k in MEASUREMENT_KEYS}})  # fmt: skip
            seqs.setdefault(key, []).append((fit, case))
            if verbose:
                print(f"  {key} warm={outcome.warm} chamfer {rows[-1]['chamfer']:.1f} flag {fit.quality['flag']} "
                      f"{seconds:.2f} s")  # fmt: skip
            t0 = time.perf_counter()
    ch = [r["chamfer"] for r in rows]
    m2s = [r["m2s"] for r in rows]
    print(f"{name}: {len(rows)} frames ({refused} refused), flags good {sum(r['flag'] == 'good' for r in rows)}")
    print(f"  vs ground-truth mesh: chamfer {np.mean(ch):.2f} +- {np.std(ch):.2f} mm, "
          f"mesh-to-scan {np.mean(m2s):.2f} +- {np.std(m2s):.2f} mm")  # fmt: skip
    mae = {k: np.mean([abs(r["err"][k]) for r in rows]) for k in MEASUREMENT_KEYS}
    mape = {k: 100 * np.mean([abs(r["err"][k]) / r["truth"][k] for r in rows]) for k in MEASUREMENT_KEYS}
    print("  single frame  MAE mm " + " ".join(f"{SHORT[k]} {mae[k]:5.1f}" for k in MEASUREMENT_KEYS)
          + f" | mean {np.mean(list(mae.values())):.1f}")  # fmt: skip
    print("  single frame  MAPE % " + " ".join(f"{SHORT[k]} {mape[k]:5.2f}" for k in MEASUREMENT_KEYS))
    agg_err = {k: [] for k in MEASUREMENT_KEYS}
    for fits in seqs.values():
        agg = aggregate_measurements([f for f, _ in fits])
        truth = fits[0][1].gt_measurements
        for k in MEASUREMENT_KEYS:
            agg_err[k].append(abs(agg.values[k] - getattr(truth, k)))
    amae = {k: np.mean(v) for k, v in agg_err.items()}
    print("  sequence agg. MAE mm " + " ".join(f"{SHORT[k]} {amae[k]:5.1f}" for k in MEASUREMENT_KEYS)
          + f" | mean {np.mean(list(amae.values())):.1f}  ({len(seqs)} sequences)")  # fmt: skip
    print(f"  seconds per frame: cold {statistics.median(cold_s):.2f} (median of {len(cold_s)}), "
          f"warm {statistics.median(warm_s) if warm_s else float('nan'):.3f} "
          f"({1 / statistics.median(warm_s) if warm_s else float('nan'):.1f} fps)")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--goats", type=int, default=3)
    ap.add_argument("--frames", type=int, default=5, help="frames per sequence (the first is fitted cold)")
    ap.add_argument("--categories", nargs="+", default=list(CATEGORIES))
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--learned", type=Path, default=None, help="a learned model file (goatlab shape-space)")
    ap.add_argument("--verbose", action="store_true", help="a line per frame")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(machine_line())
    base = GoatModel.load()
    rng = np.random.default_rng(args.seed)
    goats = sample_herd(args.goats, rng, base.data)
    t = time.perf_counter()
    cases = list(single_view_cases(base.data, goats, args.categories, args.frames, rng))
    print(f"{len(cases)} frames rendered in {time.perf_counter() - t:.0f} s "
          f"({args.goats} goats x {len(args.categories)} categories x 2 views x {args.frames} frames)")  # fmt: skip
    run("mean template (no shape space)", base, cases, mean_only=True, verbose=args.verbose)
    run("initial shape space", base, cases, mean_only=False, verbose=args.verbose)
    if args.learned is not None:
        run(f"learned shape space ({args.learned.name})", GoatModel.load(args.learned), cases, mean_only=False)


if __name__ == "__main__":
    main()
