"""The shape space: the old single-cohort (Saanen) space against the one learned from the wide herd.

Per K: compactness (cumulative explained variance), generalisation (leave one doe out, and on each
held-out set: whole body plans the space never saw, and training populations with unseen
deformation seeds; mean vertex error, mm) and specificity (random shapes to the nearest training
doe, mm); then the K chosen and the rule. The wide herd is drawn by ``goatlab.synth.wide_herd``
(rest meshes about 1.3 s a doe on one core: the time is printed); the old space is the one the
``saanen`` herd plan builds (``--old-model``, else built here: its herd's morphs are regenerated).

With ``--registration N``, what registration loses: N more does of the training populations, each
captured standing in the eight-camera corridor (the sensor model, TSDF fusion), registered as
``goatlab register`` does with the fused scan's landmarks (the shipped model), and a space learned
from the N registrations' rest meshes against one learned from the same does' true rest meshes:
the registrations' own error against the truth, and both spaces' held-out error per K.

    OMP_NUM_THREADS=1 python benchmarks/bench_shape_space.py [--herd 192] [--held-out 24] [--seed 0]
        [--max-k 48] [--old-model OLD.npz] [--cache DIR] [--registration N]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine_line  # noqa: E402

from goatlab.fit.shape_space import align_rigid, generalisation, reconstruction_error, specificity  # noqa: E402
from goatlab.model import DEFAULT_MODEL_PATH, ModelData, load_model  # noqa: E402
from goatlab.synth.herd import template_correspondence  # noqa: E402
from goatlab.synth.wide_herd import held_out_body_plans, held_out_deformations, training_herd  # noqa: E402
from goatlab.synth.wide_space import herd_rest_meshes, space_from_rest  # noqa: E402
from goatlab.template.anatomy import sample_herd  # noqa: E402
from goatlab.template.build import TemplateConfig, build_template  # noqa: E402
from goatlab.template.morph import shape_goat  # noqa: E402

GAIN_MM = 0.05  # the rule (an elbow): the first K after which one more component gains less than this on the held-out sets


def _cached(cache: Path | None, name: str, make) -> np.ndarray:
    """``make()`` (an array), stored under ``cache/name.npy`` and read back from there next time."""
    if cache is not None and (cache / f"{name}.npy").is_file():
        return np.load(cache / f"{name}.npy")
    value = make()
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        np.save(cache / f"{name}.npy", value)
    return value


def _rig(model: ModelData) -> ModelData:
    """The model with its rig template as ``v_template`` (the synthetic does' reference)."""
    return dataclasses.replace(model, v_template=model.rig_template.astype(np.float32))


def _curves(name: str, goats: np.ndarray, mean: np.ndarray, shapedirs: np.ndarray, total: float,
            held: dict[str, np.ndarray], k_max: int) -> dict[str, np.ndarray]:  # fmt: skip
    """Every curve of one space (NaN past its K), K = 1 .. k_max."""
    k = min(shapedirs.shape[2], k_max)
    pad = lambda a: np.concatenate([a[:k_max], np.full(max(0, k_max - len(a)), np.nan)])  # noqa: E731
    var = (shapedirs[:, :, :k].astype(np.float64) ** 2).sum(axis=(0, 1))  # per doe, m^2 (betas unit variance)
    out = {"compactness": pad(np.cumsum(var) / total), "loo": pad(generalisation(goats, k)),
           "specificity": pad(specificity(goats, mean, shapedirs[:, :, :k]))}  # fmt: skip
    for set_name, meshes in held.items():
        out[set_name] = pad(reconstruction_error(meshes, mean, shapedirs[:, :, :k], align=False))  # both in the model frame
    print(f"{name}: {len(goats)} does, {shapedirs.shape[2]} components")
    return out


def registered_rest(goats, rest: np.ndarray, model: ModelData, seed: int) -> np.ndarray:
    """(G, N, 3) metres: each doe's registration's rest mesh (eight-view corridor capture of her
    standing, fused, registered with the fused scan's landmarks under ``model``)."""
    import tempfile

    from goatlab.capture.sim.corridor import corridor_cameras
    from goatlab.fit.register import Scan, register_scan
    from goatlab.io.landmarks import read_landmarks
    from goatlab.io.meshes import load_mesh
    from goatlab.model import GoatModel
    from goatlab.synth.dataset import SynthConfig, write_frame_dir
    from goatlab.synth.sequences import sequence

    goat_model, out = GoatModel(model), []
    for i, (goat, r) in enumerate(zip(goats, rest)):
        rng = np.random.default_rng([seed, i])
        with tempfile.TemporaryDirectory() as tmp:
            capture = Path(tmp)
            write_frame_dir(capture, model, goat, r, next(iter(sequence("standing", 1, rng))), "standing", 0,
                            corridor_cameras(8, rng), SynthConfig(), rng)  # fmt: skip
            scan = Scan.from_geometry(load_mesh(capture / "scan.ply"), str(capture / "scan.ply"))
            reg = register_scan(scan, read_landmarks(capture / "scan.landmarks.json"), goat_model)
        out.append(reg.rest_vertices)
        print(f"  registered {goat.goat_id}: chamfer {reg.metrics['chamfer']:.2f} mm, rest error "
              f"{1000 * np.linalg.norm(reg.rest_vertices - r, axis=1).mean():.2f} mm", flush=True)  # fmt: skip
    return np.stack(out)


def registration_loss(n: int, seed: int, rig: ModelData, held: dict[str, np.ndarray], cache: Path | None) -> None:
    """Print what learning from registrations loses against learning from the true rest meshes."""
    goats = training_herd(n, seed + 1, rig)
    truth = _cached(cache, f"reg_truth_{n}_{seed}", lambda: herd_rest_meshes(goats, rig))
    t0 = time.perf_counter()
    shipped = load_model(DEFAULT_MODEL_PATH)
    registered = _cached(cache, f"reg_rest_{n}_{seed}", lambda: registered_rest(goats, truth, shipped, seed))
    err = 1000 * np.linalg.norm(registered - truth, axis=2).mean(axis=1)
    aligned = np.stack([align_rigid(r[None], t)[0] for r, t in zip(registered, truth)])
    err_aligned = 1000 * np.linalg.norm(aligned - truth, axis=2).mean(axis=1)
    print(f"\nregistration: {n} does in {time.perf_counter() - t0:.0f} s; their rest meshes against the truth "
          f"{err.mean():.2f} +- {err.std():.2f} mm mean vertex error (max {err.max():.2f}), rigidly aligned "
          f"{err_aligned.mean():.2f} mm")  # fmt: skip
    # Each set in one frame without the truth's help: centred fore-aft and sideways, on the floor (a
    # registration's rest pose sits millimetres off the generator's frame).
    def standard(meshes: np.ndarray) -> np.ndarray:
        out = meshes - np.concatenate([meshes[:, :, :2].mean(axis=1), meshes[:, :, 2:].min(axis=1)], axis=1)[:, None]
        return out

    held_std = {k: standard(v) for k, v in held.items()}
    spaces = {}
    for name, meshes in (("true rest meshes", truth), ("registrations", registered)):
        model, learned = space_from_rest(rig, standard(meshes), goats, n - 1, seed)
        spaces[name] = {k: reconstruction_error(v, model.v_template.astype(np.float64), model.shapedirs, align=False)
                        for k, v in held_std.items()}  # fmt: skip
    print(f"K | {' | '.join(f'{s} {h}' for h in held for s in ('truth', 'registered'))}   (mm, held-out mean vertex error)")
    for k in range(n - 1):
        cells = [f"{spaces[s][h][k]:.2f}" for h in held for s in ("true rest meshes", "registrations")]
        print(f"{k + 1} | " + " | ".join(cells))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--herd", type=int, default=192)
    parser.add_argument("--held-out", type=int, default=24, help="does in each held-out set")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-k", type=int, default=48)
    parser.add_argument("--old-model", type=Path, default=None, help="the saanen-plan model (default: built here)")
    parser.add_argument("--cache", type=Path, default=None, help="keep the drawn rest meshes here between runs")
    parser.add_argument("--registration", type=int, default=0, metavar="N",
                        help="also register N does' corridor scans and learn a space from them")
    args = parser.parse_args()
    print(machine_line())
    rig = _rig(load_model(DEFAULT_MODEL_PATH))
    sets = {"held_body_plans": held_out_body_plans, "held_deformations": held_out_deformations}
    t0 = time.perf_counter()
    train_goats = training_herd(args.herd, args.seed, rig)
    rest = _cached(args.cache, f"train_{args.herd}_{args.seed}", lambda: herd_rest_meshes(train_goats, rig))
    held = {k: _cached(args.cache, f"{k}_{args.held_out}_{args.seed}",
                       lambda f=f: herd_rest_meshes(f(args.held_out, args.seed, rig), rig)) for k, f in sets.items()}  # fmt: skip
    n = len(rest) + sum(len(v) for v in held.values())
    print(f"wide herd: {len(rest)} training does, held out {', '.join(f'{k} {len(v)}' for k, v in held.items())}; "
          f"drawn and meshed in {time.perf_counter() - t0:.0f} s ({n} does; cached runs read them back)")  # fmt: skip

    new, learned = space_from_rest(rig, rest, train_goats, args.max_k, args.seed)
    total_new = float(((learned.goats - learned.goats.mean(0)) ** 2).sum()) / len(learned.goats)
    curves = {"new": _curves("new (wide herd)", learned.goats, learned.goats.mean(0), new.shapedirs, total_new, held,
                             args.max_k)}  # fmt: skip

    old = load_model(args.old_model) if args.old_model else build_template(TemplateConfig(herd_plan="saanen"))
    corr = template_correspondence(old)
    old_goats = _cached(args.cache, f"old_herd_{args.seed}", lambda: np.stack(
        [shape_goat(corr, an) for an in sample_herd(120, np.random.default_rng(args.seed))]))
    mean_old = old.v_template.astype(np.float64)
    total_old = float(((old_goats - mean_old) ** 2).sum()) / len(old_goats)  # uncentred: the old PCA's own
    curves["old"] = _curves("old (Saanen cohort, about the template)", old_goats, mean_old, old.shapedirs,
                            total_old, held, args.max_k)  # fmt: skip

    cols = ("compactness", "loo", "held_body_plans", "held_deformations", "specificity")
    print("\nK | " + " | ".join(f"{v} {c}" for c in cols for v in ("old", "new")) + "   (compactness fraction; others mm)")
    for k in range(args.max_k):
        row = []
        for c in cols:
            for v in ("old", "new"):
                x = curves[v][c][k]
                row.append("-" if np.isnan(x) else f"{x:.3f}" if c == "compactness" else f"{x:.2f}")
        print(f"{k + 1} | " + " | ".join(row))
    held_mean = np.nanmean([curves["new"]["held_body_plans"], curves["new"]["held_deformations"]], axis=0)
    gain = held_mean[:-1] - held_mean[1:]
    small = np.flatnonzero(gain < GAIN_MM)
    chosen = int(small[0]) + 1 if len(small) else args.max_k
    print(f"\nchosen K = {chosen}: the first K after which one more component lowers the mean held-out error by "
          f"less than {GAIN_MM} mm (mean held-out {held_mean[chosen - 1]:.2f} mm; {held_mean[-1]:.2f} mm at K = "
          f"{args.max_k}); specificity there {curves['new']['specificity'][chosen - 1]:.2f} mm, "
          f"compactness {curves['new']['compactness'][chosen - 1]:.3f}; shipped K = {TemplateConfig().components}")  # fmt: skip
    if args.registration:
        registration_loss(args.registration, args.seed, rig, held, args.cache)
    k_old = old.num_betas
    for c in cols:
        print(f"  {c}: old {curves['old'][c][k_old - 1]:.3f} (its K = {k_old}), new {curves['new'][c][k_old - 1]:.3f} "
              f"(K = {k_old}), {curves['new'][c][chosen - 1]:.3f} (K = {chosen})")  # fmt: skip

if __name__ == "__main__":
    main()
