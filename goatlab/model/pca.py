"""The model's shape space as PCA: ``shapedirs`` whose components are scaled by their standard
deviations, so that shape coefficients (betas) are standard normal. Used for the template
generator's herd (``goatlab template``) and for spaces learned from registrations
(``goatlab shape-space``).
"""

from __future__ import annotations

import numpy as np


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
