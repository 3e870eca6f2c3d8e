"""The goat's own shape prior, from her herd records: her last good shape, so that a second visit
measures what changed rather than starting from the population again.

Which records (of the goat, measured at or before ``when``, quality ``good``), best first:

1. her latest good registration (``register``: a corridor scan seen from every side), alone;
2. else her latest good single-view fits (``fit-rgbd``; ``live`` records keep no fit folder yet),
   up to :data:`MAX_SINGLE_VIEW_RECORDS`, combined as the product of their Gaussians (visits differ
   in view and pose, so their errors are taken as independent).

A record is skipped, with one line saying why (:attr:`GoatPrior.skipped`), when its fit folder is
missing or unreadable, or was made with another model's topology or number of joints (its shape
cannot be put into this model's space). Skipped records fall through to the next source; with none
left the caller's fallback prior (the breed's or the population's) is kept, with a note.

Each record's shape in this model's space (standard-normal betas, ``K`` of them):

- the mean: a single-view fit's betas when ``fit.json``'s ``shape_space`` is this model's
  (:meth:`goatlab.model.model_file.ModelData.shape_space_id`), with the fit's global scale folded
  in (the least-squares betas of ``scale * (template + shapedirs @ betas)``: equal to the betas at
  scale 1); else (a registration, whose detail stage moved her surface past the space so that its
  betas are not her shape; another space of the same topology; a fit from before ``shape_space``
  was recorded) its ``rest.ply`` rigidly aligned (no scaling: the size is the goat's) and projected
  (:func:`goatlab.fit.shape_space.project_betas`), the two solved together (:func:`project_aligned`);
- the covariance: the fit's posterior (``fit.json``'s ``shape_cov`` over betas and log scale,
  single-view fits) carried through the folding of the scale, in this space only; plus a floor for what the fit does not see,
  per component ``k`` ``(floor_mm / shape_std_k)^2`` with :data:`REGISTRATION_SHAPE_MM` or
  :data:`SINGLE_VIEW_SHAPE_MM` (each record its own); plus growth over the months since the record
  (:func:`growth_cov`). Several records: :func:`combine`.

The result's eigenvalues are capped at 1: a goat's prior is never looser than the population's
N(0, I) (a record years old keeps her mean but hardly constrains her).

The scale: single-view fits also fit a global scale (pulled to 1: size belongs to the shape space);
the goat prior constrains the betas only (her size is folded into them) and leaves the scale to its
own prior (``scale_to_one`` in the fit, 5 % in the std).
"""

from __future__ import annotations

import dataclasses
import datetime
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from goatlab import tolerances as tol

from goatlab.fit.fit_dir import FIT_JSON, read_fit_dir, read_rest_vertices
from goatlab.fit.shape_space import align_rigid, project_betas
from goatlab.herd.records import HerdDB, HerdRecord, now_utc, parse_when
from goatlab.io.errors import GoatlabInputError
from goatlab.model.model_file import ModelData
from goatlab.model.pca import ShapePrior
from goatlab.template.anatomy import GROWTH_PER_MONTH

REGISTRATION_COMMANDS = ("register",)
SINGLE_VIEW_COMMANDS = ("fit-rgbd", "live")
MAX_SINGLE_VIEW_RECORDS = 3
# What a record's fit does not see, mm RMS over the body per shape component (the floor of its
# covariance): a registration's chamfer against a fused scan is about 2-3 mm; a single view sees one
# flank and leaves 3.6 mm of chamfer (goatlab.fit.uncertainty.TYPICAL_CHAMFER_MM) and 6-28 mm of
# model error in the measures, so the floor is twice a registration's. Choices, not measurements.
REGISTRATION_SHAPE_MM = 3.0
SINGLE_VIEW_SHAPE_MM = 6.0
# Growth between the record and the fit: the linear size may grow by up to GROWTH_PER_MONTH a month
# (0.9 %, a growing doe; goatlab.template.anatomy) or not at all (an adult): a variance of that
# month's growth direction times months squared; and body condition, a random walk of this many mm RMS
# per component (a variance of its square a month). Choices, not measurements.
CONDITION_MM_PER_MONTH = 2.0
DAYS_PER_MONTH = 30.4375
ALIGN_ITERATIONS = 20  # Gauss-Newton steps of another model's rest mesh onto this space (project_aligned)


