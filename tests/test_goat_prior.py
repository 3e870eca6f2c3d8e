"""The goat's own shape prior from her herd records (goatlab.herd.goat_prior): its mean is her
record's betas in the same model (the scale folded in), a rest mesh of another space projected; its
covariance grows with the months since; a registration beats single-view fits, which combine;
records of another model or without their fit folder are skipped with a line, no record falls back
with a note; the CLI fits the shipped demo frame under it (fit.json names it) and the std's Laplace
part shrinks under it."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from goatlab.cli import main
from goatlab.fit.fit_dir import FitResult, FitSource, write_fit_dir
from goatlab.fit.losses import Pairs
from goatlab.fit.optimise import FitParams
from goatlab.fit.rgbd import FrameFitter
from goatlab.herd import HerdDB, HerdRecord
from goatlab.herd.goat_prior import (
    REGISTRATION_SHAPE_MM, SINGLE_VIEW_SHAPE_MM, choose_prior, component_var, goat_prior, growth_cov, months_between,
)
from goatlab.fit.uncertainty import MODEL_ERROR_FLOOR_SHARE, PRIOR_DECIDED, measurement_jacobian, prior_share
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model import GoatModel, ModelData
from goatlab.model.pca import ShapePrior
from goatlab.samples import DEMO_FRAME

VALUES = dict(zip(MEASUREMENT_KEYS, (779.0, 715.0, 740.0, 214.0, 231.0, 945.0)))


def _betas(model: ModelData, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, 0.5, model.num_betas)


def _fit_folder(
    folder: Path, model: ModelData, betas: np.ndarray, scale: float = 1.0, space: str | None = "model",
    shape_cov: np.ndarray | None = None, joints: int | None = None, rest: np.ndarray | None = None,
    faces: np.ndarray | None = None,
) -> Path:  # fmt: skip
    """A fit folder as the fitters write it: betas, scale, the rest mesh (scale * shape, model frame)."""
    if rest is None:
        rest = scale * (model.v_template + model.shapedirs.astype(np.float64) @ betas)
    result = FitResult(betas, np.zeros((joints or model.num_joints, 3)), np.zeros(3), scale, FitSource("scan.ply"),
                       quality={"flag": "good", "reasons": []},
                       shape_space=model.shape_space_id() if space == "model" else space, shape_cov=shape_cov)  # fmt: skip
    return write_fit_dir(folder, result, rest, rest, model.f if faces is None else faces)


def _record(herd: Path, folder: Path | None, command: str, when: str, quality: str = "good", goat: str = "G17") -> None:
    with HerdDB(herd) as db:
        db.add(HerdRecord.from_fit(goat, "scan.ply", command, VALUES, None, {"flag": quality, "reasons": []}, when,
                                   None if folder is None else str(folder)))  # fmt: skip


def test_the_mean_is_her_registered_shape_and_the_covariance_grows(model_data: ModelData, tmp_path) -> None:
    herd = tmp_path / "herd.sqlite"
    b = _betas(model_data, 1)
    _record(herd, _fit_folder(tmp_path / "reg", model_data, b), "register", "2026-05-01")
    same_day = goat_prior(herd, "G17", model_data, "2026-05-01")
    assert same_day.prior.name == "goat:G17 (register 2026-05-01, 1 record)" and same_day.from_herd
    # her registered surface projected into the space (a registration's betas are not taken): her
    # betas, in the same space at scale 1, to the float32 rounding of rest.ply
    assert same_day.used[0].how == "projected" and np.allclose(same_day.prior.mean, b, atol=1e-5)
    floor = np.minimum(component_var(model_data, REGISTRATION_SHAPE_MM), 1.0)
    assert np.allclose(same_day.prior.cov, np.diag(floor), atol=1e-12)  # no time, no posterior: the floor
    later = goat_prior(herd, "G17", model_data, "2026-11-01")  # six months on: looser, never past N(0, I)
    grown = np.diag(later.prior.cov) - np.diag(same_day.prior.cov)
    six_months = np.diag(growth_cov(model_data, months_between("2026-05-01", "2026-11-01")))
    assert grown.min() > -1e-3  # those at the cap of 1 stay there (to the cap's rotation)
    assert grown[0] == pytest.approx(six_months[0], rel=0.05)  # the size component, well under the cap
    assert np.trace(later.prior.cov) > np.trace(same_day.prior.cov) + 1
    assert np.linalg.eigvalsh(later.prior.cov).max() <= 1.0 + 1e-9
    assert np.trace(growth_cov(model_data, 12.0)) > np.trace(growth_cov(model_data, 1.0)) > 0
    assert not goat_prior(herd, "G17", model_data, "2026-04-01").from_herd  # a record after the fit is not used


def test_the_scale_is_folded_in_and_another_space_is_projected(model_data: ModelData, tmp_path) -> None:
    herd = tmp_path / "herd.sqlite"
    b = _betas(model_data, 2)
    _record(herd, _fit_folder(tmp_path / "big", model_data, b, scale=1.04), "register", "2026-05-01")
    mean = goat_prior(herd, "G17", model_data, "2026-05-01").prior.mean
    shape = lambda betas: model_data.v_template + model_data.shapedirs.astype(np.float64) @ betas  # noqa: E731
    # the prior's shape is her fitted size (what the space can hold of it: the least squares of 1.04 x her shape)
    assert np.abs(shape(mean) - 1.04 * shape(b)).max() < np.abs(shape(b) - 1.04 * shape(b)).max() / 3
    # a rest mesh of another shape space (same topology), turned and moved: aligned, then projected
    turn = Rotation.from_euler("z", 20, degrees=True).as_matrix()
    rest = shape(b) @ turn.T + np.array([0.3, -0.2, 0.1])
    other = tmp_path / "other"
    _record(herd, _fit_folder(other, model_data, np.zeros(3), space="another", rest=rest), "register", "2026-06-01")
    projected = goat_prior(herd, "G17", model_data, "2026-06-01")
    assert projected.used[0].how == "projected" and np.allclose(projected.prior.mean, b, atol=0.02)


def test_a_registration_wins_and_single_view_fits_combine(model_data: ModelData, tmp_path) -> None:
    herd = tmp_path / "herd.sqlite"
    k = model_data.num_betas
    posterior = np.diag([*[0.01] * k, 1e-6])  # a single-view fit's posterior over (betas, log scale)
    for i, when in enumerate(("2026-03-01", "2026-04-01")):
        _record(herd, _fit_folder(tmp_path / f"sv{i}", model_data, _betas(model_data, 10 + i), shape_cov=posterior),
                "fit-rgbd", when)  # fmt: skip
    _record(herd, _fit_folder(tmp_path / "poor", model_data, _betas(model_data, 20)), "fit-rgbd", "2026-04-15", "poor")
    both = goat_prior(herd, "G17", model_data, "2026-04-01")
    assert both.prior.name == "goat:G17 (fit-rgbd 2026-04-01, 2 records)"  # the poor fit is not used
    one = goat_prior(herd, "G17", model_data, "2026-03-01")
    assert np.trace(both.prior.cov) < np.trace(one.prior.cov)  # the product of two Gaussians is tighter
    floor = np.minimum(component_var(model_data, SINGLE_VIEW_SHAPE_MM), 1.0)
    assert floor[0] + 0.005 < np.diag(one.prior.cov)[0] < floor[0] + 0.05  # the fit's posterior on the floor
    _record(herd, _fit_folder(tmp_path / "reg", model_data, _betas(model_data, 30)), "register", "2026-01-01")
    best = goat_prior(herd, "G17", model_data, "2026-04-01")
    assert best.prior.name == "goat:G17 (register 2026-01-01, 1 record)"  # a corridor scan beats single views
    assert np.allclose(best.prior.mean, _betas(model_data, 30), atol=1e-5)  # her surface projected
    assert best.prior.sees_far_side and not both.prior.sees_far_side  # only a corridor scan saw her far side


def test_records_of_another_model_or_without_a_fit_are_skipped(model_data: ModelData, tmp_path) -> None:
    herd = tmp_path / "herd.sqlite"
    b = _betas(model_data, 3)
    _record(herd, _fit_folder(tmp_path / "joints", model_data, b, joints=model_data.num_joints - 1), "register",
            "2026-05-01")  # fmt: skip
    few = model_data.v_template[:-1]
    faces = model_data.f[(model_data.f < len(few)).all(axis=1)]
    _record(herd, _fit_folder(tmp_path / "topology", model_data, b, space="another", rest=few, faces=faces),
            "register", "2026-05-02")  # fmt: skip
    _record(herd, tmp_path / "gone", "fit-rgbd", "2026-05-03")
    _record(herd, None, "live", "2026-05-04")
    got = goat_prior(herd, "G17", model_data, "2026-06-01", fallback=ShapePrior.of_model(model_data, "saanen_adult"))
    assert not got.from_herd and got.prior.name == "breed:saanen_adult"
    assert len(got.skipped) == 4
    text = " ".join(got.skipped)
    assert "made with another model" in text and "joints" in text and "topology" in text
    assert f"{tmp_path / 'gone'}: fit folder not found" in text and "no fit folder recorded" in text
    assert "no usable good record" in got.note() and "breed:saanen_adult" in got.note()
    # a good usable single view after all: hers is used, the broken ones still listed as skipped
    _record(herd, _fit_folder(tmp_path / "ok", model_data, b), "fit-rgbd", "2026-05-05")
    assert goat_prior(herd, "G17", model_data, "2026-06-01").from_herd


def test_no_herd_file_or_no_goat_falls_back(model_data: ModelData, tmp_path) -> None:
    none_yet = goat_prior(tmp_path / "new.sqlite", "G1", model_data)
    assert not none_yet.from_herd and none_yet.prior.name == "population" and not (tmp_path / "new.sqlite").exists()
    assert choose_prior(model_data, "saanen_adult").prior.name == "breed:saanen_adult"
    assert choose_prior(model_data, None, tmp_path / "new.sqlite", None).note is None  # no goat named: no note
    with pytest.raises(ValueError, match="covers 2 components"):
        GoatModel(model_data, shape_prior=ShapePrior("goat:x", np.zeros(2), np.eye(2)))


class _Terms:
    """What the posterior reads of a fit's terms: the observed points matched to model vertices."""

    def __init__(self, s2m: Pairs) -> None:
        self.s2m = s2m


