"""The fitting core's small rules, each checked on its own: the Laplace standard deviation of the
measurements against finite differences, the quality bands; and smoke tests of the commands that
the other tests do not run (demo, pictures, template --help, register of a dataset)."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil

import numpy as np
import pytest
import torch

from goatlab.cli import main
from goatlab.fit.losses import Pairs
from goatlab.fit.optimise import FitParams
from goatlab.fit.quality import FRAME_BANDS, REGISTRATION_BANDS, Band, grade
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.uncertainty import MODEL_ERROR_MM, TYPICAL_CHAMFER_MM
from goatlab.fit.stages import REGISTRATION_STAGES, write_stage_file
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model import GoatModel

from conftest import REPO

FRAME = REPO / "sample_data" / "synth" / "goat_000" / "standing_00"


# --- the Laplace standard deviation -------------------------------------------------------------

class _Terms:
    """What measurement_std reads of a fit's terms: the observed points matched to model vertices."""

    def __init__(self, s2m: Pairs) -> None:
        self.s2m = s2m


def test_laplace_measurement_std_matches_finite_differences() -> None:
    """The std comes from the forward-mode Jacobian of the point-to-plane residuals over (betas, log
    scale); the same formula with a central-difference Jacobian gives the same numbers."""
    model = GoatModel.load(dtype=torch.float64)
    fitter = FrameFitter(model)
    k = model.num_betas
    params = FitParams.zeros(model)
    params.transl[:] = torch.tensor([0.1, -0.1, 2.0], dtype=torch.float64)
    params.betas[:] = torch.linspace(-0.5, 0.5, k, dtype=torch.float64)
    pose, transl = params.full_pose(), params.transl
    out = fitter.goat(params.betas, pose, transl, params.scale())
    rng = np.random.default_rng(0)
    ids = rng.choice(out.vertices.shape[1], 300, replace=False)
    normal = out.normals[0, ids]
    target = out.vertices[0, ids] + normal * torch.as_tensor(rng.normal(0, 0.004, (300, 1)))  # 4 mm of noise
    terms = _Terms(Pairs(ids, target, normal))
    std = fitter.measurement_std([(params, terms)], chamfer_mm=TYPICAL_CHAMFER_MM)

    def residuals(theta: np.ndarray) -> np.ndarray:
        t = torch.as_tensor(theta)
        v = fitter.goat(t[None, :k], pose, transl, t[k:].exp()[None]).vertices[0, ids]
        return ((v - target) * normal).sum(dim=1).numpy()

    theta = np.r_[params.betas[0].numpy(), params.log_scale[0].numpy()]
    h = 1e-6
    jac = np.stack([(residuals(theta + h * e) - residuals(theta - h * e)) / (2 * h) for e in np.eye(k + 1)], axis=1)
    noise = np.sqrt((residuals(theta) ** 2).mean())
    cov = np.linalg.inv(jac.T @ jac / noise**2 + np.diag(np.r_[np.ones(k), 1 / 0.05**2]))
    dm = fitter.measurement_jacobian()
    for i, key in enumerate(MEASUREMENT_KEYS):
        expected = math.sqrt(dm[i] @ cov @ dm[i] + MODEL_ERROR_MM[key] ** 2)
        assert std[key] == pytest.approx(expected, rel=1e-4), key
        assert std[key] > MODEL_ERROR_MM[key]  # the posterior adds to the model error
    # A fit that left twice the typical residual has twice the model error: an inexpressible goat
    # says so in its std.
    poor = fitter.measurement_std([(params, terms)], chamfer_mm=2 * TYPICAL_CHAMFER_MM)
    for i, key in enumerate(MEASUREMENT_KEYS):
        expected = math.sqrt(dm[i] @ cov @ dm[i] + (2 * MODEL_ERROR_MM[key]) ** 2)
        assert poor[key] == pytest.approx(expected, rel=1e-4), key
    # Two frames of the same shape: the posterior's information adds up (the model error stays).
    both = fitter.measurement_std([(params, terms), (params, terms)], chamfer_mm=TYPICAL_CHAMFER_MM)
    cov2 = np.linalg.inv(2 * jac.T @ jac / noise**2 + np.diag(np.r_[np.ones(k), 1 / 0.05**2]))
    for i, key in enumerate(MEASUREMENT_KEYS):
        assert both[key] == pytest.approx(math.sqrt(dm[i] @ cov2 @ dm[i] + MODEL_ERROR_MM[key] ** 2), rel=1e-4), key


# --- quality bands ------------------------------------------------------------------------------

