"""The shape space: the old single-cohort (Saanen) space against the one learned from the wide herd.

Per K: compactness (cumulative explained variance), generalisation (leave one doe out, and on each
held-out set: whole body plans the space never saw, and training populations with unseen
deformation seeds; mean vertex error, mm) and specificity (random shapes to the nearest training
doe, mm); then the K chosen and the rule. The wide herd is drawn by ``goatlab.synth.wide_herd``
(rest meshes about 1.3 s a doe on one core: the time is printed); the old space is the one the
``saanen`` herd plan builds (``--old-model``, else built here: its herd's morphs are regenerated).

    OMP_NUM_THREADS=1 python benchmarks/bench_shape_space.py [--herd 192] [--held-out 24] [--seed 0]
        [--max-k 48] [--old-model OLD.npz] [--cache DIR]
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

from goatlab.fit.shape_space import generalisation, reconstruction_error, specificity  # noqa: E402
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--herd", type=int, default=192)
    parser.add_argument("--held-out", type=int, default=24, help="does in each held-out set")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-k", type=int, default=48)
    parser.add_argument("--old-model", type=Path, default=None, help="the saanen-plan model (default: built here)")
    parser.add_argument("--cache", type=Path, default=None, help="keep the drawn rest meshes here between runs")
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
    k_old = old.num_betas
    for c in cols:
        print(f"  {c}: old {curves['old'][c][k_old - 1]:.3f} (its K = {k_old}), new {curves['new'][c][k_old - 1]:.3f} "
              f"(K = {k_old}), {curves['new'][c][chosen - 1]:.3f} (K = {chosen})")  # fmt: skip

if __name__ == "__main__":
    main()