def test_the_std_s_laplace_part_shrinks_under_her_prior(model_data: ModelData, tmp_path) -> None:
    herd = tmp_path / "herd.sqlite"
    _record(herd, _fit_folder(tmp_path / "reg", model_data, _betas(model_data, 4)), "register", "2026-05-01")
    prior = goat_prior(herd, "G17", model_data, "2026-06-01").prior
    model = GoatModel(model_data, dtype=torch.float64)
    population, hers = FrameFitter(model), FrameFitter(model, shape_prior=prior)
    assert hers.model.shape_prior is prior and population.model.shape_prior.name == "population"
    params = FitParams.zeros(model)
    params.transl[:] = torch.tensor([0.1, -0.1, 2.0], dtype=torch.float64)
    out = population.goat(params.betas, params.full_pose(), params.transl, params.scale())
    rng = np.random.default_rng(0)
    ids = rng.choice(out.vertices.shape[1], 300, replace=False)
    normal = out.normals[0, ids]
    target = out.vertices[0, ids] + normal * torch.as_tensor(rng.normal(0, 0.004, (300, 1)))
    frames = [(params, _Terms(Pairs(ids, target, normal)))]
    no_model_error = dict.fromkeys(MEASUREMENT_KEYS, 0.0)
    wide = population.shape_uncertainty(frames, 3.6, no_model_error)
    tight = hers.shape_uncertainty(frames, 3.6, no_model_error)
    for key in MEASUREMENT_KEYS:
        assert tight.std[key] < wide.std[key] - 1e-3, key  # her prior's information flows into the posterior
    assert np.trace(tight.shape_cov) < np.trace(wide.shape_cov) and tight.shape_cov.shape == (model.num_betas + 1,) * 2
    total_wide, total_tight = population.measurement_std(frames, 3.6), hers.measurement_std(frames, 3.6)
    assert all(total_tight[k] <= total_wide[k] for k in MEASUREMENT_KEYS)


