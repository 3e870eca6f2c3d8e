"""Other goats on the template's topology, and the initial PCA shape space.

A template vertex keeps its local coordinates in the primitives it is made of; for another anatomy
those primitives move and resize, the vertex follows them (blended by membership), then snaps onto
the new goat's surface. PCA of the resulting rest-pose displacements over a sampled herd gives the
shipped ``shapedirs``. (The registration issue replaces it with a space learned from scans.)
"""

from __future__ import annotations

import dataclasses

import numpy as np

from goatlab.template.anatomy import ANATOMY_SD, GoatAnatomy
from goatlab.template.body_plan import body_plan
from goatlab.template.primitives import Primitive
from goatlab.template.rig import primitive_membership
from goatlab.template.surface import project_to_surface


@dataclasses.dataclass
class Correspondence:
    """How template vertices sit in the mean primitives: sparse membership and local coordinates."""

    rows: np.ndarray  # (E,) vertex index
    prims: np.ndarray  # (E,) primitive index
    weight: np.ndarray  # (E,) membership (sums to 1 per vertex)
    local: np.ndarray  # (E, 3) local coordinates in that primitive
    num_vertices: int


def correspondence(primitives: list[Primitive], vertices: np.ndarray, cutoff: float = 1e-4) -> Correspondence:
    """Local coordinates of template vertices (N, 3) in the mean body plan's primitives."""
    m = primitive_membership(primitives, vertices)
    m = np.where(m >= cutoff, m, 0.0)
    m /= m.sum(axis=1, keepdims=True)
    rows, prims = np.nonzero(m)
    local = np.empty((len(rows), 3))
    for q in np.unique(prims):
        sel = prims == q
        local[sel] = primitives[q].to_local(vertices[rows[sel]])
    return Correspondence(rows, prims, m[rows, prims], local, len(vertices))


def shape_goat(corr: Correspondence, anatomy: GoatAnatomy, project: bool = True) -> np.ndarray:
    """Rest-pose vertices (N, 3) of a doe with ``anatomy`` on the template's topology (metres)."""
    plan = body_plan(anatomy)
    out = np.zeros((corr.num_vertices, 3))
    for q in np.unique(corr.prims):
        sel = corr.prims == q
        pts = plan.primitives[q].from_local(corr.local[sel])
        np.add.at(out, corr.rows[sel], corr.weight[sel, None] * pts)
    return project_to_surface(plan.primitives, out, iterations=3) if project else out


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


def anatomy_directions(corr: Correspondence, template: np.ndarray) -> np.ndarray:
    """(N, 3, A) rest-pose displacement of a +1 SD change of each anatomical parameter (metres)."""
    dirs = []
    for name in GoatAnatomy.names():
        an = dataclasses.replace(GoatAnatomy(), **{name: 1.0 + ANATOMY_SD[name]})
        dirs.append(shape_goat(corr, an) - template)
    return np.stack(dirs, axis=-1)