@dataclasses.dataclass(frozen=True)
class RecordShape:
    """One record's shape in the model's space (betas, standard-normal units).

    Attributes:
        record: the herd record.
        mean: (K,) betas, the record's scale folded in.
        cov: (K, K) the fit's posterior (zeros when it stored none) plus the floor; no growth yet.
        months: from the record's measurement to the prior's time.
        how: ``"betas"`` (same shape space) or ``"projected"`` (rest.ply projected).
    """

    record: HerdRecord
    mean: np.ndarray
    cov: np.ndarray
    months: float
    how: str


@dataclasses.dataclass(frozen=True)
class GoatPrior:
    """What :func:`goat_prior` built: the prior to fit under and what it came from.

    Attributes:
        goat_id: the goat.
        prior: her own prior, or the fallback when no record was usable.
        used: the records it was built from (empty: the fallback).
        skipped: one line per record tried and not used, naming it and why.
    """

    goat_id: str
    prior: ShapePrior
    used: tuple[RecordShape, ...]
    skipped: tuple[str, ...]

    @property
    def from_herd(self) -> bool:
        return bool(self.used)

    def note(self) -> str:
        """One line for the user: which prior, from what (or why none of hers)."""
        skipped = f"; skipped {len(self.skipped)}: {' '.join(self.skipped)}" if self.skipped else ""
        if not self.used:
            return f"goat {self.goat_id}: no usable good record in the herd file, fitting under the {self.prior.name} prior{skipped}"
        return f"fitting under goat {self.goat_id}'s own shape prior, {self.prior.name[len('goat:'):]}{skipped}"


def months_between(earlier: str, later: str) -> float:
    """Months (:data:`DAYS_PER_MONTH` days) from one ISO 8601 time to another; 0 when ``later`` is not later."""
    days = (datetime.datetime.fromisoformat(later) - datetime.datetime.fromisoformat(earlier)).total_seconds() / 86400
    return max(0.0, days / DAYS_PER_MONTH)


def component_var(model: ModelData, mm: float) -> np.ndarray:
    """(K,) the variance, in each component's standard-normal units, of ``mm`` RMS over the body."""
    return (mm / (1000.0 * model.shape_std.astype(np.float64))) ** 2


def growth_direction(model: ModelData) -> np.ndarray:
    """(K,) the betas of one month's growth of the mean goat (its size times 1 + GROWTH_PER_MONTH)."""
    return project_betas(model, model.v_template.astype(np.float64) * (1.0 + GROWTH_PER_MONTH))


def growth_cov(model: ModelData, months: float) -> np.ndarray:
    """(K, K) how much a goat's shape may change in ``months``: growth of 0 to
    :data:`~goatlab.template.anatomy.GROWTH_PER_MONTH` a month (its direction's outer product times
    ``months``^2) plus body condition's random walk (:data:`CONDITION_MM_PER_MONTH`)."""
    g = growth_direction(model) * months
    return np.outer(g, g) + np.diag(component_var(model, CONDITION_MM_PER_MONTH) * months)