def _run(argv: list[str]) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue()


@pytest.fixture(scope="module")
def two_visits(tmp_path_factory) -> tuple[Path, list[str]]:
    """The demo frame fitted twice by ``fit-rgbd --herd --goat``: the first visit under the
    population's prior (no record yet), the second, two months on, under hers from the first."""
    root = tmp_path_factory.mktemp("visits")
    outputs = []
    for name, date in (("first", "2026-09-01"), ("second", "2026-11-01")):
        code, text = _run(["fit-rgbd", str(DEMO_FRAME), "--out", str(root / name), "--herd", str(root / "herd.sqlite"),
                           "--goat", "G17", "--date", date])  # fmt: skip
        assert code == 0, text
        outputs.append(text)
    return root, outputs


def test_fit_rgbd_fits_a_second_visit_under_her_prior(two_visits, model_data: ModelData) -> None:
    root, (first_out, second_out) = two_visits
    assert "note: goat G17: no usable good record in the herd file, fitting under the population prior" in first_out
    assert "note: fitting under goat G17's own shape prior, G17 (fit-rgbd 2026-09-01, 1 record)" in second_out
    first = json.loads((root / "first" / "fit.json").read_text())
    second = json.loads((root / "second" / "fit.json").read_text())
    assert first["quality"]["shape_prior"] == "population"
    assert second["quality"]["shape_prior"] == "goat:G17 (fit-rgbd 2026-09-01, 1 record)"
    k = model_data.num_betas
    assert second["shape_space"] == model_data.shape_space_id() and np.shape(second["shape_cov"]) == (k + 1, k + 1)
    # the second visit starts from and is held near her first shape (size folded into the betas)
    prior = goat_prior(root / "herd.sqlite", "G17", model_data, "2026-11-01")  # both visits now, latest first
    assert [u.record.result for u in prior.used] == [str(root / "second"), str(root / "first")]
    assert abs(second["scale"] - 1.0) < abs(first["scale"] - 1.0)
    reported = json.loads((root / "second" / "measurements.json").read_text())
    assert all(math.isfinite(reported["std"][key]) for key in MEASUREMENT_KEYS)


