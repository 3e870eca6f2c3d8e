"""Shape knowledge for every goat: cold single-frame fits of goats inside and outside the shape space,
each under three kinds of shape prior.

For each test goat the benchmark first makes what a farm would have from earlier visits, then fits
a new frame of her (a cold side and a cold oblique frame, 1.5-2.5 m, the sensor model's noise and
defects, fences in view, found in the depth alone as ``goatlab fit-rgbd`` does):

- **population**: the space's own prior (every training population);
- **breed**: her population's prior (``--breed``), where the model holds one;
- **goat, registration**: her own prior from a herd file holding her registration (an eight-view
  corridor capture of her standing, fused, ``register`` with the scan's landmarks), as
  ``fit-rgbd --herd DB --goat ID`` reads it;
- **goat, sequences**: her own prior from a herd file holding an earlier single-view sequence of
  her (three walking frames from the side, tracked, one shape fitted to them).

Rows: ``in-family`` (does of the training populations, new draws), ``body-plans`` (held-out body
plans: populations and factor combinations the space never saw), ``deformations`` (training
populations with held-out deformation seeds), ``noise2`` (in-family does through a second sensor
model: twice the noise, wider invalid edge bands, more missing-depth blobs), ``pablo`` (a rigged,
animated adult goat nobody here made, "Goat+motions" by Pablo444, CC-BY 4.0, scaled to a doe's
withers height, posed by its own walk and idle animations; its truth is its surface and heights).

Per row and prior it prints, per measure, the MAE and mean signed error in mm and in % of the
measure and the share of fits within 2 of their own standard deviations; the true chamfer (mm);
the flags and how many fits with a true chamfer over 20 mm were flagged good.

    .venv/bin/python benchmarks/bench_shape.py [--goats 3] [--rows in-family body-plans ...] [--model M.npz]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from goatlab.capture.frames import RGBDFrame
from goatlab.capture.sim.corridor import corridor_cameras
from goatlab.capture.sim.sensor import SensorParams
from goatlab.fit.fit_dir import FitSource
from goatlab.fit.joint import Keyframes, fit_sequence_shape
from goatlab.fit.observation import observe
from goatlab.fit.register import Scan, register_scan
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.sequence import fit_frames
from goatlab.herd.fits import record_from_fit_dir
from goatlab.herd.goat_prior import goat_prior
from goatlab.herd.records import HerdDB
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import read_landmarks
from goatlab.io.meshes import load_mesh
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, ModelData, load_model
from goatlab.synth import wide_herd
from goatlab.synth.dataset import SynthConfig, write_frame_dir
from goatlab.synth.herd import SyntheticGoat, rest_mesh, template_correspondence
from goatlab.synth.sequences import sequence
from goatlab.synth.single_view import DISTANCES_M, render_case, single_view_camera

sys.path.insert(0, str(Path(__file__).parent))
from bench_rgbd import NOISE2, SHORT, Sample, true_chamfer  # noqa: E402
from common import machine_line  # noqa: E402

PRIORS = ("population", "breed", "goat, registration", "goat, sequences")
VIEWS = ("side", "oblique")


@dataclasses.dataclass
class TestGoat:
    """A goat of a row: her rest surface (N, 3) metres on the model's topology and her population."""

    goat: SyntheticGoat
    population: str
    rest: np.ndarray


def registration_visit(data: ModelData, test: TestGoat, work: Path, rng: np.random.Generator) -> Path:
    """Her corridor visit: eight views of her standing, fused, registered with the scan's landmarks
    under the population's prior; the fit folder."""
    frame = next(iter(sequence("standing", 1, rng)))
    capture = work / "corridor"
    write_frame_dir(capture, data, test.goat, test.rest, frame, "standing", 0, corridor_cameras(8, rng),
                    SynthConfig(), rng)  # fmt: skip
    scan = Scan.from_geometry(load_mesh(capture / "scan.ply"), str(capture / "scan.ply"))
    reg = register_scan(scan, read_landmarks(capture / "scan.landmarks.json"), GoatModel(data))
    return reg.write(work / "registration", FitSource(str(capture / "scan.ply"), test.goat.goat_id, None))


def sequence_visit(fitter: FrameFitter, frames: Sequence[RGBDFrame], goat_id: str, work: Path) -> Path:
    """Her earlier single-view visit: ``frames`` tracked, one shape fitted to them; the fit folder of
    the keyframe that shape fits best."""
    keyframes = Keyframes()
    for _ in fit_frames(((str(i), f) for i, f in enumerate(frames)), fitter, keyframes=keyframes):
        pass
    if len(keyframes) >= 2:
        _, fit = fit_sequence_shape(fitter, keyframes.items).best()
    else:
        fit = fitter.fit(observe(frames[0]))
    return fit.write(work / "sequence", FitSource("walk", goat_id, None))


