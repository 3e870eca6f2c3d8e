"""How sure a single-view fit's measurements are: the standard deviation (mm) of each of the six
measures, from the Laplace approximation over the shape (betas, log scale) given the frames' depth
residuals, and the model error that the views cannot tell (:data:`MODEL_ERROR_MM`).

Jacobians are numpy float64: the measurements' (6, K + 1) in mm per unit of (betas, log scale), the
depth residuals' (P, K + 1) in metres per unit, for K betas and P point-to-plane pairs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import torch

from goatlab import tolerances as tol
from goatlab.fit.frame_terms import FrameTerms
from goatlab.fit.losses import Pairs
from goatlab.fit.optimise import FitParams
from goatlab.fit.subset import SubsetGoat
from goatlab.measure.goat import measure_model_mesh
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model.model_file import ModelData
from goatlab.model.pca import ShapePrior

# Per-measure error of single-frame fits that the posterior does not see (the unseen far side,
# detail outside the shape space), added in quadrature: the RMS error of cold single-frame fits
# (standing, side and oblique at 1.5-2.5 m) of 12 does of the shipped wide space's training
# populations under its population prior, the 21 of 24 that fitted (observed chamfer within 1.5
# times the median; scripts/calibrate_model_error.py, seed 9001, which no benchmark draws).
# Re-measure after changing the fit or the space.
MODEL_ERROR_MM = {"body_length": 13.2, "body_height": 9.3, "hip_height": 9.8, "chest_width": 31.8,
                  "hip_width": 23.4, "chest_girth": 71.7}  # fmt: skip
# A calibrated rig's model error per set-up (goatlab.fit.placement.RIG_SETUPS, recognised by
# goatlab.fit.placement.recognise_setup): a rig that sees the far side (two sides, overhead, the corridor)
# decides the widths and the girth from data, and its error is its own: the RMS error (each divided by
# its fit's misfit factor, as the std grows it) of cold single-frame fits (standing, walking) of 6 does
# of the wide space's training populations, 11-12 fits a set-up that fitted (observed chamfer within 1.5
# times the median), scripts/calibrate_rig_model_error.py (seed 9002, which no benchmark draws). A rig's
# widths and girth under a prior that saw the far side still shrink by prior_share. A rig of no known
# set-up keeps the single view's MODEL_ERROR_MM. Re-measure after changing the fit or the space.
RIG_MODEL_ERROR_MM: dict[str, dict[str, float]] = {
    "side": {"body_length": 7.4, "body_height": 5.2, "hip_height": 5.7, "chest_width": 16.1, "hip_width": 8.9,
             "chest_girth": 40.6},
    "side+overhead": {"body_length": 4.0, "body_height": 3.5, "hip_height": 5.0, "chest_width": 4.3, "hip_width": 5.3,
                      "chest_girth": 11.7},
    "side+oblique": {"body_length": 7.6, "body_height": 5.0, "hip_height": 5.7, "chest_width": 15.8, "hip_width": 6.0,
                     "chest_girth": 41.4},
    "two_sides": {"body_length": 3.8, "body_height": 3.2, "hip_height": 3.6, "chest_width": 1.5, "hip_width": 7.7,
                  "chest_girth": 5.3},
    "front+rear_quarter": {"body_length": 4.1, "body_height": 2.3, "hip_height": 4.4, "chest_width": 2.3,
                           "hip_width": 6.4, "chest_girth": 11.5},
    "corridor": {"body_length": 3.5, "body_height": 3.1, "hip_height": 12.7, "chest_width": 2.1, "hip_width": 6.7,
                 "chest_girth": 7.9},
}  # fmt: skip
TYPICAL_CHAMFER_MM = 3.6  # the observed chamfer of those fits (median; 90th percentile 4.8 mm)
# The measures one view leaves to the shape prior: the far side's widths and, through them, the
# girth. Their model error shrinks under a prior that knows the goat (prior_share); the lengths and
# heights are seen, and their model error is the fit's own (it keeps all of it under every prior).
PRIOR_DECIDED = ("chest_width", "hip_width", "chest_girth")
# What a prior that knows the goat still leaves of those measures' model error: in family, fitted
# under her own prior from her registration, their MAE was 0.35, 0.33 and 0.37 of the population
# prior's (benchmarks/bench_shape.py, in-family row, 6 fits).
MODEL_ERROR_FLOOR_SHARE = 0.4
LOG_SCALE_SD = 0.05  # the posterior's prior on the log scale: size belongs to the shape space (scale_to_one)


def rig_model_error(setup: str | None) -> dict[str, float]:
    """The model error (mm per measure) of a rig fit of ``setup`` (:data:`RIG_MODEL_ERROR_MM`; the
    single view's :data:`MODEL_ERROR_MM` for a set-up not recognised or not calibrated)."""
    return RIG_MODEL_ERROR_MM.get(setup, MODEL_ERROR_MM) if setup is not None else MODEL_ERROR_MM


def measurement_jacobian(data: ModelData) -> np.ndarray:
    """(6, K + 1) d measurement (mm) / d (betas, log scale) at the mean goat (nearly linear)."""
    base = data.v_template.astype(float)
    m0 = _measure_vector(data, base)
    cols = [(_measure_vector(data, base + 0.1 * data.shapedirs[:, :, k]) - m0) / 0.1 for k in range(data.num_betas)]
    cols.append((_measure_vector(data, base * np.exp(0.01)) - m0) / 0.01)
    return np.stack(cols, axis=1)


@dataclasses.dataclass(frozen=True)
class ShapeUncertainty:
    """How sure a fit's shape is: the measures' standard deviation and the betas' posterior."""

    std: dict[str, float]  # measure -> sd, mm (NaN for every measure when no frame had enough pairs)
    shape_cov: np.ndarray | None  # (K + 1, K + 1) the Laplace posterior covariance of (betas, log scale)


def shape_information(goat: SubsetGoat, frames: Sequence[tuple[FitParams, FrameTerms]]) -> np.ndarray | None:
    """(K + 1, K + 1) the Laplace posterior's information over (betas, log scale): the model's shape
    prior (``goat.model.shape_prior.information``: N(0, I), a breed's, a goat's own) and 5 % on the
    log scale, plus each frame's depth residuals (their own RMS as the noise); None when no frame
    has 20 point-to-plane pairs."""
    k = goat.model.num_betas
    info = np.zeros((k + 1, k + 1))
    info[:k, :k] = goat.model.shape_prior.information(k)
    info[k, k] = 1 / LOG_SCALE_SD**2
    used = 0
    for params, terms in frames:
        pairs = terms.s2m
        if pairs is None or len(pairs.vertex) < 20:
            continue
        jac, r = residual_jacobian(goat, params, pairs)
        noise = max(float(np.sqrt((r**2).mean())), 1e-3)
        info += jac.T @ jac / noise**2
        used += 1
    return info if used else None


def shape_uncertainty(
    goat: SubsetGoat, frames: Sequence[tuple[FitParams, FrameTerms]], chamfer_mm: float, dm: np.ndarray,
    model_error: dict[str, float] | None = None,
) -> ShapeUncertainty:  # fmt: skip
    """The measures' std and the betas' posterior of a shape seen in ``frames`` (one, or a sequence's
    keyframes sharing their betas and scale) on ``goat``'s subset, whose fit left ``chamfer_mm`` of
    residual; ``dm`` the measurement Jacobian (:func:`measurement_jacobian`).

    The std has two parts in quadrature: the Laplace approximation (:func:`shape_information`) mapped
    through ``dm``; and what the views cannot tell, the measured model error
    (:data:`MODEL_ERROR_MM`, or ``model_error``), grown in proportion to the residual past
    :data:`TYPICAL_CHAMFER_MM`: a goat the shape space cannot express leaves a larger residual, and
    its measures are off by more. A tighter shape prior (a breed's, a goat's own) shrinks both: the
    first through its information, the second by :func:`prior_share`.
    """
    model_error = MODEL_ERROR_MM if model_error is None else model_error
    misfit = max(1.0, chamfer_mm / TYPICAL_CHAMFER_MM) if np.isfinite(chamfer_mm) else np.inf
    info = shape_information(goat, frames)
    if info is None:
        return ShapeUncertainty({key: float("nan") for key in MEASUREMENT_KEYS}, None)
    cov = np.linalg.inv(info)
    var = np.einsum("mi,ij,mj->m", dm, cov, dm)
    share = prior_share(goat.model.shape_prior, dm[:, : goat.model.num_betas])
    std = {key: float(np.sqrt(v + (model_error[key] * s * misfit) ** 2))
           for key, v, s in zip(MEASUREMENT_KEYS, var, share)}  # fmt: skip
    return ShapeUncertainty(std, 0.5 * (cov + cov.T))


def prior_share(prior: ShapePrior, dm_betas: np.ndarray) -> np.ndarray:
    """(6,) how much of the model error each measure keeps under ``prior``: for the measures the view
    leaves to the prior (:data:`PRIOR_DECIDED`), the prior's standard deviation of the measure
    against the population's (``sqrt(d S d') / sqrt(d d')`` for the measure's row ``d`` of
    ``dm_betas`` (6, K) and the prior's covariance ``S``), never below
    :data:`MODEL_ERROR_FLOOR_SHARE`, when the prior saw her far side (``prior.sees_far_side``: her own,
    from a registration); every other prior keeps all of it (1): the population's, a breed's (its
    within-breed widths vary as the population's do), her own from earlier single views (they saw the
    same flank), as do the seen lengths and heights under every prior. Measured before this rule
    (benchmarks/bench_shape.py): a breed's and a single-view goat prior's std shrank by their share
    while their widths' errors did not, and covered 50-67 % of them."""
    k = dm_betas.shape[1]
    decided = np.array([key in PRIOR_DECIDED for key in MEASUREMENT_KEYS])
    if prior.cov is None or not prior.sees_far_side:
        return np.ones(len(dm_betas))
    spread = np.einsum("mi,ij,mj->m", dm_betas, prior.cov[:k, :k], dm_betas)
    population = np.einsum("mi,mi->m", dm_betas, dm_betas)
    share = np.clip(np.sqrt(spread / np.maximum(population, tol.ZERO)), MODEL_ERROR_FLOOR_SHARE, 1.0)
    return np.where(decided, share, 1.0)


def measurement_std(
    goat: SubsetGoat, frames: Sequence[tuple[FitParams, FrameTerms]], chamfer_mm: float, dm: np.ndarray,
    model_error: dict[str, float] | None = None,
) -> dict[str, float]:  # fmt: skip
    """Standard deviation (mm) of each measure (:func:`shape_uncertainty`'s ``std``)."""
    return shape_uncertainty(goat, frames, chamfer_mm, dm, model_error).std


def residual_jacobian(goat: SubsetGoat, params: FitParams, pairs: Pairs) -> tuple[np.ndarray, np.ndarray]:
    """(P, K + 1) d residual / d (betas, log scale) of the point-to-plane pairs, and the (P,) residuals (m).

    At a fixed pose the skinned vertices are affine in the betas (the rest shape and the joints
    are linear in them, the joints' rotations fixed), so each beta's column is the exact
    difference of one unit step, all K steps in one batched forward pass; the log scale's column
    is the vertices less the translation. The same as forward-mode autodiff to float rounding
    (``tests/test_placement_fast.py``), without the ~1 s import of ``torch._dynamo`` that autodiff's
    forward mode pulls in through the skinning's decompositions.
    """
    k = goat.model.num_betas
    ids = torch.as_tensor(pairs.vertex)
    with torch.no_grad():
        betas = params.betas[:, :k].repeat(k + 1, 1)
        betas[1:] += torch.eye(k, dtype=betas.dtype)
        detail = params.detail.expand(k + 1, -1) if params.uses_detail() else None  # held: not in the posterior
        out = goat(betas, params.full_pose().expand(k + 1, -1, -1), params.transl.expand(k + 1, -1),
                   params.scale().expand(k + 1, -1), detail)  # fmt: skip
        v = out.vertices[:, ids].double()  # (K + 1, P, 3)
        normal, target = pairs.normal.double(), pairs.target.double()
        r = ((v[0] - target) * normal).sum(dim=1)
        d_betas = ((v[1:] - v[:1]) * normal).sum(dim=2).T
        d_scale = ((v[0] - params.transl.double()) * normal).sum(dim=1, keepdim=True)
    return torch.cat([d_betas, d_scale], dim=1).numpy(), r.numpy()


def _measure_vector(model_data: ModelData, vertices: np.ndarray) -> np.ndarray:
    """(6,) the measurements (mm) of a rest-pose mesh's ``vertices`` (N, 3) metres, in their order."""
    m = measure_model_mesh(model_data, vertices)
    return np.array(list(m.as_dict().values()))
