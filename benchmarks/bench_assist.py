"""Assisted annotation on synthetic scans: how far the proposals are from the truth, and the clicks
and time they save.

For each shipped synthetic scan, an annotator places ``--seed-landmarks`` landmarks (the true ones,
spread over the body), asks for proposals, accepts those within ``--accept-mm`` of the truth with
one "accept all" click and re-places each other one with a click. Unassisted, every landmark takes
a click (an occluded one a click on "occluded"). Time is modelled, not measured on people: a careful
click (turn the view, find the spot) at ``--click-s`` seconds, reviewing a proposal at
``--review-s``; the proposal fit's own time is measured. Prints the proposal error (mean, median,
90th percentile, mm), clicks and time per scan with and without assistance.

Run:
    .venv/bin/python benchmarks/bench_assist.py [--data sample_data/synth]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

from goatlab.fit.assist import propose_landmarks
from goatlab.fit.batch import discover_scans
from goatlab.fit.register import Scan
from goatlab.io.landmarks import LandmarkSet, read_landmarks
from goatlab.io.meshes import load_scan
from goatlab.model import GoatModel

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_line  # noqa: E402

SEEDS = ("nose", "withers", "tail_base", "fore_hoof_l", "hind_hoof_l", "hip_l", "shoulder_point_l", "sacrum")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[1] / "sample_data" / "synth")
    ap.add_argument("--seed-landmarks", type=int, default=6)
    ap.add_argument("--accept-mm", type=float, default=15.0)
    ap.add_argument("--click-s", type=float, default=4.0)
    ap.add_argument("--review-s", type=float, default=1.0)
    args = ap.parse_args()
    print(machine_line())
    torch.set_num_threads(1)  # as the annotate app proposes
    model = GoatModel.load()
    errors, clicks_with, clicks_without, time_with, time_without, fit_s = [], [], [], [], [], []
    for entry in discover_scans(args.data):
        truth = read_landmarks(entry.landmarks)
        seeds = [truth[n] for n in SEEDS[: args.seed_landmarks] if n in truth and truth[n].position is not None]
        scan = Scan.from_geometry(load_scan(entry.scan), str(entry.scan))
        t = time.perf_counter()
        proposals = propose_landmarks(scan, LandmarkSet(seeds, "m", truth.scan), model)
        fit_s.append(time.perf_counter() - t)
        bad = 0
        for p in proposals:
            lm = truth[p.name]
            if lm.position is None or p.position is None:
                bad += (lm.position is None) != (p.position is None)  # a wrong occluded call is re-done
                continue
            err = float(np.linalg.norm(p.position - lm.position) * 1000)
            errors.append(err)
            bad += err > args.accept_mm
        n = len(truth.landmarks)
        clicks_without.append(n)
        time_without.append(n * args.click_s)
        clicks_with.append(len(seeds) + 1 + bad)
        time_with.append((len(seeds) + bad) * args.click_s + len(proposals) * args.review_s + fit_s[-1])
        print(f"  {entry.goat_id}/{entry.frame_id}: {len(proposals)} proposed, {bad} re-placed, fit {fit_s[-1]:.1f} s")
    e = np.array(errors)
    print(f"proposal error: mean {e.mean():.1f} mm, median {np.median(e):.1f} mm, p90 {np.percentile(e, 90):.1f} mm, "
          f"within {args.accept_mm:.0f} mm {100 * (e <= args.accept_mm).mean():.0f} % ({len(e)} landmarks)")  # fmt: skip
    print(f"clicks per scan: {np.mean(clicks_without):.1f} unassisted, {np.mean(clicks_with):.1f} assisted")
    print(f"time per scan (modelled): {np.mean(time_without):.0f} s unassisted, {np.mean(time_with):.0f} s assisted "
          f"(proposal fit {np.mean(fit_s):.1f} s)")  # fmt: skip


if __name__ == "__main__":
    main()
