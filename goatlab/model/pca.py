"""The model's shape space as PCA: ``shapedirs`` whose components are scaled by their standard
deviations, so that shape coefficients (betas) are standard normal. Used for the template
generator's herd (``goatlab template``) and for spaces learned from registrations
(``goatlab shape-space``); and the Gaussian prior of the coefficients a fit uses (:class:`ShapePrior`:
the population's N(0, I), or a breed's from the model file).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import torch
from torch import Tensor

from goatlab.model.model_file import ModelData


def pca_shape_space(
    displacements: np.ndarray, max_components: int = 20, variance: float = 0.999
) -> tuple[np.ndarray, np.ndarray]:
    """PCA of rest-pose displacements from the template (uncentred: betas = 0 is the template).

    Args:
        displacements: (G, N, 3) metres.
        max_components: upper bound on K.
        variance: keep the fewest components that explain this fraction of the total.

    Returns:
        shapedirs: (N, 3, K), component k scaled by its standard deviation (betas are N(0, 1)).
        shape_std: (K,) standard deviation of each component, metres RMS over vertices.
    """
    g, n, _ = displacements.shape
    d = displacements.reshape(g, -1)
    _, sv, vt = np.linalg.svd(d, full_matrices=False)
    var = sv**2 / g
    k = int(min(max_components, np.searchsorted(np.cumsum(var) / var.sum(), variance) + 1))
    comps = vt[:k]
    # Fix each component's sign (largest entry positive) so that the same data give the same file.
    signs = np.sign(comps[np.arange(k), np.abs(comps).argmax(axis=1)])
    comps = comps * signs[:, None]
    std = np.sqrt(var[:k])
    shapedirs = (comps * std[:, None]).T.reshape(n, 3, k)
    return shapedirs, std / np.sqrt(n)


@dataclasses.dataclass(frozen=True)
class ShapePrior:
    """A Gaussian prior of the shape coefficients, in the space's standard units.

    The population prior is N(0, I) (``mean`` None): the space's own herd. A breed's is the breed's
    mean and covariance (the model file's ``breed_mean``/``breed_cov``), so a fit of a lean doe is not
    pulled to the population's barrel. Betas of fewer components than the prior's (K' <= K) use its
    marginal over the first K'.
    """

    name: str = "population"  # "population", "breed:<name>", or "goat:<id> (...)" (goatlab.herd.goat_prior)
    mean: np.ndarray | None = None  # (K,)
    cov: np.ndarray | None = None  # (K, K), symmetric positive definite
    # Whether the prior comes from views of the goat's far side (her registration from a corridor
    # scan): only then does it know what one camera leaves to the prior (goatlab.fit.uncertainty.prior_share).
    sees_far_side: bool = False

    @classmethod
    def of_model(cls, data: ModelData, breed: str | None = None, source: str = "model") -> ShapePrior:
        """The population prior, or ``breed``'s from ``data`` (refused in one line if unknown)."""
        if breed is None:
            return cls()
        mean, cov = data.breed_prior(breed, source)
        return cls(f"breed:{breed}", mean, cov)

    def check_covers(self, k: int) -> None:
        """Refuse (ValueError) a prior of fewer than ``k`` components, or a mean and covariance that
        disagree in size: a model of K components needs a prior over all K."""
        if self.mean is None and self.cov is None:
            return
        if self.mean is None or self.cov is None or self.cov.shape != (len(self.mean), len(self.mean)):
            raise ValueError(f"shape prior {self.name!r}: a mean (K,) and a covariance (K, K) go together")
        if len(self.mean) < k:
            raise ValueError(f"shape prior {self.name!r} covers {len(self.mean)} components, the model has {k}")

    def centre(self, k: int) -> np.ndarray:
        """(k,) the prior's mean of the first ``k`` coefficients."""
        return np.zeros(k) if self.mean is None else self.mean[:k].copy()

    def information(self, k: int) -> np.ndarray:
        """(k, k) the inverse covariance of the first ``k`` coefficients."""
        if self.cov is None:
            return np.eye(k)
        return self._precision if k == len(self.cov) else np.linalg.inv(self.cov[:k, :k])

    @functools.cached_property
    def _precision(self) -> np.ndarray:
        """(K, K) the inverse covariance, inverted once (a fit evaluates the loss every iteration)."""
        return np.linalg.inv(self.cov)

    def loss(self, betas: Tensor) -> Tensor:
        """Mahalanobis norm of shape coefficients (B, K') under the prior, mean over B."""
        if self.mean is None:
            return (betas**2).sum(dim=1).mean()
        k = betas.shape[1]
        d = betas - torch.as_tensor(self.mean[:k], dtype=betas.dtype)
        precision = torch.as_tensor(self.information(k), dtype=betas.dtype)
        return torch.einsum("bi,ij,bj->b", d, precision, d).mean()