def test_no_goat_prior_and_breed_with_a_goat_prior(two_visits, model_data: ModelData) -> None:
    root, _ = two_visits
    herd = root / "herd.sqlite"
    choice = choose_prior(model_data, "saanen_adult", herd, "G17", "2026-11-02")
    assert choice.prior.name.startswith("goat:G17 (fit-rgbd 2026-11-01, 2 records)")
    assert "(--breed saanen_adult is the fallback)" in choice.note
    stranger = choose_prior(model_data, "saanen_adult", herd, "G99", "2026-11-02")
    assert stranger.prior.name == "breed:saanen_adult" and "no usable good record" in stranger.note
    # refusals before any work: an unknown breed, in one line
    code = main(["fit-rgbd", str(DEMO_FRAME), "--out", str(root / "x"), "--herd", str(herd), "--goat", "G17",
                 "--breed", "nubian"])  # fmt: skip
    assert code == 2 and not (root / "x").exists()


def test_the_model_error_of_the_far_side_shrinks_under_a_tight_prior(model_data: ModelData) -> None:
    """The widths and girth, which one view leaves to the prior, keep the share of their model error
    of a prior that saw the far side (never below the floor); the seen lengths and heights keep all of it."""
    dm = measurement_jacobian(model_data)[:, : model_data.num_betas]
    assert np.array_equal(prior_share(ShapePrior(), dm), np.ones(6))
    k = model_data.num_betas
    tight = prior_share(ShapePrior("goat:G", np.zeros(k), 1e-4 * np.eye(k), sees_far_side=True), dm)
    half = prior_share(ShapePrior("goat:G", np.zeros(k), 0.5 * np.eye(k), sees_far_side=True), dm)  # sd 0.71
    # a prior from single views (or a breed's) saw no far side: it keeps all the model error
    assert np.array_equal(prior_share(ShapePrior("goat:G", np.zeros(k), 1e-4 * np.eye(k)), dm), np.ones(6))
    for i, key in enumerate(MEASUREMENT_KEYS):
        if key in PRIOR_DECIDED:
            assert tight[i] == MODEL_ERROR_FLOOR_SHARE and half[i] == pytest.approx(np.sqrt(0.5)), key
        else:
            assert tight[i] == half[i] == 1.0, key
