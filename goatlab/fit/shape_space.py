"""A shape space learned from registrations returned to the rest pose, and its standard evaluation.

The registrations' rest meshes (on the model's topology, metres, canonical frame) are rigidly
aligned onto the base template (rotation and translation, not scale: size is shape), so that
residue of pose and placement stays out of the PCA; the frames of each goat are averaged, so a goat
scanned many times weighs as much as one scanned once; the PCA of the goats about their mean
(:func:`goatlab.model.pca.pca_shape_space`) gives ``shapedirs`` scaled by their standard
deviations (betas are standard normal), and the mean becomes the new ``v_template``.

The evaluation is the usual one for statistical shape models, in millimetres of mean vertex
distance, as a function of the number of components K: compactness (cumulative explained
variance), generalisation (leave one goat out, rebuild, reconstruct it by least squares) and
specificity (random shapes of the space against their nearest training goat).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from trimesh.registration import procrustes

from goatlab import tolerances as tol
from goatlab.fit.fit_dir import FIT_JSON, find_fit_dirs, fit_goat_id, read_fit_dir, read_rest_vertices
from goatlab.io.errors import GoatlabInputError
from goatlab.model.model_file import ModelData
from goatlab.model.pca import pca_shape_space

REPORT_FORMAT = "goatlab.shape-space-report/1"
DEFAULT_MAX_COMPONENTS = 48
# Specificity measures the exact mean vertex distance to this many goats nearest in RMS distance.
_SPECIFICITY_CANDIDATES = 3


@dataclasses.dataclass
class LearnedSpace:
    """A shape space learned from rest-pose registrations, G goats, K components.

    ``model`` is a complete goat model: the mean as ``v_template``, the learned ``shapedirs`` and
    ``shape_std``, everything else (faces, rig, landmarks, keypoints, parts) from the base model.
    """

    model: ModelData
    goat_ids: tuple[str, ...]  # (G,) sorted
    scans_per_goat: np.ndarray  # (G,) int, registrations averaged into each goat
    goats: np.ndarray  # (G, N, 3) metres, each goat's mean rest shape, aligned onto the base template
    explained_variance: np.ndarray  # (K,) fraction of the goats' total variance per component

    @property
    def num_components(self) -> int:
        return self.model.num_betas


@dataclasses.dataclass
class SpaceEvaluation:
    """Compactness, generalisation and specificity for K = 1 .. K_max components."""

    components: np.ndarray  # (K,) int, 1 .. K_max
    compactness: np.ndarray  # (K,) cumulative fraction of the variance explained
    generalisation_mm: np.ndarray  # (K,) leave-one-goat-out mean vertex error; NaN beyond G - 2 components
    specificity_mm: np.ndarray  # (K,) mean distance of a random shape to its nearest training goat
    samples: int  # random shapes drawn for the specificity

    def to_json_dict(self) -> dict[str, Any]:
        """One row per K (JSON null where a figure is undefined)."""

        def num(x: float) -> float | None:
            return None if np.isnan(x) else round(float(x), 6)

        rows = [{"components": int(k), "compactness": num(c), "generalisation_mm": num(g), "specificity_mm": num(s)}
                for k, c, g, s in zip(self.components, self.compactness, self.generalisation_mm, self.specificity_mm)]  # fmt: skip
        return {"specificity_samples": self.samples, "by_components": rows}


def align_rigid(vertices: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rotate and translate each mesh onto ``target`` by least squares (Procrustes, no scale, no reflection).

    Args:
        vertices: (S, N, 3) metres, meshes in correspondence with ``target``.
        target: (N, 3) metres.

    Returns:
        (S, N, 3) the aligned meshes.
    """
    return np.stack([procrustes(v, target, reflection=False, translation=True, scale=False)[1] for v in vertices])


def average_per_goat(vertices: np.ndarray, goat_ids: Sequence[str]) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """Mean shape of each goat's registrations.

    Args:
        vertices: (S, N, 3) metres.
        goat_ids: (S,) the goat each registration shows.

    Returns:
        ids (G,) sorted, means (G, N, 3), and the number of registrations per goat (G,).
    """
    ids = np.asarray([str(g) for g in goat_ids])
    names, inverse, counts = np.unique(ids, return_inverse=True, return_counts=True)
    sums = np.zeros((len(names), *vertices.shape[1:]))
    np.add.at(sums, inverse, vertices)
    return tuple(str(n) for n in names), sums / counts[:, None, None], counts


