"""Other goats on the template's topology: the template morphed to another anatomy.

A template vertex keeps its local coordinates in the primitives it is made of; for another anatomy
those primitives move and resize, the vertex follows them (blended by membership), then snaps onto
the new goat's surface. PCA (:func:`goatlab.model.pca.pca_shape_space`) of the rest-pose
displacements of a sampled herd gives the shipped ``shapedirs``; ``goatlab shape-space`` learns
another space from registrations (:mod:`goatlab.fit.shape_space`).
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


def anatomy_directions(corr: Correspondence, template: np.ndarray) -> np.ndarray:
    """(N, 3, A) rest-pose displacement of a +1 SD change of each anatomical parameter (metres)."""
    dirs = []
    for name in GoatAnatomy.names():
        an = dataclasses.replace(GoatAnatomy(), **{name: 1.0 + ANATOMY_SD[name]})
        dirs.append(shape_goat(corr, an) - template)
    return np.stack(dirs, axis=-1)
