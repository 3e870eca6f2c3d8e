"""Breed priors: the model file's breed fields, the prior a fit uses, its refusals, and that a doe of
a body plan the shape space never saw fits closer under her breed's prior than under the population's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from goatlab.cli import main
from goatlab.fit.observation import observe
from goatlab.fit.optimise import FitParams
from goatlab.fit.rgbd import FrameFitter
from goatlab.io.errors import GoatlabInputError
from goatlab.model import GoatModel, ModelData, load_model, save_model
from goatlab.model.pca import ShapePrior
from goatlab.synth.breed_priors import PSEUDO_DOES, with_breed_priors
from goatlab.synth.breeds import BREEDS, sample_breed_herd
from goatlab.synth.wide_herd import POPULATIONS
from goatlab.synth.single_view import single_view_cases

from conftest import REPO


@pytest.fixture(scope="module")
def with_breeds(model_data: ModelData) -> ModelData:
    return with_breed_priors(model_data, ("moroccan", "saanen_kid"), goats=6, seed=0)


def test_breed_fields_round_trip_and_are_checked(with_breeds: ModelData, tmp_path) -> None:
    assert with_breeds.breeds == ("moroccan", "saanen_kid")
    k = with_breeds.num_betas
    assert with_breeds.breed_mean.shape == (2, k) and with_breeds.breed_cov.shape == (2, k, k)
    # one covariance for both: the 12 does' scatter about their breed's mean with 2 K pseudo-does of N(0, I)
    assert np.array_equal(with_breeds.breed_cov[0], with_breeds.breed_cov[1])
    n0 = PSEUDO_DOES * k
    assert (np.linalg.eigvalsh(with_breeds.breed_cov) >= n0 / (12 - 2 + n0) - 1e-9).all()
    kid = with_breeds.breed_mean[1]
    # A kid is small: the space's first (size) component well below the wide herd's mean (-1.95 measured;
    # the herd holds kids and yearlings, so she sits less far out than in the cohort-only space, below -2).
    assert kid[0] < -1.5
    back = load_model(save_model(with_breeds, tmp_path / "m.npz"))
    for name in ("breed_names", "breed_mean", "breed_cov"):
        assert np.array_equal(getattr(back, name), getattr(with_breeds, name)), name
    bad = dataclasses.replace(with_breeds, breed_cov=-with_breeds.breed_cov)
    with pytest.raises(GoatlabInputError, match="positive definite"):
        bad.validate("m.npz")
    with pytest.raises(GoatlabInputError, match="go together"):
        dataclasses.replace(with_breeds, breed_cov=None).validate("m.npz")


def test_the_prior_a_fit_uses(with_breeds: ModelData) -> None:
    betas = torch.tensor([[0.5, -1.0, 2.0, *([0.0] * (with_breeds.num_betas - 3))]], dtype=torch.float64)
    assert float(ShapePrior().loss(betas)) == pytest.approx(5.25)
    prior = ShapePrior.of_model(with_breeds, "moroccan")
    mean, cov = with_breeds.breed_prior("moroccan")
    d = betas[0].numpy() - mean
    assert float(prior.loss(betas)) == pytest.approx(d @ np.linalg.solve(cov, d))
    assert float(prior.loss(torch.as_tensor(mean)[None])) == pytest.approx(0.0, abs=1e-12)
    model = GoatModel(with_breeds, dtype=torch.float64, breed="moroccan")
    assert model.shape_prior.name == "breed:moroccan"
    assert np.allclose(FitParams.zeros(model).betas[0].numpy(), mean)  # a fit starts at the breed's mean
    assert not FitParams.zeros(GoatModel(with_breeds)).betas.any()


def test_an_unknown_breed_is_refused_in_one_line(with_breeds: ModelData, model_data: ModelData, tmp_path, capsys) -> None:
    with pytest.raises(GoatlabInputError, match="unknown breed 'nubian'; the model knows moroccan, saanen_kid"):
        GoatModel(with_breeds, breed="nubian")
    path = save_model(with_breeds, tmp_path / "breeds.npz")
    frame = REPO / "sample_data" / "sequence" / "frame_000"
    assert main(["fit-rgbd", str(frame), "--out", str(tmp_path / "fit"), "--model", str(path), "--breed", "nubian"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "breeds.npz" in err[0] and "moroccan, saanen_kid" in err[0]
    assert not (tmp_path / "fit").exists()
    assert main(["info", "--model", str(path), "--json"]) == 0
    assert '"breeds": [\n    "moroccan",\n    "saanen_kid"\n  ]' in capsys.readouterr().out
    bare = dataclasses.replace(model_data, breed_names=None, breed_mean=None, breed_cov=None)
    with pytest.raises(GoatlabInputError, match="no breed priors"):
        GoatModel(bare, breed="moroccan")
    assert model_data.breeds == tuple(POPULATIONS)  # the shipped model holds every population's prior, held out too
    with pytest.raises(GoatlabInputError, match="unknown breed 'nubian'; the body plans known are saanen_adult"):
        with_breed_priors(model_data, ("nubian",))


def test_a_held_out_breed_fits_closer_under_its_own_prior(with_breeds: ModelData) -> None:
    """One Moroccan doe (a body plan the wide space never saw), side view, cold: her own prior fits her
    girth closer than the population's. The Saanen-cohort space's population prior pulled her chest to the
    Saanen barrel (girth about 240 mm too large); the wide space's holds her within 60 mm (31 mm measured,
    29 under her prior)."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(108)
    goats = sample_breed_herd(BREEDS["moroccan"], 1, rng, with_breeds)
    case = next(single_view_cases(with_breeds, goats, ["standing"], 1, rng, views=["side"]))
    truth = case.gt_measurements.chest_girth
    errors = {}
    for breed in (None, "moroccan"):
        fit = FrameFitter(GoatModel(with_breeds, breed=breed)).fit(observe(case.frame))
        errors[breed] = abs(fit.measurements.chest_girth - truth)
        assert fit.shape_prior == ("population" if breed is None else "breed:moroccan")
    assert errors[None] < 60.0 and errors["moroccan"] < errors[None], errors
