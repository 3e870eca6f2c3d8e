"""Breed priors: cold single-frame fits of does of the other breeds' body plans (goatlab/synth/breeds.py,
none of which the shipped Saanen space was learned from), each fitted twice, under the population's
shape prior and under her breed's (``fit-rgbd --breed``), side camera at 1.5-2.5 m.

Prints per prior and measure the MAE and mean signed error (mm), the mean MAE, and per breed the
chest girth MAE. The breed priors come from the model file (default: the shipped one).

    python benchmarks/bench_breed_prior.py [--does 2] [--seed 100] [--model M.npz]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from goatlab.fit.observation import observe
from goatlab.fit.rgbd import FrameFitter
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, load_model
from goatlab.synth.breeds import BREEDS, sample_breed_herd
from goatlab.synth.single_view import single_view_cases

SHORT = {"body_length": "BL", "body_height": "BH", "hip_height": "HH", "chest_width": "CW", "hip_width": "HW",
         "chest_girth": "CG"}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--does", type=int, default=2, help="does of each breed")
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--model", default=str(DEFAULT_MODEL_PATH))
    args = parser.parse_args()
    torch.set_num_threads(1)
    data = load_model(args.model)
    breeds = [b for b in BREEDS if b in data.breeds]
    errors: dict[str, list[tuple[str, dict[str, float]]]] = {"population": [], "breed": []}
    for i, name in enumerate(breeds):
        rng = np.random.default_rng(args.seed + i)
        does = sample_breed_herd(BREEDS[name], args.does, rng, data)
        for case in single_view_cases(data, does, ["standing"], 1, rng, views=["side"]):
            truth = case.gt_measurements.as_dict()
            for label, breed in (("population", None), ("breed", name)):
                fit = FrameFitter(GoatModel(data, breed=breed)).fit(observe(case.frame))
                err = {k: v - truth[k] for k, v in fit.measurements.as_dict().items()}
                errors[label].append((name, err))
                print(f"{case.goat_id} {label:<10} {fit.quality['flag']:<6} "
                      + " ".join(f"{SHORT[k]} {e:+6.1f}" for k, e in err.items()), flush=True)  # fmt: skip
    print(f"\n| prior | fits | {' | '.join(SHORT[k] for k in MEASUREMENT_KEYS)} | mean MAE |")
    print("|---|---|" + "---|" * (len(MEASUREMENT_KEYS) + 1))
    for label, rows in errors.items():
        mae = {k: np.mean([abs(e[k]) for _, e in rows]) for k in MEASUREMENT_KEYS}
        bias = {k: np.mean([e[k] for _, e in rows]) for k in MEASUREMENT_KEYS}
        cells = " | ".join(f"{mae[k]:.1f} ({bias[k]:+.1f})" for k in MEASUREMENT_KEYS)
        print(f"| {label} | {len(rows)} | {cells} | {np.mean(list(mae.values())):.1f} |")
    print("\nchest girth MAE by breed (mm): population / breed")
    for name in breeds:
        pop, own = ([abs(e["chest_girth"]) for b, e in errors[label] if b == name] for label in errors)
        print(f"  {name:<14} {np.mean(pop):6.1f} / {np.mean(own):6.1f}")


if __name__ == "__main__":
    main()
