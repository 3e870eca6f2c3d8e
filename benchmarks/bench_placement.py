"""Camera placement as a measured choice: single-view accuracy per mount a farm can make, and the
accuracy of each calibrated rig set-up.

**Single cameras** (``--placements``): for each placement of
:data:`goatlab.synth.single_view.PLACEMENTS` (side at 1.5 / 2.0 / 2.5 m, about 0.9 m high; oblique
from 1.6-2.2 m high looking down 25-40 degrees; front and rear quarter), renders the same goats
(:func:`goatlab.synth.herd.sample_herd`) in the same poses and fits each frame cold as
``goatlab fit-rgbd FRAME`` does.

**Rigs** (``--setups``, default every set-up of :data:`goatlab.synth.rig_views.RIG_SETUPS`: one side
camera, side + overhead, side + oblique, two sides, front + rear quarter, the eight-camera corridor):
the same does in the same poses for every set-up (:func:`goatlab.synth.rig_views.matched_rig_cases`),
each capture fitted cold in the rig's world as ``goatlab fit-rgbd`` fits a rig's capture
(:func:`goatlab.fit.rig_observation.observe_rig`, then :class:`goatlab.fit.rgbd.FrameFitter`). Rows
(``--rows``): ``in-family`` (does of the shipped space's training populations,
:func:`goatlab.synth.wide_herd.training_herd`) and ``body-plans`` (held-out body plans,
:func:`goatlab.synth.wide_herd.held_out_body_plans`), as ``benchmarks/bench_shape.py`` draws them.

Prints per placement or set-up the true surface error (mm), per measure the mean signed error and MAE
(mm and %), the share of fits within 2 sd of their own std, seconds per frame (median), and markdown
tables for the README.

Run:
    nice -n 10 .venv/bin/python benchmarks/bench_placement.py [--goats 3] [--categories standing walking]
        [--placements side_2.0m ...] [--setups side side+overhead ...] [--rows in-family body-plans]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import torch

from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.rig_observation import observe_rig
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model import GoatModel
from goatlab.model.model_file import ModelData
from goatlab.synth import wide_herd
from goatlab.synth.herd import SyntheticGoat, sample_herd
from goatlab.synth.rig_views import RIG_SETUPS, RigCase, matched_rig_cases
from goatlab.synth.single_view import PLACEMENTS, single_view_cases

sys.path.insert(0, str(Path(__file__).parent))
from bench_rgbd import SHORT, Sample, print_measures, report, run_sequences, true_chamfer  # noqa: E402
from common import machine_line  # noqa: E402

RIG_ROWS = {"in-family": wide_herd.training_herd, "body-plans": wide_herd.held_out_body_plans}


def fit_rig_case(fitter: FrameFitter, case: RigCase) -> Sample | None:
    """A cold fit of a rig's capture in the world, scored against the truth (None: refused)."""
    t = time.perf_counter()
    try:
        fit = fitter.fit(observe_rig(case.frame))
    except GoatlabInputError as e:  # a refusal is a result here
        print(f"    {case.goat_id} {case.category}: refused: {e}")
        return None
    seconds = time.perf_counter() - t
    values, truth = fit.measurements.as_dict(), case.gt_measurements.as_dict()
    return Sample({k: values[k] - truth[k] for k in MEASUREMENT_KEYS}, truth, dict(fit.std),
                  true_chamfer(fit.posed_vertices, fit.faces, case.gt_mesh), fit.quality["flag"], seconds)  # fmt: skip


def fit_rig_cases(fitter: FrameFitter, cases: Iterable[RigCase], verbose: bool = True) -> list[Sample]:
    """Every capture of ``cases`` fitted cold (:func:`fit_rig_case`); the refused ones left out."""
    out = []
    for case in cases:
        s = fit_rig_case(fitter, case)
        if s is None:
            continue
        out.append(s)
        if verbose:
            print(f"    {case.goat_id:<16} {case.category:<9} {s.flag:<6} chamfer {s.chamfer:5.1f} {s.seconds:5.1f} s "
                  + " ".join(f"{SHORT[k]} {s.err[k]:+6.1f}" for k in MEASUREMENT_KEYS), flush=True)  # fmt: skip
    return out


def rig_goats(row: str, n: int, seed: int, data: ModelData) -> list[SyntheticGoat]:
    """The row's does (:data:`RIG_ROWS`)."""
    return list(RIG_ROWS[row](n, seed, data))


