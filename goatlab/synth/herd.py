"""A synthetic herd of female Saanen goats aged 6-18 months, each with individual detail.

A goat is its anatomy (:mod:`goatlab.template.anatomy`, drawn around the paper's means, size
following age) plus detail the shape space cannot express: left-right asymmetry, local bulges and
hollows of the body wall, fine coat and skin relief, and a differently shaped udder. Goats held out
of a shape space are therefore truly out of shape.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import trimesh

from goatlab import tolerances as tol
from goatlab.eval.metrics import self_intersecting_faces
from goatlab.model.model_file import ModelData
from goatlab.model.skeleton import JOINT_INDEX, PART_NAMES
from goatlab.template.anatomy import GoatAnatomy, anatomy_for_age
from goatlab.template.body_plan import body_plan
from goatlab.template.morph import Correspondence, correspondence, shape_goat


@dataclasses.dataclass(frozen=True)
class IndividualDetail:
    """Per-goat detail outside the shape space (all lengths metres).

    bulges: (B, 5) rows of centre (3), radius, amplitude (positive outward) of smooth bumps along
        the surface normal; asymmetry: relative widening of the left side (negative: the right);
    coat: amplitude of fine relief; udder_scale: (3,) extra scale of the udder about its joint;
    udder_tilt: forward tilt of the udder, radians.
    """

    bulges: np.ndarray
    asymmetry: float
    coat: float
    udder_scale: np.ndarray
    udder_tilt: float
    seed: int


@dataclasses.dataclass(frozen=True)
class SyntheticGoat:
    """One doe of the herd."""

    goat_id: str
    age_months: float
    anatomy: GoatAnatomy
    detail: IndividualDetail


def sample_detail(rng: np.random.Generator, template: np.ndarray, labels: np.ndarray) -> IndividualDetail:
    """Draw a goat's individual detail; bulges sit on the body and neck of ``template``."""
    on_body = np.flatnonzero(np.isin(labels, [PART_NAMES.index(p) for p in ("body", "neck")]))
    n = int(rng.integers(6, 12))
    centres = template[rng.choice(on_body, size=n, replace=False)]
    radius = rng.uniform(0.04, 0.12, size=n)
    amplitude = rng.normal(0.0, 0.005, size=n)
    return IndividualDetail(
        bulges=np.column_stack([centres, radius, amplitude]),
        asymmetry=float(rng.normal(0.0, 0.02)),
        coat=float(rng.uniform(0.0003, 0.0008)),
        udder_scale=rng.normal(1.0, 0.08, size=3).clip(0.85, 1.2) * np.array([1.0, 0.95, 1.0]),  # not wider: thighs
        udder_tilt=float(rng.normal(0.0, 0.1)),
        seed=int(rng.integers(0, 2**31 - 1)),
    )


def sample_herd(n: int, rng: np.random.Generator, model: ModelData) -> list[SyntheticGoat]:
    """``n`` does, ages uniform in 6-18 months, ids ``goat_000`` ..."""
    goats = []
    for i in range(n):
        age = float(rng.uniform(6.0, 18.0))
        goats.append(
            SyntheticGoat(f"goat_{i:03d}", age, anatomy_for_age(age, rng), sample_detail(rng, model.rig_template, model.part_labels))
        )
    return goats


def template_correspondence(model: ModelData) -> Correspondence:
    """How the model's rig template (:attr:`ModelData.rig_template`) sits in the mean body plan
    (compute once per dataset)."""
    return correspondence(body_plan(GoatAnatomy()).primitives, model.rig_template.astype(np.float64))


def _vertex_adjacency(faces: np.ndarray, n: int) -> sp.csr_matrix:
    """(N, N) 0/1 symmetric matrix of the mesh edges (no self-loops)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    return ((adj + adj.T) > 0).astype(np.float64)


def _smooth_along_surface(values: np.ndarray, faces: np.ndarray, iterations: int) -> np.ndarray:
    """Average ``values`` (N,) over each vertex's 1-ring, ``iterations`` times."""
    adj = _vertex_adjacency(faces, len(values))
    step = sp.diags(1.0 / np.asarray(adj.sum(axis=1)).ravel()) @ adj
    out = values
    for _ in range(iterations):
        out = 0.5 * out + 0.5 * (step @ out)
    return out