def project_aligned(model: ModelData, rest: np.ndarray, iterations: int = ALIGN_ITERATIONS) -> np.ndarray:
    """(K,) the betas of a rest mesh (N, 3) metres of another model (same topology, any rigid
    placement): the least squares of ``R rest + t = template + shapedirs @ betas`` over the rotation,
    translation and betas together (Gauss-Newton from the rigid alignment to the template; no
    scaling: the size is the goat's). Alignment and projection in turn converge slowly, as some shape
    components move the body's centroid."""
    v = np.asarray(rest, dtype=np.float64)
    template = model.v_template.astype(np.float64)
    dirs = model.shapedirs.astype(np.float64).reshape(-1, model.num_betas)
    moved = align_rigid(v[None], template)[0]
    betas = project_betas(model, moved)
    for _ in range(iterations):
        r = (moved - template).reshape(-1) - dirs @ betas
        cross = np.zeros((len(moved), 3, 3))  # d (w x p) / d w = -[p]_x
        cross[:, 0, 1], cross[:, 0, 2], cross[:, 1, 2] = moved[:, 2], -moved[:, 1], moved[:, 0]
        cross[:, 1, 0], cross[:, 2, 0], cross[:, 2, 1] = -moved[:, 2], moved[:, 1], -moved[:, 0]
        jac = np.hstack([cross.reshape(-1, 3), np.tile(np.eye(3), (len(moved), 1)), -dirs])
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        moved = moved @ Rotation.from_rotvec(step[:3]).as_matrix().T + step[3:6]
        betas = betas + step[6:]
        if np.abs(step).max() < tol.UNIT:
            break
    return project_betas(model, moved)


def record_shape(record: HerdRecord, model: ModelData, when: str) -> RecordShape:
    """A record's shape in ``model``'s space (no growth yet).

    Raises:
        GoatlabInputError: why the record cannot be used (no fit folder, a missing or broken one, a
            fit of another model's topology or joints), naming its fit folder.
    """
    if not record.result:
        raise GoatlabInputError("no fit folder recorded")
    folder = Path(record.result)
    fit = read_fit_dir(folder)
    if len(fit.pose) != model.num_joints:
        raise GoatlabInputError(f"{folder / FIT_JSON}: made with another model ({len(fit.pose)} joints, this model "
                                f"has {model.num_joints})")  # fmt: skip
    k = model.num_betas
    floor_mm = REGISTRATION_SHAPE_MM if record.command in REGISTRATION_COMMANDS else SINGLE_VIEW_SHAPE_MM
    cov = np.diag(component_var(model, floor_mm))
    # A registration's betas are not her shape: its detail stage moved the surface past the space,
    # so her registered surface is projected (the closest shape the space holds); a single-view
    # fit's betas are, and carry their posterior.
    if record.command not in REGISTRATION_COMMANDS and fit.shape_space == model.shape_space_id() and len(fit.betas) == k:
        # scale * (template + shapedirs @ b) = template + shapedirs @ (scale b + (scale - 1) c) + what
        # the space cannot hold, c the betas of the template itself: the scale folded in
        c = project_betas(model, 2.0 * model.v_template.astype(np.float64))
        mean, how = fit.scale * fit.betas + (fit.scale - 1.0) * c, "betas"
        if fit.shape_cov is not None:  # through d mean / d (betas, log scale) = scale [I, betas + c]
            jac = fit.scale * np.hstack([np.eye(k), (fit.betas + c)[:, None]])
            cov = cov + jac @ fit.shape_cov @ jac.T
    else:
        try:
            rest = read_rest_vertices(folder, model)
        except GoatlabInputError:
            raise GoatlabInputError(f"{folder}: made with another model (its rest.ply is not this model's "
                                    "topology)") from None  # fmt: skip
        mean, how = project_aligned(model, rest), "projected"
    return RecordShape(record, mean, cov, months_between(record.measured_at, when), how)


def combine(shapes: Sequence[RecordShape], model: ModelData) -> tuple[np.ndarray, np.ndarray]:
    """(K,) mean and (K, K) covariance of records' shapes, each grown to the prior's time
    (:func:`growth_cov`): the product of their Gaussians (one record: its own), eigenvalues capped at 1."""
    precision = np.zeros((model.num_betas, model.num_betas))
    weighted = np.zeros(model.num_betas)
    for s in shapes:
        p = np.linalg.inv(s.cov + growth_cov(model, s.months))
        precision += p
        weighted += p @ s.mean
    cov = np.linalg.inv(precision)
    mean = cov @ weighted
    values, vectors = np.linalg.eigh(0.5 * (cov + cov.T))
    return mean, (vectors * np.minimum(values, 1.0)) @ vectors.T