def walk_frames(data: ModelData, test: TestGoat, rng: np.random.Generator) -> list[RGBDFrame]:
    """Three walking frames of a synthetic goat from the side."""
    cam = single_view_camera("side", float(rng.uniform(*DISTANCES_M)), rng)
    return [render_case(data, test.goat, test.rest, posed, "walking", "side", cam, rng).frame
            for posed in sequence("walking", 3, rng)]  # fmt: skip


def herd_with(record_dir: Path, goat_id: str, command: str, path: Path) -> Path:
    """A herd file holding one record: the fit folder ``record_dir`` of ``goat_id``."""
    with HerdDB(path) as db:
        db.add(record_from_fit_dir(record_dir, goat_id, str(record_dir), command, "2026-06-01"))
    return path


def goat_model(data: ModelData, herd: Path, goat_id: str) -> GoatModel:
    """The model under her own prior from ``herd`` (the population's, with a note, if none is usable)."""
    built = goat_prior(herd, goat_id, data, when="2026-07-01")
    if not built.from_herd:
        print(f"  {goat_id}: {built.note()}")
    return GoatModel(data, shape_prior=built.prior)


def prior_models(data: ModelData, test: TestGoat, fitter: FrameFitter, work: Path,
                 rng: np.random.Generator) -> dict[str, GoatModel]:  # fmt: skip
    """Each prior's model for this goat (the breed's only where the model holds one)."""
    models = {"population": GoatModel(data)}
    if test.population in data.breeds:
        models["breed"] = GoatModel(data, breed=test.population)
    goat_id = test.goat.goat_id
    registration = registration_visit(data, test, work, rng)
    models["goat, registration"] = goat_model(
        data, herd_with(registration, goat_id, "register", work / "herd_registration.sqlite"), goat_id)
    walk = sequence_visit(fitter, walk_frames(data, test, rng), goat_id, work)
    models["goat, sequences"] = goat_model(data, herd_with(walk, goat_id, "fit-rgbd", work / "herd_sequence.sqlite"),
                                           goat_id)  # fmt: skip
    return models


def fit_case(model: GoatModel, frame, truth: dict[str, float], gt_mesh) -> Sample | None:
    """A cold fit of ``frame`` under ``model``'s prior, scored against the truth (None: refused)."""
    t = time.perf_counter()
    try:
        fit = FrameFitter(model).fit(observe(frame))
    except GoatlabInputError as e:
        print(f"    refused: {e}")
        return None
    values = fit.measurements.as_dict()
    return Sample({k: values[k] - truth[k] for k in truth}, truth, dict(fit.std),
               true_chamfer(fit.posed_vertices, fit.faces, gt_mesh), fit.quality["flag"], time.perf_counter() - t)  # fmt: skip


def synthetic_row(data: ModelData, goats: Sequence[TestGoat], sensor: SensorParams, seed: int,
                  results: dict[str, list[Sample]]) -> None:  # fmt: skip
    """Fit each goat's test frames under each prior, adding to ``results`` (prior -> fits)."""
    fitter = FrameFitter(GoatModel(data))
    for i, test in enumerate(goats):
        rng = np.random.default_rng(seed + i)
        with tempfile.TemporaryDirectory() as tmp:
            models = prior_models(data, test, fitter, Path(tmp), rng)
        for view in VIEWS:
            cam = single_view_camera(view, float(rng.uniform(*DISTANCES_M)), rng)
            posed = next(iter(sequence("standing", 1, rng)))
            case = render_case(data, test.goat, test.rest, posed, "standing", view, cam, rng, sensor)
            truth = case.gt_measurements.as_dict()
            for label, model in models.items():
                fit = fit_case(model, case.frame, truth, case.gt_mesh)
                if fit is not None:
                    results[label].append(fit)
                    print(f"  {test.goat.goat_id} {view:<7} {label:<19} {fit.flag:<6} chamfer {fit.chamfer:5.1f} "
                          + " ".join(f"{SHORT[k]} {fit.err[k]:+6.1f}" for k in fit.err), flush=True)  # fmt: skip


