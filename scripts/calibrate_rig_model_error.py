"""Measure the rigs' model error that :data:`goatlab.fit.uncertainty.RIG_MODEL_ERROR_MM` holds.

Cold single-frame fits (standing and walking, the sensor model's noise and defects, under the
population's prior) of does of the shipped space's training populations
(:func:`goatlab.synth.wide_herd.training_herd`, drawn with a calibration seed that no benchmark
uses), each seen by every rig set-up of :data:`goatlab.fit.placement.RIG_SETUPS` in the same pose
(:func:`goatlab.synth.rig_views.matched_rig_cases`) and fitted in the rig's world. Prints per set-up
each measure's RMS error (mm) over the fits that fit (observed chamfer within 1.5 times the set-up's
median, as ``scripts/calibrate_model_error.py`` keeps them), each error divided by the fit's misfit
factor (``max(1, chamfer / TYPICAL_CHAMFER_MM)``, by which the fit's std grows the model error), and
the table to paste into ``goatlab/fit/uncertainty.py`` after a change to the fit or the space.

    nice -n 10 .venv/bin/python scripts/calibrate_rig_model_error.py [--does 6] [--seed 9002] [--setups ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from goatlab.fit.placement import RIG_SETUPS
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.rig_observation import observe_rig
from goatlab.fit.uncertainty import TYPICAL_CHAMFER_MM
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, load_model
from goatlab.synth.rig_views import matched_rig_cases
from goatlab.synth.wide_herd import training_herd

sys.path.insert(0, str(Path(__file__).parent))
from calibrate_model_error import MISFIT_CUT, fit_errors  # noqa: E402  (the single view's, the same rule)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--does", type=int, default=6)
    ap.add_argument("--seed", type=int, default=9002)
    ap.add_argument("--setups", nargs="+", default=list(RIG_SETUPS), choices=list(RIG_SETUPS))
    ap.add_argument("--model", default=str(DEFAULT_MODEL_PATH))
    args = ap.parse_args()
    torch.set_num_threads(1)
    data = load_model(args.model)
    fitter = FrameFitter(GoatModel(data))
    goats = training_herd(args.does, args.seed, data)
    table = {}
    for setup in args.setups:
        cases = matched_rig_cases(data, goats, ["standing", "walking"], setup, args.seed)
        e, ch = fit_errors(cases, lambda case: fitter.fit(observe_rig(case.frame)),
                           lambda case: f"{setup} {case.goat_id} {case.category}")
        keep = ch <= MISFIT_CUT * np.median(ch)
        misfit = np.maximum(1.0, ch / TYPICAL_CHAMFER_MM)[:, None]  # what the std multiplies the model error by
        rms = np.sqrt(((e / misfit)[keep] ** 2).mean(axis=0))
        table[setup] = rms
        print(f"{setup}: {int(keep.sum())} fits of {args.does} does (seed {args.seed}; {int((~keep).sum())} left "
              f"out); observed chamfer median {np.median(ch[keep]):.1f} mm", flush=True)  # fmt: skip
    print("\nRIG_MODEL_ERROR_MM: dict[str, dict[str, float]] = {")
    for setup, rms in table.items():
        print(f'    "{setup}": {{' + ", ".join(f'"{k}": {r:.1f}' for k, r in zip(MEASUREMENT_KEYS, rms)) + "},")
    print("}")


if __name__ == "__main__":
    main()