def rest_mesh(goat: SyntheticGoat, model: ModelData, corr: Correspondence) -> np.ndarray:
    """The goat's rest-pose surface (N, 3) metres, on the model's topology, standing on z = 0.

    Args:
        goat: the doe.
        model: the model whose topology, part labels and weights are used.
        corr: :func:`template_correspondence` of ``model``.
    """
    base = shape_goat(corr, goat.anatomy)
    v = _resolve_contacts(base, _add_detail(base, goat.detail, model), model.f)
    v[:, 2] -= v[:, 2].min()
    return v


def _resolve_contacts(base: np.ndarray, detailed: np.ndarray, faces: np.ndarray, rounds: int = 4) -> np.ndarray:
    """Take the individual detail back where it pushed the surface through itself.

    Where udder and thigh, or flank and stifle, nearly touch, millimetres of relief can make the
    surfaces cross. Around each crossing (its vertices and two rings of neighbours, blended) the
    surface returns toward the detail-free shape, for a few rounds.
    """
    v = detailed.copy()
    n = len(v)
    adj = _vertex_adjacency(faces, n) + sp.eye(n)
    for _ in range(rounds):
        crossing = self_intersecting_faces(v, faces)
        if len(crossing) == 0:
            break
        bad = np.unique(faces[crossing])
        w = np.zeros(n)
        w[bad] = 1.0
        for _ in range(2):
            w = np.maximum(w, 0.5 * (adj @ w > 0))
        w[bad] = 1.0
        v = v + w[:, None] * (base - v)
    return v


def _add_detail(v: np.ndarray, d: IndividualDetail, model: ModelData) -> np.ndarray:
    """The goat's individual detail on its anatomical shape ``v`` (N, 3)."""
    normals = trimesh.Trimesh(v, model.f, process=False).vertex_normals
    # Asymmetry: the left half of the trunk a little wider (narrower when negative), fading to the midline.
    trunk = model.weights[:, [JOINT_INDEX[j] for j in ("pelvis", "spine_lumbar", "spine_thoracic", "withers", "belly")]].sum(1)
    v = v.copy()
    v[:, 1] *= 1.0 + d.asymmetry * trunk * (v[:, 1] > 0)
    # Bulges and hollows along the normals.
    disp = np.zeros(len(v))
    for cx, cy, cz, r, a in d.bulges:
        disp += a * np.exp(-np.sum((v - (cx, cy, cz)) ** 2, axis=1) / (2 * r * r))
    # Coat and skin relief: white noise smoothed over the surface (a few centimetres of correlation).
    rng = np.random.default_rng(d.seed)
    coat = _smooth_along_surface(rng.standard_normal(len(v)), model.f, 12)
    disp += d.coat * coat / max(float(coat.std()), tol.DEGENERATE)
    thin = model.weights[:, [JOINT_INDEX[j] for j in ("ear_l", "ear_r", "teat_l", "teat_r")]].sum(1)
    v += ((1.0 - thin) * disp)[:, None] * normals  # ears and teats are too thin to take relief
    # A differently shaped udder: scaled and tilted about the udder joint, blended by the udder's
    # skinning weights so that it joins the body without a seam.
    w_udder = model.weights[:, [JOINT_INDEX[j] for j in ("udder", "udder_half_l", "udder_half_r", "teat_l", "teat_r")]].sum(1)
    centre = model.J_regressor[JOINT_INDEX["udder"]].astype(np.float64) @ v
    c, s = np.cos(d.udder_tilt), np.sin(d.udder_tilt)
    tilt = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    moved = centre + ((v - centre) * d.udder_scale) @ tilt.T
    v += w_udder[:, None] * (moved - v)
    v[:, 2] -= v[:, 2].min()
    return v