def test_quality_bands() -> None:
    assert grade({"chamfer": 5.0, "landmark_rms": 10.0, "coverage_20mm": 0.97}, REGISTRATION_BANDS) == \
        {"flag": "good", "reasons": []}  # fmt: skip
    poor = grade({"chamfer": 12.0, "landmark_rms": 10.0, "coverage_20mm": 0.85}, REGISTRATION_BANDS)
    assert poor["flag"] == "poor" and len(poor["reasons"]) == 2 and "chamfer 12.0 mm > 10" in poor["reasons"][0]
    assert grade({"chamfer": 25.0, "coverage_20mm": 0.95}, REGISTRATION_BANDS)["flag"] == "failed"
    assert grade({"chamfer": 5.0, "coverage_20mm": 0.6}, REGISTRATION_BANDS)["flag"] == "failed"  # higher is better
    assert grade({"chamfer": 5.0, "landmark_rms": 99.0}, REGISTRATION_BANDS)["flag"] == "poor"  # never fails alone
    # A frame: IoU judged when computed (cold fits), skipped when not (tracked frames); NaN is not beyond.
    assert grade({"chamfer": 7.0}, FRAME_BANDS)["flag"] == "good"
    assert grade({"chamfer": 7.0, "silhouette_iou": 0.6}, FRAME_BANDS)["flag"] == "poor"
    assert grade({"chamfer": 7.0, "silhouette_iou": 0.4}, FRAME_BANDS)["flag"] == "failed"
    assert grade({"chamfer": float("nan")}, FRAME_BANDS)["flag"] == "good"
    assert Band(1.0, higher_is_better=True).beyond(0.5, 1.0) and not Band(1.0).beyond(0.5, 1.0)


# --- smoke tests of commands --------------------------------------------------------------------

def test_demo_fits_and_draws(tmp_path, capsys) -> None:
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    assert "body length" in out and "truth" in out and "quality" in out
    for name in ("fit_on_frame.png", "measured_goat.png", "fit/fit.json", "fit/rest.ply"):
        assert (tmp_path / "demo" / name).stat().st_size > 1000, name
    # A clone's sample data: the same moment from the left and overhead cameras, fitted at once, sees
    # the far side's widths that the left camera alone leaves to the prior.
    from goatlab.samples import DEMO_FRAME

    truth = json.loads((DEMO_FRAME / "truth.json").read_text())
    one, two = (json.loads((tmp_path / "demo" / d / "fit.json").read_text()) for d in ("fit", "fit_two_cameras"))
    assert "two cameras" in out and sorted(two["quality"]["rig"]["cameras"]) == ["left", "top"]
    for key in ("chest_width", "hip_width", "chest_girth"):
        assert abs(two["measurements"][key] - truth[key]) < abs(one["measurements"][key] - truth[key]), key


def test_pictures_of_a_frame(tmp_path, capsys) -> None:
    assert main(["pictures", "--frame", str(FRAME), "--out", str(tmp_path)]) == 0
    pictures = sorted(p.name for p in (tmp_path / "goat_000_standing_00").iterdir())
    assert pictures == ["ground_truth.png", "scan.png", "views.png"]


def test_template_help(capsys) -> None:
    with pytest.raises(SystemExit) as done:
        main(["template", "--help"])
    assert done.value.code == 0 and "--out" in capsys.readouterr().out


def test_register_a_dataset_through_the_command(tmp_path, capsys) -> None:
    data = tmp_path / "scans"
    data.mkdir()
    shutil.copy(FRAME / "scan.ply", data / "doe.ply")
    shutil.copy(FRAME / "scan.landmarks.json", data / "doe.landmarks.json")
    shutil.copy(FRAME / "scan.ply", data / "unlabelled.ply")  # no landmarks: skipped, and listed
    fits = tmp_path / "fits"
    short = [dataclasses.replace(s, max_iters=5) for s in REGISTRATION_STAGES]  # the command, not the fit, on trial
    write_stage_file(tmp_path / "short.json", short)
    batch = ["--workers", "1", "--stages", str(tmp_path / "short.json"), "--json"]
    assert main(["register", str(data), "--out", str(fits), *batch]) == 0
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert summary["done"] == 1 and summary["failed"] == [] and err == ""
    assert summary["no_landmarks"] == [str(data / "unlabelled.ply")]
    fit = json.loads((fits / "doe" / "fit.json").read_text())
    assert fit["source"]["scan"].endswith("doe.ply") and [len(s["run"]["history"]) for s in fit["stages"]] == [5] * 4
    # Again: the finished fit is kept, not redone.
    assert main(["register", str(data), "--out", str(fits), *batch]) == 0
    out = capsys.readouterr().out
    assert json.loads(out)["skipped"] == 1
