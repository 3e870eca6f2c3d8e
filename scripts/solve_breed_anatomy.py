"""Solve each breed's mean GoatAnatomy factors from its published means, and print the table for
``goatlab/synth/breeds.py``.

For each breed of :data:`goatlab.synth.breeds.BREEDS`, the factors of :data:`SOLVED_FACTORS` (within
:data:`FACTOR_BOUNDS`) are fitted by ``scipy.optimize.least_squares`` (finite differences) so that
:func:`breed_measures` of ``shape_goat(...)`` matches the published means. Residuals: each published
measure's error in units of its within-population SD, plus a weak prior ``0.1 (f - 1) / PRIOR_SD``
on every factor but size, which settles what the published measures leave open near the mean doe.
The prior is the same for every proportion (``PRIOR_SD`` 0.1; the rump's rise, an offset in units of
25 mm, 0.4), not the within-herd spreads ``ANATOMY_SD``: those are one cohort's, not the differences
between breeds, and with them the factor of the widest herd spread (chest width) took all of a
kid's smaller girth (a 9 cm chest under 17 cm hips); with an even prior depth and width share it.

The morph's surface projection costs ~1-2 s per doe; the unprojected morph ~0.05 s and measures
within a few mm of it. So the search runs on the unprojected doe, and a defect correction brings
the result to the projected one: the target is shifted by (projected - unprojected) measures at
the last solution, and the search repeats (3 rounds; the projected residual is printed).

Run from the repository root (about a minute on 2 cores)::

    .venv/bin/python scripts/solve_breed_anatomy.py          # breeds.py's table
    .venv/bin/python scripts/solve_breed_anatomy.py --wide   # the wide herd's new populations (wide_herd.py)
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Mapping

import numpy as np
from scipy.optimize import least_squares

from goatlab.model import DEFAULT_MODEL_PATH, load_model
from goatlab.model.model_file import ModelData
from goatlab.synth.breeds import BREEDS, FACTOR_BOUNDS, SOLVED_FACTORS, Breed, breed_measures
from goatlab.synth.herd import template_correspondence
from goatlab.synth.wide_herd import NEW_BREEDS
from goatlab.template.anatomy import GoatAnatomy
from goatlab.template.morph import Correspondence, shape_goat

PRIOR_WEIGHT = 0.1
PRIOR_SD = {k: 0.4 if k == "rump_rise" else 0.1 for k in SOLVED_FACTORS}
ROUNDS = 3
_SHORT = {"body_height": "WH", "hip_height": "HH", "body_length": "BL", "chest_girth": "CG", "chest_width": "CW",
          "hip_width": "HW", "chest_depth": "chest depth"}  # fmt: skip


@dataclasses.dataclass
class Solution:
    """A breed's solved factors and the projected mean doe's measures (mm): every one, and the published."""

    anatomy: GoatAnatomy
    measures: dict[str, float]
    achieved: dict[str, float]
    cost_s: float


def _anatomy(breed: Breed, x: np.ndarray) -> GoatAnatomy:
    """The breed's anatomy with the solved factors ``x`` (in :data:`SOLVED_FACTORS` order)."""
    return dataclasses.replace(breed.anatomy, **dict(zip(SOLVED_FACTORS, map(float, x))))


def solve_breed(model: ModelData, corr: Correspondence, breed: Breed) -> Solution:
    """Bounded least squares on the unprojected doe, corrected to the projected one (see the module)."""
    keys = list(breed.means_mm)
    target = np.array([breed.means_mm[k] for k in keys])
    sd = np.array([breed.sd_mm[k] for k in keys])
    prior_sd = np.array([PRIOR_SD[k] for k in SOLVED_FACTORS])
    prior_on = np.array([k != "size" for k in SOLVED_FACTORS])
    lo, hi = (np.array([FACTOR_BOUNDS[k][i] for k in SOLVED_FACTORS]) for i in (0, 1))

    def measures(x: np.ndarray, project: bool) -> np.ndarray:
        m = breed_measures(model, shape_goat(corr, _anatomy(breed, x), project=project))
        return np.array([m[k] for k in keys])

    def residual(x: np.ndarray, offset: np.ndarray) -> np.ndarray:
        prior = PRIOR_WEIGHT * (x - 1.0) / prior_sd
        return np.concatenate([(measures(x, False) + offset - target) / sd, prior[prior_on]])

    t0 = time.perf_counter()
    x = np.array([1.0] * len(SOLVED_FACTORS))
    x[0] = np.clip(breed.means_mm["body_height"] / 718.0, lo[0], hi[0])  # the mean doe's withers: 718 mm
    offset = np.zeros(len(keys))
    for _ in range(ROUNDS):
        x = least_squares(residual, x, bounds=(lo, hi), args=(offset,), diff_step=1e-3, x_scale=prior_sd).x
        projected = measures(x, True)
        offset = projected - measures(x, False)
    every = breed_measures(model, shape_goat(corr, _anatomy(breed, x)))
    return Solution(_anatomy(breed, x), every, dict(zip(keys, map(float, projected))),
                    time.perf_counter() - t0)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--wide", action="store_true", help="solve the wide herd's new populations (wide_herd.py)")
    args = parser.parse_args()
    breeds: Mapping[str, Breed] = NEW_BREEDS if args.wide else BREEDS
    model = load_model(DEFAULT_MODEL_PATH)
    corr = template_correspondence(model)
    solutions = {}
    for name, breed in breeds.items():
        sol = solve_breed(model, corr, breed)
        solutions[name] = sol
        rows = ", ".join(f"{k} {breed.means_mm[k]:.0f} -> {v:.1f} ({v - breed.means_mm[k]:+.1f}, "
                         f"{(v - breed.means_mm[k]) / breed.sd_mm[k]:+.2f} sd)" for k, v in sol.achieved.items())  # fmt: skip
        print(f"{name} ({sol.cost_s:.0f} s): {rows}")
        print("    all measures of the mean doe: " + ", ".join(f"{_SHORT[k]} {v:.0f}" for k, v in sol.measures.items()))
    where = "wide_herd.py" if args.wide else "breeds.py"
    print(f"\n# _SOLVED in goatlab/synth/{where} (residuals: achieved - published, mm)")
    for name, sol in solutions.items():
        args = ", ".join(f"{k}={v:.4f}" for k, v in dataclasses.asdict(sol.anatomy).items() if v != 1.0)
        res = ", ".join(f"{_SHORT[k]} {v - breeds[name].means_mm[k]:+.1f}" for k, v in sol.achieved.items())
        print(f'    "{name}": GoatAnatomy({args}),  # {res}')


if __name__ == "__main__":
    main()
