"""Breed priors: each breed's mean and covariance of the shape coefficients in a model's space, from
does drawn of its body plan (:mod:`goatlab.synth.breeds`), stored in the model file's ``breed_*``
fields so that ``--breed NAME`` fits a doe with her breed's prior instead of the population's.

Each doe's rest surface (metres, on the model's topology, standing on the floor as the template does)
is projected into the space by least squares, as the space itself was built (a PCA of unscaled rest
surfaces: its first components carry the herd's size, so a kid lies at negative first betas). A free
scale in that projection is not used: the space's size components and a scale say nearly the same,
and the projection would trade one for the other (in-family does came out with a first beta of sd
2.5 instead of 1). The covariance is shared: the does' scatter about their own breed's mean, pooled over every breed
given (the within-breed spread, estimated from all their does), shrunk toward the population's
identity by :data:`PSEUDO_DOES` pseudo-does per component (the inverse-Wishart posterior mean with
the population's N(0, I) as its prior); a breed's own sample covariance is not used. Measured on 6 new
does of each of the 14 populations against priors from 8 does each, in the shipped 24-component
space (mean negative log likelihood per doe, nats, lower is better): the population's N(0, I) 14.66;
each breed's sample covariance plus 0.1 on the diagonal (the rule before), 82.7 (eight does cannot
estimate 24 dimensions: most directions kept a variance of 0.1); the breed's mean with the pooled
covariance 14.28, shrunk by 1 pseudo-doe per component 13.46, by 2 13.40. With only two breeds of 6
does (10 degrees of freedom) the pooled scatter alone is singular, and 2 pseudo-does per component
keep the prior at the population's figure (13.52 against 13.55).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from goatlab.fit.shape_space import project_betas
from goatlab.io.errors import GoatlabInputError
from goatlab.model.model_file import ModelData
from goatlab.synth.breeds import sample_breed_herd
from goatlab.synth.herd import rest_mesh, template_correspondence
from goatlab.synth.wide_herd import POPULATIONS

PSEUDO_DOES = 2  # per component: the weight of the population's N(0, I) in the pooled covariance
GOATS_PER_BREED = 16  # about 1.3 s a doe on one core (the morph and the contact resolution)


def breed_betas(model: ModelData, breed: str, goats: int, seed: int) -> np.ndarray:
    """(G, K) the betas of ``goats`` does of ``breed`` (a key of
    :data:`~goatlab.synth.wide_herd.POPULATIONS`) drawn with ``seed`` and the cohort's spreads."""
    rng = np.random.default_rng(seed)
    corr = template_correspondence(model)
    herd = sample_breed_herd(POPULATIONS[breed], goats, rng, model)
    return project_betas(model, np.stack([rest_mesh(goat, model, corr) for goat in herd]))


def priors_from_betas(betas: dict[str, np.ndarray]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each breed's prior from its does' betas (name -> (G, K)): (K,) her breed's mean, and the (K, K)
    scatter about the breeds' own means pooled over all of them, shrunk toward the identity by
    :data:`PSEUDO_DOES` per component (so positive definite however few the does)."""
    residuals = np.concatenate([b - b.mean(axis=0) for b in betas.values()])
    k = residuals.shape[1]
    n0 = PSEUDO_DOES * k
    cov = (residuals.T @ residuals + n0 * np.eye(k)) / (len(residuals) - len(betas) + n0)
    return {name: (b.mean(axis=0), cov) for name, b in betas.items()}


def with_priors(model: ModelData, priors: dict[str, tuple[np.ndarray, np.ndarray]]) -> ModelData:
    """A copy of ``model`` holding ``priors`` (name -> (K,) mean, (K, K) covariance), in their order."""
    return dataclasses.replace(model, breed_names=np.array(list(priors)),
                               breed_mean=np.array([m for m, _ in priors.values()]),
                               breed_cov=np.array([c for _, c in priors.values()]), extras=dict(model.extras))  # fmt: skip


def with_breed_priors(
    model: ModelData, breeds: Sequence[str] = tuple(POPULATIONS), goats: int = GOATS_PER_BREED, seed: int = 0
) -> ModelData:
    """A copy of ``model`` holding a shape prior for each of ``breeds`` (``goats`` does each, at least 2).

    Raises:
        GoatlabInputError: an unknown breed (the known body plans listed), or fewer than 2 does.
    """
    unknown = [b for b in breeds if b not in POPULATIONS]
    if unknown:
        raise GoatlabInputError(f"unknown breed {unknown[0]!r}; the body plans known are {', '.join(POPULATIONS)}")
    if goats < 2:
        raise GoatlabInputError(f"a breed's covariance needs 2 does at least, not {goats}")
    return with_priors(model, priors_from_betas({breed: breed_betas(model, breed, goats, seed + i)
                                                 for i, breed in enumerate(breeds)}))  # fmt: skip