def principal_components(goats: np.ndarray, max_components: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and PCA of goat shapes.

    Args:
        goats: (G, N, 3) metres, G >= 2.
        max_components: upper bound on K (K <= G - 1, the rank of G centred shapes).

    Returns:
        mean (N, 3), shapedirs (N, 3, K) each component scaled by its standard deviation, and
        shape_std (K,) metres RMS over vertices (see :func:`pca_shape_space`).
    """
    mean = goats.mean(axis=0)
    k = min(max_components, len(goats) - 1)
    shapedirs, shape_std = pca_shape_space(goats - mean, max_components=k, variance=1.0)
    return mean, shapedirs, shape_std


def learn_shape_space(
    rest_vertices: np.ndarray,
    goat_ids: Sequence[str],
    base: ModelData,
    max_components: int = DEFAULT_MAX_COMPONENTS,
    align: bool = True,
) -> LearnedSpace:
    """Learn a shape space from rest-pose registrations and make it a complete model.

    Args:
        rest_vertices: (S, N, 3) metres, registrations in the rest pose on ``base``'s topology.
        goat_ids: (S,) which goat each registration shows.
        base: the model the registrations were fitted with: its template is the alignment target,
            and its faces, rig, landmarks, keypoints and parts go into the new model.
        max_components: upper bound on K; K = min(max_components, goats - 1).
        align: align each mesh rigidly onto the base template first (registrations); False for meshes
            already in the model's frame, standing on the floor (synthetic rest meshes): Procrustes
            would centre a small goat on the template's centroid, lifting her hooves off the floor,
            and the components would carry that lift.

    Returns:
        The learned space; save ``.model`` with :func:`goatlab.model.save_model`.

    Raises:
        GoatlabInputError: meshes of another topology, fewer than two goats, a non-positive
            ``max_components``, or goats all of the same shape.
    """
    v = np.asarray(rest_vertices, dtype=np.float64)
    if v.ndim != 3 or v.shape[1:] != base.v_template.shape:
        raise GoatlabInputError(
            f"rest meshes of shape {v.shape[1:]} do not have the base model's topology {base.v_template.shape}"
        )
    if len(goat_ids) != len(v):
        raise ValueError(f"{len(goat_ids)} goat ids for {len(v)} meshes")
    if max_components < 1:
        raise GoatlabInputError(f"the number of components must be at least 1, got {max_components}")
    aligned = align_rigid(v, base.v_template.astype(np.float64)) if align else v
    ids, goats, counts = average_per_goat(aligned, goat_ids)
    if len(ids) < 2:
        raise GoatlabInputError(f"a shape space needs registrations of at least 2 goats, got {len(ids)} ({ids[0]})")
    total = float(((goats - goats.mean(axis=0)) ** 2).sum()) / len(goats)  # m^2 per goat
    if total == 0.0:
        raise GoatlabInputError(f"the {len(ids)} goats all have the same shape: nothing to learn")
    mean, shapedirs, shape_std = principal_components(goats, max_components)
    explained = (shapedirs**2).sum(axis=(0, 1)) / total
    f32 = np.float32
    extras = {
        **base.extras,
        "shape_space_method": np.array(
            "PCA of rest-pose registrations (goatlab.fit.shape_space): rigid Procrustes onto the base template, "
            "per-goat means, centred; shapedirs scaled by their standard deviations"
        ),
        "shape_space_goat_ids": np.array(ids),
        "shape_space_scans_per_goat": counts.astype(np.int32),
        "shape_space_explained_variance": explained.astype(f32),
        "joint_regressor_note": np.array(
            "J_regressor is the base model's (same topology); joints are regressed from the new mean surface"
        ),
    }
    model = dataclasses.replace(base, v_template=mean.astype(f32), shapedirs=shapedirs.astype(f32),
                                breed_names=None, breed_mean=None, breed_cov=None,
                                shape_std=shape_std.astype(f32), extras=extras)  # fmt: skip
    return LearnedSpace(model, ids, counts, goats, explained)


def project_betas(model: ModelData, vertices: np.ndarray) -> np.ndarray:
    """Least-squares betas of rest shapes in the model's shape space (no alignment is done).

    Args:
        vertices: (N, 3) or (B, N, 3) metres, in the model's frame.

    Returns:
        (K,) or (B, K) betas; ``v_template + shapedirs @ betas`` is the closest shape of the space.
    """
    v = np.asarray(vertices, dtype=np.float64)
    d = model.shapedirs.astype(np.float64).reshape(-1, model.num_betas)
    r = (v - model.v_template.astype(np.float64)).reshape(*v.shape[:-2], -1)
    betas = np.linalg.lstsq(d, r.reshape(-1, d.shape[0]).T, rcond=None)[0].T
    return betas.reshape(*v.shape[:-2], model.num_betas)


def _mean_vertex_error_mm(diff: np.ndarray) -> np.ndarray:
    """Mean over vertices of the length of flattened vertex differences (..., 3N) metres; millimetres (...)."""
    d = diff.reshape(*diff.shape[:-1], -1, 3)
    return 1000.0 * np.sqrt(np.einsum("...c,...c->...", d, d)).mean(axis=-1)


def generalisation(goats: np.ndarray, max_components: int) -> np.ndarray:
    """Leave-one-goat-out reconstruction error for K = 1 .. max_components.

    For each goat g the space is rebuilt from the others (mean and PCA) and g is reconstructed by
    least-squares projection onto the first K components. The rebuilds use the dual form of the
    PCA: the eigenvectors of the others' centred (G-1, G-1) Gram matrix span the same components as
    the SVD of :func:`principal_components`, and the Gram matrix of all goats is computed once, so
    leaving out each of tens of goats takes seconds.

    Args:
        goats: (G, N, 3) metres, aligned goat shapes, G >= 3.
        max_components: largest K evaluated.

    Returns:
        (max_components,) mean vertex error in mm averaged over the goats; NaN for K > G - 2 (the
        most a space of G - 1 goats has).
    """
    g = len(goats)
    x = goats.reshape(g, -1)
    x = x - x.mean(axis=0)  # translation-free: every residual below is a combination with zero sum
    gram = x @ x.T
    k = min(max_components, g - 2)
    h = np.eye(g - 1) - 1.0 / (g - 1)  # centring on the others
    errors = np.full((g, max_components), np.nan)
    for i in range(g):
        o = np.delete(np.arange(g), i)
        gram_o = gram[np.ix_(o, o)]
        lam, u = np.linalg.eigh(h @ gram_o @ h)
        lam, u = lam[::-1][:k], u[:, ::-1][:, :k]  # largest first
        # The others about their mean m: xo = H x[o]; goat i about m: r = x[i] - m, whose products with
        # them are xo r = H (gram[o, i] - gram_o.mean(1)). Unit component j is xo.T u_j / sqrt(lam_j),
        # so r's part along it is xo.T u_j (u_j . xo r) / lam_j.
        xo_r = h @ (gram[o, i] - gram_o.mean(axis=1))
        coef = np.divide(u.T @ xo_r, lam, out=np.zeros_like(lam), where=lam > tol.ZERO * lam[0])
        w = np.cumsum(u * coef, axis=1)  # (G-1, k): reconstruction K is xo.T w[:, K-1] + m
        # residual = x[i] - m - xo.T w = x[i] - x[o].T (w + (1 - sum w) / (G-1)), as weights a on all goats
        a = np.zeros((g, k))
        a[i] = 1.0
        a[o] = -(w + (1.0 - w.sum(axis=0)) / (g - 1))
        errors[i, :k] = _mean_vertex_error_mm((x.T @ a).T)
    return errors.mean(axis=0)


def reconstruction_error(meshes: np.ndarray, mean: np.ndarray, shapedirs: np.ndarray, align: bool = True) -> np.ndarray:
    """Error of shapes the space never saw, for K = 1 .. K_max: each mesh rigidly aligned onto
    ``mean`` (:func:`align_rigid`; ``align=False`` for a space learned without alignment, meshes in
    its frame), reconstructed by least squares from the first K components.

    Args:
        meshes: (S, N, 3) metres, in correspondence with ``mean``.
        mean: (N, 3) metres, the space's mean (betas = 0).
        shapedirs: (N, 3, K_max) metres per unit beta.

    Returns:
        (K_max,) mean vertex error, mm, averaged over the meshes.
    """
    m = np.asarray(meshes, dtype=np.float64)
    x = ((align_rigid(m, mean) if align else m) - mean).reshape(len(meshes), -1)
    d = shapedirs.astype(np.float64).reshape(x.shape[1], -1)
    out = np.empty(d.shape[1])
    for k in range(1, d.shape[1] + 1):
        coef = np.linalg.lstsq(d[:, :k], x.T, rcond=None)[0]
        out[k - 1] = _mean_vertex_error_mm(x - (d[:, :k] @ coef).T).mean()
    return out


def specificity(
    goats: np.ndarray, mean: np.ndarray, shapedirs: np.ndarray, samples: int = 100, seed: int = 0
) -> np.ndarray:
    """Distance of random shapes of the space to the nearest training goat, for K = 1 .. K_max.

    Shapes ``mean + shapedirs[:, :, :K] @ betas`` with betas ~ N(0, 1) (the same draws for every K);
    the nearest goat is sought among the few nearest in RMS distance and measured as mean vertex
    distance.

    Args:
        goats: (G, N, 3) metres, the training goats (aligned).
        mean: (N, 3) metres.
        shapedirs: (N, 3, K_max) metres per unit beta.
        samples: random shapes drawn.
        seed: seed of the draws.

    Returns:
        (K_max,) mean over the samples of the distance to the nearest goat, mm.
    """
    x = (goats - mean).reshape(len(goats), -1)  # (G, 3N)
    d = shapedirs.astype(np.float64).reshape(x.shape[1], -1)  # (3N, K)
    x_norm2 = (x**2).sum(axis=1)
    proj, gram = x @ d, d.T @ d  # (G, K), (K, K)
    betas = np.random.default_rng(seed).standard_normal((samples, d.shape[1]))
    c = min(_SPECIFICITY_CANDIDATES, len(goats))
    # The exact distances in float32: their rounding (1e-8 m) is far below the millimetres they measure.
    x32, d32 = x.astype(np.float32), d.astype(np.float32)
    y = np.zeros((samples, x.shape[1]), dtype=np.float32)
    out = np.empty(d.shape[1])
    for k in range(1, d.shape[1] + 1):
        b = betas[:, :k]
        y += np.outer(b[:, -1], d32[:, k - 1])  # (M, 3N) the samples with k components
        rms2 = np.einsum("mi,ij,mj->m", b, gram[:k, :k], b)[:, None] - 2.0 * b @ proj[:, :k].T + x_norm2[None]
        cand = np.argsort(rms2, axis=1)[:, :c]  # (M, c)
        dist = np.stack([_mean_vertex_error_mm(y - x32[cand[:, j]]) for j in range(c)], axis=1)
        out[k - 1] = dist.min(axis=1).mean()
    return out


def evaluate_space(space: LearnedSpace, samples: int = 100, seed: int = 0) -> SpaceEvaluation:
    """Compactness, generalisation (needs 3 goats or more; NaN otherwise) and specificity of ``space``."""
    k = space.num_components
    gen = generalisation(space.goats, k) if len(space.goats) >= 3 else np.full(k, np.nan)
    return SpaceEvaluation(
        components=np.arange(1, k + 1),
        compactness=np.cumsum(space.explained_variance),
        generalisation_mm=gen,
        specificity_mm=specificity(space.goats, space.goats.mean(axis=0), space.model.shapedirs, samples, seed),
        samples=samples,
    )


def rest_shapes_from_fits(
    paths: Iterable[str | os.PathLike], base: ModelData
) -> tuple[np.ndarray, list[str], list[Path]]:
    """The rest meshes of fit folders, for :func:`learn_shape_space`.

    Args:
        paths: fit folders, or folders searched recursively for them.
        base: the model the fits were made with (their ``rest.ply`` must have its topology).

    Returns:
        vertices (S, N, 3) metres, the goat of each fit (``source.goat_id``, else its folder's
        name), and the fit folders.

    Raises:
        GoatlabInputError: no fit folders, a broken fit, a ``rest.ply`` of another topology.
    """
    dirs = find_fit_dirs(paths)
    fits = [read_fit_dir(d) for d in dirs]
    for d, fit in zip(dirs, fits):
        if len(fit.pose) != base.num_joints:
            raise GoatlabInputError(f"{d / FIT_JSON}: the fit poses {len(fit.pose)} joints but the model has "
                                    f"{base.num_joints}: made with another model? (give it with --model)")  # fmt: skip
    ids = [fit_goat_id(d, fit) for d, fit in zip(dirs, fits)]
    return np.stack([read_rest_vertices(d, base) for d in dirs]), ids, dirs


def space_report(space: LearnedSpace, evaluation: SpaceEvaluation) -> dict[str, Any]:
    """The learned space and its evaluation as JSON content (``<model>.report.json``)."""
    return {
        "format": REPORT_FORMAT,
        "goats": len(space.goat_ids),
        "scans": int(space.scans_per_goat.sum()),
        "components": space.num_components,
        "scans_per_goat": {g: int(n) for g, n in zip(space.goat_ids, space.scans_per_goat)},
        "explained_variance": [round(float(v), 8) for v in space.explained_variance],
        **evaluation.to_json_dict(),
    }