def summary(samples: Sequence[Sample]) -> tuple[float, dict[str, float], float, float]:
    """(true chamfer mm, measure -> MAE mm, share within 2 sd, median seconds) of ``samples``."""
    mae = {k: float(np.mean([abs(s.err[k]) for s in samples])) for k in MEASUREMENT_KEYS}
    cover = float(np.mean([abs(s.err[k]) <= 2 * s.std[k] for s in samples for k in MEASUREMENT_KEYS]))
    seconds = statistics.median(s.seconds for s in samples) if np.isfinite(samples[0].seconds) else float("nan")
    return float(np.mean([s.chamfer for s in samples])), mae, cover, seconds


def print_table(first: str, rows: Sequence[tuple[str, Sequence[Sample]]]) -> None:
    """A markdown table: per row, fits, true chamfer, each measure's MAE (mm), mean MAE, within 2 sd, s/frame."""
    print(f"\n| {first} | fits | surface mm | " + " | ".join(SHORT[k] for k in MEASUREMENT_KEYS)
          + " | mean MAE | within 2 sd | s/frame |")  # fmt: skip
    print("|---|---|---|" + "---|" * len(MEASUREMENT_KEYS) + "---|---|---|")
    for name, samples in rows:
        if not samples:
            print(f"| {name} | 0 |" + " |" * (len(MEASUREMENT_KEYS) + 4))
            continue
        ch, mae, cover, seconds = summary(samples)
        print(f"| {name} | {len(samples)} | {ch:.1f} | " + " | ".join(f"{mae[k]:.1f}" for k in MEASUREMENT_KEYS)
              + f" | {np.mean(list(mae.values())):.1f} | {100 * cover:.0f} % | {seconds:.1f} |")  # fmt: skip


def single_placements(model: GoatModel, args: argparse.Namespace) -> None:
    """The single-camera placements: sequences of one frame, fitted cold by fit-rgbd's loop."""
    fitter = FrameFitter(model)
    rows = []
    for name in args.placements:
        rng = np.random.default_rng(args.seed)  # the same goats and poses for every placement
        goats = sample_herd(args.goats, rng, model.data)
        t = time.perf_counter()
        res = run_sequences(fitter, single_view_cases(model.data, goats, args.categories, 1, rng, [name]), False)
        report(f"{name} ({time.perf_counter() - t:.0f} s)", res)
        for s, seconds in zip(res.cold, res.cold_s):  # run_sequences times its fits apart from the samples
            s.seconds = seconds
        rows.append((name, res.cold))
    if rows:
        print_table("placement", rows)


def rig_setups(model: GoatModel, args: argparse.Namespace) -> None:
    """Each row's does seen by each set-up, fitted cold; per set-up the measures, and a table per row."""
    fitter = FrameFitter(model)
    for j, row in enumerate(args.rows):
        seed = args.seed + 1000 * (j + 1)
        goats = rig_goats(row, args.goats, seed, model.data)
        print(f"\nrigs, {row}: {', '.join(g.goat_id for g in goats)} ({', '.join(args.categories)})", flush=True)
        results = []
        for setup in args.setups:
            t = time.perf_counter()
            print(f"  {setup} ({', '.join(RIG_SETUPS[setup])})", flush=True)
            samples = fit_rig_cases(fitter, matched_rig_cases(model.data, goats, args.categories, setup, seed))
            ch = [s.chamfer for s in samples]
            flags = {f: sum(s.flag == f for s in samples) for f in ("good", "poor", "failed")}
            if samples:
                print(f"  {setup}, {row}: true chamfer {np.mean(ch):.2f} +- {np.std(ch):.2f} mm; flags {flags}; "
                      f"{statistics.median(s.seconds for s in samples):.1f} s a frame (median); "
                      f"{time.perf_counter() - t:.0f} s in all")  # fmt: skip
            print_measures(f"{setup}, {row}, single frames, cold", samples)
            results.append((setup, samples))
        print(f"\nrigs, {row}")
        print_table("set-up", results)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--goats", type=int, default=3)
    ap.add_argument("--categories", nargs="+", default=["standing", "walking"])
    ap.add_argument("--placements", nargs="*", default=list(PLACEMENTS), help="single cameras (none: skip)")
    ap.add_argument("--setups", nargs="*", default=list(RIG_SETUPS), choices=list(RIG_SETUPS),
                    help="rig set-ups (none: skip)")  # fmt: skip
    ap.add_argument("--rows", nargs="+", default=list(RIG_ROWS), choices=list(RIG_ROWS), help="the rigs' does")
    ap.add_argument("--seed", type=int, default=11)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(machine_line())
    model = GoatModel.load()
    single_placements(model, args)
    rig_setups(model, args)


if __name__ == "__main__":
    main()