def pablo_row(data: ModelData, seed: int, results: dict[str, list[Sample]]) -> None:
    """The Pablo444 goat: an earlier visit of three walk frames from the side gives her own prior
    (she has no corridor registration: no one clicked her landmarks); then her idle frames from the
    side and obliquely, cold, under the population's prior and her own. Scored on what she has: the
    surface without the horns (the model has none) and the withers and hip heights."""
    from goatlab.synth.gltf_goat import gltf_goat_cases, load_gltf_goat

    goat = load_gltf_goat()
    fitter = FrameFitter(GoatModel(data))
    earlier = [c.view.frame for c in gltf_goat_cases(goat, seed, ("side",), {"walk": (0.1, 0.4, 0.7)})]
    with tempfile.TemporaryDirectory() as tmp:
        walk = sequence_visit(fitter, earlier, "pablo", Path(tmp))
        models = {"population": GoatModel(data),
                  "goat, sequences": goat_model(data, herd_with(walk, "pablo", "fit-rgbd", Path(tmp) / "herd.sqlite"),
                                                "pablo")}  # fmt: skip
    truth = {"body_height": 1000 * goat.heights.withers_m, "hip_height": 1000 * goat.heights.hip_m}
    for case in gltf_goat_cases(goat, seed + 1, VIEWS, {"idle": (0.0, 0.5), "walk": (0.25,)}):
        for label, model in models.items():
            fit = fit_case(model, case.view.frame, truth, case.gt_mesh_no_horns)
            if fit is not None:
                results[label].append(fit)
                print(f"  {case.name:<24} {label:<19} {fit.flag:<6} chamfer {fit.chamfer:5.1f} "
                      + " ".join(f"{SHORT[k]} {fit.err[k]:+6.1f}" for k in fit.err), flush=True)  # fmt: skip


def print_row(name: str, results: dict[str, list[Sample]]) -> None:
    """The row's table: per prior, per measure MAE (signed) mm, MAE % (signed %), within 2 sd."""
    keys = [k for k in MEASUREMENT_KEYS if any(k in f.err for fits in results.values() for f in fits)]
    print(f"\n{name}")
    print(f"| prior | fits | chamfer | {' | '.join(SHORT[k] for k in keys)} | mean MAE | flags (good over 20 mm) |")
    print("|---|---|---|" + "---|" * (len(keys) + 2))
    for label, fits in results.items():
        if not fits:
            continue
        cells, maes = [], []
        for k in keys:
            e = np.array([f.err[k] for f in fits])
            t = np.array([f.truth[k] for f in fits])
            sd = np.array([f.std.get(k, np.nan) for f in fits])
            cover = np.mean(np.abs(e) <= 2 * sd) if np.isfinite(sd).all() else float("nan")
            maes.append(np.abs(e).mean())
            cells.append(f"{np.abs(e).mean():.1f} ({e.mean():+.1f}) {100 * np.mean(np.abs(e) / t):.1f} % "
                         f"({100 * np.mean(e / t):+.1f} %) {100 * cover:.0f} %")  # fmt: skip
        flags = {f: sum(x.flag == f for x in fits) for f in ("good", "poor", "failed")}
        wrong = sum(x.flag == "good" and x.chamfer > 20.0 for x in fits)
        ch = np.array([f.chamfer for f in fits])
        print(f"| {label} | {len(fits)} | {ch.mean():.1f} | {' | '.join(cells)} | {np.mean(maes):.1f} | "
              f"{flags['good']}/{flags['poor']}/{flags['failed']} ({wrong}) |")  # fmt: skip
    s = [f.seconds for fits in results.values() for f in fits]
    print(f"(cells: MAE (mean signed) mm, MAE % (signed %), within 2 sd; {np.median(s):.1f} s a cold fit, median)")


def test_goats(row: str, data: ModelData, n: int, seed: int) -> list[TestGoat]:
    """The row's goats with their rest surfaces."""
    draw = {"in-family": wide_herd.training_herd, "noise2": wide_herd.training_herd,
            "body-plans": wide_herd.held_out_body_plans, "deformations": wide_herd.held_out_deformations}[row]
    corr = template_correspondence(data)
    # A held-out factor combination ("<population>/<combination>") takes her population's breed prior.
    return [TestGoat(g, g.population.split("/")[0], rest_mesh(g, data, corr)) for g in draw(n, seed, data)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--goats", type=int, default=3, help="test goats per synthetic row")
    ap.add_argument("--rows", nargs="+", default=["in-family", "body-plans", "deformations", "noise2", "pablo"])
    ap.add_argument("--seed", type=int, default=500)
    ap.add_argument("--model", default=None, help="a model file (default: the shipped one)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(machine_line())
    data = load_model(args.model or DEFAULT_MODEL_PATH)
    print(f"model: {data.num_betas} shape components; breed priors: {', '.join(data.breeds) or 'none'}")
    for j, row in enumerate(args.rows):
        t = time.perf_counter()
        results: dict[str, list[Sample]] = {p: [] for p in PRIORS}
        if row == "pablo":
            pablo_row(data, args.seed + 1000 * j, results)
        else:
            sensor = NOISE2 if row == "noise2" else SensorParams()
            synthetic_row(data, test_goats(row, data, args.goats, args.seed + 1000 * j), sensor,
                          args.seed + 1000 * j, results)  # fmt: skip
        print_row(row, results)
        print(f"({time.perf_counter() - t:.0f} s for the row)", flush=True)


if __name__ == "__main__":
    main()