def goat_prior(
    db_path: str | os.PathLike, goat_id: str, model: ModelData, when: str | None = None,
    fallback: ShapePrior | None = None,
) -> GoatPrior:  # fmt: skip
    """The goat's own shape prior in ``model``'s space, from her records in the herd file ``db_path``
    (see the module's docstring for which records, and how).

    Args:
        db_path: the herd file; one not made yet holds no records.
        goat_id: the goat.
        model: the model the new fit uses (its space, its topology and joints).
        when: the new measurement's time (ISO 8601 or ``YYYY-MM-DD``; default now): records after it
            are not used, and growth is counted to it.
        fallback: the prior when no record is usable (default: the population's).

    Raises:
        GoatlabInputError: a file that is not a herd file.
    """
    when = parse_when(when) if when else now_utc()
    fallback = ShapePrior() if fallback is None else fallback
    path = Path(db_path)
    records: list[HerdRecord] = []
    if path.exists() and path.stat().st_size:
        with HerdDB(path, create=False) as db:
            records = db.records(goat_id)
    at = datetime.datetime.fromisoformat(when)
    good = [r for r in records if r.quality == "good" and datetime.datetime.fromisoformat(r.measured_at) <= at]
    good.sort(key=lambda r: (r.measured_at, r.id or 0), reverse=True)  # latest first
    skipped: list[str] = []

    def usable(candidates: list[HerdRecord], most: int) -> list[RecordShape]:
        shapes = []
        for r in candidates:
            if len(shapes) == most:
                break
            try:
                shapes.append(record_shape(r, model, when))
            except GoatlabInputError as e:
                skipped.append(f"record {r.id} ({r.command} {r.measured_at[:10]}): {e}.")
        return shapes

    shapes = usable([r for r in good if r.command in REGISTRATION_COMMANDS], 1)
    if not shapes:
        shapes = usable([r for r in good if r.command in SINGLE_VIEW_COMMANDS], MAX_SINGLE_VIEW_RECORDS)
    if not shapes:
        return GoatPrior(goat_id, fallback, (), tuple(skipped))
    mean, cov = combine(shapes, model)
    commands = "/".join(dict.fromkeys(s.record.command for s in shapes))
    n = len(shapes)
    name = f"goat:{goat_id} ({commands} {shapes[0].record.measured_at[:10]}, {n} record{'s' if n > 1 else ''})"
    from_registration = shapes[0].record.command in REGISTRATION_COMMANDS  # a registration is used alone
    return GoatPrior(goat_id, ShapePrior(name, mean, cov, sees_far_side=from_registration), tuple(shapes), tuple(skipped))


@dataclasses.dataclass(frozen=True)
class PriorChoice:
    """The prior a fit runs under, and the note line that says which and why (None: nothing to say)."""

    prior: ShapePrior
    note: str | None


def choose_prior(
    model: ModelData, breed: str | None = None, herd: str | os.PathLike | None = None, goat_id: str | None = None,
    when: str | None = None, model_source: str = "the shipped model",
) -> PriorChoice:  # fmt: skip
    """What ``fit-rgbd``, ``register`` and the live app fit under: the goat's own prior when a herd
    file and her ID are given (:func:`goat_prior`), with ``breed``'s (else the population's) as its
    fallback; without them ``breed``'s or the population's. The goat prior wins over ``breed``.

    Raises:
        GoatlabInputError: an unknown ``breed`` (naming ``model_source``), a herd file that is not one.
    """
    base = ShapePrior.of_model(model, breed, model_source)
    if herd is None or goat_id is None:
        return PriorChoice(base, None)
    built = goat_prior(herd, goat_id, model, when, fallback=base)
    also = f" (--breed {breed} is the fallback)" if built.from_herd and breed else ""
    return PriorChoice(built.prior, built.note() + also)
