"""Measure the single-view model error that :data:`goatlab.fit.uncertainty.MODEL_ERROR_MM` holds.

Cold single-frame fits (standing, side and oblique cameras at 1.5-2.5 m, the sensor model's noise
and defects, under the population's prior) of does of the shipped space's training populations
(:func:`goatlab.synth.wide_herd.training_herd`, drawn with a calibration seed that no benchmark
uses). Prints each measure's RMS error (mm), the fits' median observed chamfer (the
``TYPICAL_CHAMFER_MM`` that the std grows past) and its 90th percentile, over the fits that fit
(observed chamfer within 1.5 times the median; the std of a worse one grows with its misfit): paste them into
``goatlab/fit/uncertainty.py`` after a change to the fit or the space.

    .venv/bin/python scripts/calibrate_model_error.py [--does 12] [--seed 9001]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable

import numpy as np
import torch

from goatlab.fit.observation import observe
from goatlab.fit.rgbd import FrameFitter
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, load_model
from goatlab.synth.wide_herd import training_herd
from goatlab.synth.single_view import single_view_cases


MISFIT_CUT = 1.5


def fit_errors(cases: Iterable, fit: Callable, label: Callable) -> tuple[np.ndarray, np.ndarray]:
    """Each synthetic case (with its ``gt_measurements``) fitted by ``fit(case)``, one line printed per
    case (``label(case)``): the (n, 6) measurement errors against the truth (mm, in
    :data:`MEASUREMENT_KEYS`' order) and the (n,) chamfers (mm); a case the fit refuses is said and
    left out."""
    errors, chamfers = [], []
    for case in cases:
        try:
            result = fit(case)
        except GoatlabInputError as e:
            print(f"{label(case)}: refused: {e}")
            continue
        truth = case.gt_measurements.as_dict()
        errors.append([result.measurements.as_dict()[k] - truth[k] for k in MEASUREMENT_KEYS])
        chamfers.append(result.metrics["chamfer"])
        print(f"{label(case)}: chamfer {chamfers[-1]:.1f} "
              + " ".join(f"{k} {e:+.1f}" for k, e in zip(MEASUREMENT_KEYS, errors[-1])), flush=True)  # fmt: skip
    return np.array(errors), np.array(chamfers)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--does", type=int, default=12)
    ap.add_argument("--seed", type=int, default=9001)
    ap.add_argument("--model", default=str(DEFAULT_MODEL_PATH))
    args = ap.parse_args()
    torch.set_num_threads(1)
    data = load_model(args.model)
    fitter = FrameFitter(GoatModel(data))
    rng = np.random.default_rng(args.seed)
    cases = single_view_cases(data, training_herd(args.does, args.seed, data), ["standing"], 1, rng)
    e, ch = fit_errors(cases, lambda case: fitter.fit(observe(case.frame)), lambda case: f"{case.goat_id} {case.view}")
    # The model error is what a fit that fits still misses: fits that fit worse than 1.5 times the
    # median chamfer are left out (a fit's std grows with its own misfit past TYPICAL_CHAMFER_MM).
    keep = ch <= MISFIT_CUT * np.median(ch)
    e, chamfers = e[keep], ch[keep]
    rms = np.sqrt((e**2).mean(axis=0))
    print(f"\n{len(e)} fits of {args.does} does (seed {args.seed}; {int((~keep).sum())} left out, chamfer over "
          f"{MISFIT_CUT} x the median)")  # fmt: skip
    print("MODEL_ERROR_MM = {" + ", ".join(f'"{k}": {r:.1f}' for k, r in zip(MEASUREMENT_KEYS, rms)) + "}")
    print(f"TYPICAL_CHAMFER_MM = {np.median(chamfers):.1f}  (90th percentile {np.percentile(chamfers, 90):.1f} mm)")


if __name__ == "__main__":
    main()
