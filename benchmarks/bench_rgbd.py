"""Single-view RGBD fitting on synthetic frames: accuracy, bias, honesty of the std, speed (CPU).

Renders goats from one camera beside the corridor with the sensor model's noise and defects, fits
each sequence as ``goatlab fit-rgbd`` does (the first frame cold: no mask, no keypoints, the goat and
the floor found in the depth; the others tracked; then one shape fitted to the sequence's keyframes),
and prints, per row:

- the surface error against the true mesh (chamfer, mm) of the cold fits, the tracked fits and the
  joint fit's keyframes;
- per measure, for single frames (cold fits) and for sequences (the joint shape, and the median of
  the frames' measures for comparison): mean signed error and MAE, in mm and in % of the measure, and
  the share of fits whose error is within 2 standard deviations (the fit's own std);
- the quality flags, and how many fits with a true chamfer over 20 mm were flagged ``good``;
- seconds per cold fit, per tracked frame, per joint fit.

Rows (``--rows``):

- ``in-family``: does of a fresh herd of the template generator (each with detail the shape space
  cannot express), side and oblique cameras at 1.5-2.5 m;
- ``breeds``: does of other populations' body plans (``goatlab.synth.breeds``: other proportions than
  the Saanen cohort the shape space was learned from), same cameras;
- ``noise2``: in-family does through a second sensor model the fit was not tuned on: twice the
  noise, wider invalid edge bands, more and larger missing-depth blobs on the coat;
- ``foreign``: a third-party rigged cow (``goatlab.synth.foreign``) scaled to a doe's withers height,
  single frames of its poses: surface error and flags only (it has no goat measurements), and the
  withers height against the cow's by the stated rule;
- ``pablo``: a held-out goat nobody here made ("Goat+motions by Pablo444, CC-BY 4.0",
  ``goatlab.synth.gltf_goat``) at 0.72 m withers, posed by its own ``walk`` and ``idle`` animations,
  single cold frames from a side and an oblique camera: the surface error with and without its horns,
  the flags, and the withers and hip heights against the file's by the stated rules.

Run:
    .venv/bin/python benchmarks/bench_rgbd.py [--goats 3] [--frames 8] [--rows in-family breeds ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import statistics
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import torch
import trimesh

from goatlab.capture.sim.sensor import SensorParams
from goatlab.eval import metrics as M
from goatlab.fit.joint import Keyframes, fit_sequence_shape
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.sequence import aggregate_measurements, fit_frames
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model import GoatModel
from goatlab.synth.herd import sample_herd
from goatlab.synth.sequences import CATEGORIES
from goatlab.synth.single_view import SingleViewCase, single_view_cases

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_line  # noqa: E402

SHORT = {"body_length": "BL", "body_height": "BH", "hip_height": "HH", "chest_width": "CW", "hip_width": "HW",
         "chest_girth": "CG"}  # fmt: skip
# A sensor the fit was not tuned on: twice the noise, wider invalid bands at depth edges, more and
# larger missing-depth blobs on the coat.
NOISE2 = SensorParams(noise_mm=0.92, band_probabilities=(0.15, 0.3, 0.2, 0.35), band_wide_px=(4, 14),
                      hole_density=3e-3, hole_sizes_px=((2, 4), (5, 20), (20, 40)))  # fmt: skip


@dataclasses.dataclass
class Sample:
    """One fit's errors against the truth (mm; the measures the truth has) with its std, true chamfer,
    flag and seconds (NaN: not timed)."""

    err: dict[str, float]
    truth: dict[str, float]
    std: dict[str, float]
    chamfer: float
    flag: str
    seconds: float = float("nan")


@dataclasses.dataclass
class RowResult:
    cold: list[Sample] = dataclasses.field(default_factory=list)
    tracked: list[Sample] = dataclasses.field(default_factory=list)
    joint: list[Sample] = dataclasses.field(default_factory=list)
    median: list[Sample] = dataclasses.field(default_factory=list)
    cold_s: list[float] = dataclasses.field(default_factory=list)
    warm_s: list[float] = dataclasses.field(default_factory=list)
    joint_s: list[float] = dataclasses.field(default_factory=list)
    refused: int = 0


def true_chamfer(posed: np.ndarray, faces: np.ndarray, gt: trimesh.Trimesh) -> float:
    mesh = trimesh.Trimesh(posed, faces, process=False)
    return 0.5 * (M.scan_to_mesh(gt, mesh) + M.mesh_to_scan(mesh, gt))


def sample(fit, case: SingleViewCase, values: dict[str, float] | None = None, std=None) -> Sample:
    values = values or fit.measurements.as_dict()
    truth = case.gt_measurements.as_dict()
    return Sample({k: values[k] - truth[k] for k in MEASUREMENT_KEYS}, truth, dict(std or fit.std),
                  true_chamfer(fit.posed_vertices, fit.faces, case.gt_mesh), fit.quality["flag"])  # fmt: skip


def run_sequences(fitter: FrameFitter, cases: Iterable[SingleViewCase], verbose: bool) -> RowResult:
    """Fit each (goat, category, view) sequence as fit-rgbd does."""
    res = RowResult()
    for key, group in itertools.groupby(cases, key=lambda c: (c.goat_id, c.category, c.view)):
        group = list(group)
        keyframes = Keyframes()
        t0 = time.perf_counter()
        fits = []
        for case, outcome in zip(group, fit_frames(((str(i), c.frame) for i, c in enumerate(group)), fitter,
                                                   keyframes=keyframes)):  # fmt: skip
            seconds, t0 = time.perf_counter() - t0, time.perf_counter()
            if outcome.fit is None:
                res.refused += 1
                print(f"  refused {key}: {outcome.error}")
                continue
            fit = outcome.fit
            cold = not outcome.warm
            (res.cold_s if cold else res.warm_s).append(seconds)
            (res.cold if cold else res.tracked).append(sample(fit, case))
            fits.append((fit, case))
            t0 = time.perf_counter()
        if len(fits) < 2:
            continue
        agg = aggregate_measurements([f for f, _ in fits])
        res.median.append(sample(fits[0][0], fits[0][1], agg.values, agg.std))
        if len(keyframes) >= 2:
            shape = fit_sequence_shape(fitter, keyframes.items)
            res.joint_s.append(shape.seconds)
            name, fit = shape.best()
            res.joint.append(sample(fit, group[int(name)]))
            if verbose:
                s = res.joint[-1]
                print(f"  {key}: joint chamfer {s.chamfer:.1f} " + " ".join(
                    f"{SHORT[k]} {s.err[k]:+.1f}" for k in MEASUREMENT_KEYS), flush=True)  # fmt: skip
    return res


def print_measures(label: str, samples: Sequence[Sample]) -> None:
    if not samples:
        print(f"  {label}: none")
        return
    print(f"  {label} ({len(samples)}):  measure  signed mm  MAE mm  signed %  MAE %  within 2 sd")
    maes = []
    for k in MEASUREMENT_KEYS:
        e = np.array([s.err[k] for s in samples])
        t = np.array([s.truth[k] for s in samples])
        sd = np.array([s.std.get(k, np.nan) for s in samples])
        maes.append(np.abs(e).mean())
        cover = np.mean(np.abs(e) <= 2 * sd) if np.isfinite(sd).all() else float("nan")
        print(f"    {SHORT[k]:>2} {e.mean():+9.1f} {np.abs(e).mean():8.1f} {100 * (e / t).mean():+8.2f} "
              f"{100 * (np.abs(e) / t).mean():6.2f} {100 * cover:8.0f} %")  # fmt: skip
    print(f"    mean MAE {np.mean(maes):.1f} mm")


def report(name: str, res: RowResult) -> None:
    print(f"{name}: {len(res.cold)} cold fits, {len(res.tracked)} tracked frames, {len(res.joint)} joint fits, "
          f"{res.refused} frames refused")  # fmt: skip
    for label, samples in (("cold", res.cold), ("tracked", res.tracked), ("joint", res.joint)):
        if samples:
            ch = [s.chamfer for s in samples]
            print(f"  chamfer vs truth, {label}: {np.mean(ch):.2f} +- {np.std(ch):.2f} mm (max {np.max(ch):.1f})")
    every = res.cold + res.tracked
    flags = {f: sum(s.flag == f for s in every) for f in ("good", "poor", "failed")}
    wrong = sum(s.flag == "good" and s.chamfer > 20.0 for s in every)
    print(f"  flags (single frames): {flags}; good with a true chamfer over 20 mm: {wrong}")
    print_measures("single frame, cold", res.cold)
    print_measures("sequence, one shape (joint fit)", res.joint)
    print_measures("sequence, median of the frames", res.median)
    med = statistics.median
    print(f"  seconds: cold {med(res.cold_s) if res.cold_s else float('nan'):.2f}, tracked "
          f"{med(res.warm_s) if res.warm_s else float('nan'):.3f}, joint {med(res.joint_s) if res.joint_s else float('nan'):.2f}"
          f" (medians)")  # fmt: skip


def foreign_row(fitter: FrameFitter, rng: np.random.Generator, views: Sequence[str], verbose: bool = False) -> None:
    """The third-party cow, single cold frames of its rest pose and its seven poses: surface error and
    flags; its withers height against the cow's own (:func:`goatlab.synth.foreign.withers_height_m` on
    the standing rest mesh: 720 mm by construction)."""
    from goatlab.fit.observation import observe
    from goatlab.io.errors import GoatlabInputError
    from goatlab.synth import foreign
    from goatlab.synth.single_view import DISTANCES_M, single_view_camera

    body = foreign.load_foreign_posed("cow")
    bh_true = 1000 * foreign.withers_height_m(body.rest)
    rows, refused = [], 0
    for mesh, view in itertools.product([body.rest, *body.poses], views):
        cam = single_view_camera(view, float(rng.uniform(*DISTANCES_M)), rng)
        seen = foreign.render_foreign_view(mesh, cam, rng)
        try:
            fit = fitter.fit(observe(seen.frame))
        except GoatlabInputError as e:  # a refusal is a result here
            refused += 1
            print(f"  refused: {e}")
            continue
        ch = true_chamfer(fit.posed_vertices, fit.faces, seen.gt_mesh)
        rows.append((ch, fit.quality["flag"], fit.measurements.body_height - bh_true, fit.std["body_height"]))
        if verbose:
            print(f"  chamfer {ch:.1f}, observed {fit.metrics['chamfer']:.1f}, IoU {fit.metrics['silhouette_iou']:.3f}, "
                  f"{fit.quality['flag']}", flush=True)  # fmt: skip
    if not rows:
        return
    ch = np.array([r[0] for r in rows])
    flags = {f: sum(r[1] == f for r in rows) for f in ("good", "poor", "failed")}
    bh = np.array([r[2] for r in rows])
    cover = np.mean([abs(r[2]) <= 2 * r[3] for r in rows])
    print(f"foreign (a rigged cartoon cow at 0.72 m withers, {len(rows)} frames, {refused} refused): chamfer vs "
          f"truth {ch.mean():.1f} +- {ch.std():.1f} mm; flags {flags}; good with a true chamfer over 20 mm: "
          f"{sum(r[1] == 'good' and r[0] > 20 for r in rows)}; withers height {bh.mean():+.1f} mm signed, MAE "
          f"{np.abs(bh).mean():.1f}, within 2 sd {cover:.0%}")  # fmt: skip


def pablo_row(fitter: FrameFitter, seed: int, views: Sequence[str], verbose: bool = False) -> None:
    """The Pablo444 goat (:func:`goatlab.synth.gltf_goat.gltf_goat_cases`), one cold fit a frame:
    true chamfer (mm) against its surface with and without horns, flags, withers and hip height
    errors (mm) against :class:`goatlab.synth.gltf_goat.GoatHeights`."""
    from goatlab.fit.observation import observe
    from goatlab.io.errors import GoatlabInputError
    from goatlab.synth.gltf_goat import gltf_goat_cases, load_gltf_goat

    rows, refused = [], 0
    for case in gltf_goat_cases(load_gltf_goat(), seed, views):
        try:
            fit = fitter.fit(observe(case.view.frame))
        except GoatlabInputError as e:  # a refusal is a result here
            refused += 1
            print(f"  {case.name}: refused: {e}")
            continue
        m = fit.measurements
        row = (true_chamfer(fit.posed_vertices, fit.faces, case.view.gt_mesh),
               true_chamfer(fit.posed_vertices, fit.faces, case.gt_mesh_no_horns), fit.quality["flag"],
               m.body_height - 1000 * case.heights.withers_m, m.hip_height - 1000 * case.heights.hip_m)  # fmt: skip
        rows.append(row)
        if verbose:
            print(f"  {case.name}: chamfer {row[0]:.1f} mm (no horns {row[1]:.1f}), {row[2]}, withers {row[3]:+.1f} mm, "
                  f"hip {row[4]:+.1f} mm", flush=True)  # fmt: skip
    if not rows:
        return
    ch, ch_nh, bh, hh = (np.array([r[k] for r in rows]) for k in (0, 1, 3, 4))
    flags = {f: sum(r[2] == f for r in rows) for f in ("good", "poor", "failed")}
    print(f"pablo (Goat+motions by Pablo444, CC-BY 4.0, at 0.72 m withers; {len(rows)} frames, {refused} refused): "
          f"chamfer vs truth {ch.mean():.1f} +- {ch.std():.1f} mm, without horns {ch_nh.mean():.1f} +- {ch_nh.std():.1f} mm; "
          f"flags {flags}; good with a true chamfer over 20 mm: {sum(r[2] == 'good' and r[0] > 20 for r in rows)}; "
          f"withers height {bh.mean():+.1f} mm signed, MAE {np.abs(bh).mean():.1f}; hip height {hh.mean():+.1f} mm "
          f"signed, MAE {np.abs(hh).mean():.1f}")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--goats", type=int, default=3, help="in-family does (and does per breed: 1)")
    ap.add_argument("--frames", type=int, default=8, help="frames per sequence (the first is fitted cold)")
    ap.add_argument("--categories", nargs="+", default=list(CATEGORIES))
    ap.add_argument("--views", nargs="+", default=["side", "oblique"])
    ap.add_argument("--rows", nargs="+", default=["in-family", "breeds", "noise2", "foreign", "pablo"])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--model", type=Path, default=None, help="a model file (default: the shipped one)")
    ap.add_argument("--verbose", action="store_true", help="a line per sequence")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(machine_line())
    model = GoatModel.load(args.model)
    fitter = FrameFitter(model)
    rng = np.random.default_rng(args.seed)
    print(f"{args.frames} frames per sequence; views {', '.join(args.views)}; categories {', '.join(args.categories)}")
    for row in args.rows:
        t = time.perf_counter()
        if row in ("in-family", "noise2"):
            goats = sample_herd(args.goats, rng, model.data)
            sensor = NOISE2 if row == "noise2" else SensorParams()
            cases = single_view_cases(model.data, goats, args.categories, args.frames, rng, args.views, sensor=sensor)
            report(row, run_sequences(fitter, cases, args.verbose))
        elif row == "breeds":
            from goatlab.synth.breeds import BREEDS, sample_breed_herd

            goats = [g for b in BREEDS.values() for g in sample_breed_herd(b, 1, rng, model.data)]
            cases = single_view_cases(model.data, goats, args.categories, args.frames, rng, args.views)
            report(f"breeds ({', '.join(BREEDS)})", run_sequences(fitter, cases, args.verbose))
        elif row == "foreign":
            foreign_row(fitter, rng, args.views, args.verbose)
        elif row == "pablo":
            pablo_row(fitter, args.seed, args.views, args.verbose)
        else:
            raise SystemExit(f"unknown row {row!r}")
        print(f"  ({time.perf_counter() - t:.0f} s for the row)", flush=True)


if __name__ == "__main__":
    main()
