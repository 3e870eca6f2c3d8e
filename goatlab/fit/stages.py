"""Stages of an optimisation as data: which parameters are free, the term weights, the step size and
the stopping rule. The GUI shows and edits them, the benchmarks compare them.

Term weights are dimensionless: every squared residual is divided by (1 cm)^2 before it is weighted,
so a weight of 1 on a term means "1 cm of that residual costs 1". The scale parameter's two priors are
``scale_to_umeyama`` (the log scale against the landmarks' similarity, registration) and
``scale_to_one`` (against 1: size belongs to the shape space, single view).

A stage file (``goatlab register --stages``, ``goatlab fit-rgbd --stages``) holds stages as JSON::

    {"format": "goatlab.stages/1",
     "stages": [{"name": "pose", "free": ["orient", "transl", "scale", "pose", "betas"],
                 "weights": {"landmark": 0.3, "scan_to_model": 1.0, ...}, "lr": 0.01, "max_iters": 200, ...}]}

each stage with the fields of :class:`Stage` (``name``, ``free`` and ``weights`` required, the others
default as there); :func:`read_stage_file` refuses anything else with one line naming the file.

The default schedules are here too: the registration's (:data:`REGISTRATION_STAGES`) and the single
view's (:data:`RGBD_STAGES` cold, :data:`TRACK_STAGE` tracking, :data:`RECOVER_STAGE` recovery).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from goatlab.io.atomic import atomic_write_text
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import check_format, read_json_format

PARAMETERS = ("orient", "transl", "scale", "pose", "betas", "displacements", "detail")
PRIOR_TERMS = ("collision", "pose_limits", "pose_l2", "shape")  # both fits have these
REGISTRATION_TERMS = (
    "landmark", "scan_to_model", "model_to_scan", "scale_to_umeyama", *PRIOR_TERMS, "laplacian", "edge", "normal",
)  # fmt: skip
SINGLE_VIEW_TERMS = (
    "depth", "model_to_depth", "depth_normal", "silhouette", "coverage", "keypoints", "ground", "scale_to_one",
    *PRIOR_TERMS, "detail_size", "detail_smooth",
)  # fmt: skip
TERMS = (*REGISTRATION_TERMS, *(t for t in SINGLE_VIEW_TERMS if t not in PRIOR_TERMS))
# A registration moves every vertex (displacements); the subset fit of a single view moves the
# surface by the smooth detail fields alone (goatlab.model.detail_basis).
REGISTRATION_PARAMETERS = tuple(p for p in PARAMETERS if p != "detail")
SINGLE_VIEW_PARAMETERS = tuple(p for p in PARAMETERS if p != "displacements")
STAGES_FORMAT = "goatlab.stages/1"
SOLVERS = ("adam", "gauss_newton")  # a stage's optimiser (Stage.solver)
GAUSS_NEWTON_PARAMETERS = ("orient", "transl", "pose")  # what a gauss_newton stage may free (goatlab.fit.gauss_newton)
RESERVED_NAMES = ("setup", "metrics", "total")  # a fit's timings_s has these beside one entry per stage


@dataclasses.dataclass(frozen=True)
class Stage:
    """One stage of a fit.

    Attributes:
        name: shown in logs and the GUI.
        free: the parameters optimised (see PARAMETERS); the others stay fixed.
        weights: weight per term (see TERMS); absent terms are off.
        lr: Adam step size (radians for pose, metres for translation and displacements, 1 for betas,
            1 cm RMS for detail coefficients).
        max_iters: hard cap on iterations.
        patience: stop when the loss has not improved by ``tol`` (relative) in this many iterations.
        tol: relative improvement that counts.
        match_every: refresh nearest-neighbour correspondences every this many iterations.
        max_distance: correspondences further apart are ignored (metres).
        sigma: the robust kernel's scale (metres).
        num_betas: shape components used (None: all of the model's).
        part_stiffness: multiplier of the Laplacian term per part name (others 1); the edge and
            normal terms are not scaled.
        lr_scale: multiplier of ``lr`` per parameter (betas are in standard deviations and must
            travel a few units in a stage, where a joint moves a few tenths of a radian).
        solver: ``adam`` (first-order, any parameters; ``lr`` its step) or ``gauss_newton``
            (Levenberg-Marquardt on the pose alone, :data:`GAUSS_NEWTON_PARAMETERS`, of a single-view
            fit: :mod:`goatlab.fit.gauss_newton`; ``lr`` unused), a few iterations where Adam needs ten.
    """

    name: str
    free: tuple[str, ...]
    weights: Mapping[str, float]
    lr: float = 0.01
    max_iters: int = 200
    patience: int = 20
    tol: float = 1e-3
    match_every: int = 10
    max_distance: float = 0.08
    sigma: float = 0.02
    num_betas: int | None = None
    part_stiffness: Mapping[str, float] = dataclasses.field(default_factory=dict)
    lr_scale: Mapping[str, float] = dataclasses.field(default_factory=lambda: {"betas": 5.0})
    solver: str = "adam"

    def __post_init__(self) -> None:
        bad = [p for p in self.free if p not in PARAMETERS] + [t for t in self.weights if t not in TERMS]
        if bad:
            raise ValueError(f"stage {self.name!r}: unknown parameters or terms {bad}")
        if self.solver not in SOLVERS:
            raise ValueError(f"stage {self.name!r}: unknown solver {self.solver!r}")
        if self.solver == "gauss_newton" and any(p not in GAUSS_NEWTON_PARAMETERS for p in self.free):
            raise ValueError(f"stage {self.name!r}: a gauss_newton stage frees {', '.join(GAUSS_NEWTON_PARAMETERS)} only")

    def weight(self, term: str) -> float:
        return float(self.weights.get(term, 0.0))

    def to_json(self) -> dict:
        """The stage as a JSON object (every field; :meth:`from_json` reads it back)."""
        d = dataclasses.asdict(self)
        d["free"] = list(self.free)
        d["weights"], d["part_stiffness"] = dict(self.weights), dict(self.part_stiffness)
        d["lr_scale"] = dict(self.lr_scale)
        return d

    @classmethod
    def from_json(
        cls, data: Any, source: str = "stage", terms: Sequence[str] = TERMS, parameters: Sequence[str] = PARAMETERS,
        solvers: Sequence[str] = SOLVERS,
    ) -> Stage:  # fmt: skip
        """A stage from :meth:`to_json`'s object; absent optional fields take their defaults.

        Args:
            source: names the stage in messages ("stages.json: stage 2").
            terms: the terms the fit computes (:data:`REGISTRATION_TERMS`, :data:`SINGLE_VIEW_TERMS`).
            parameters: the parameters it can free.
            solvers: the solvers it runs (a registration's: adam; a single view's: :data:`SOLVERS`).

        Raises:
            GoatlabInputError: one line naming ``source`` and the stage: not an object, an unknown or
                missing key, an unknown parameter or term, a value of the wrong type, a negative
                weight, a step size, iteration count, patience, refresh interval, distance or kernel
                scale that is not positive, a tolerance outside [0, 1), a solver the fit does not run
                or a gauss_newton stage that frees more than the pose.
        """
        if not isinstance(data, dict):
            raise GoatlabInputError(f"{source}: a stage must be a JSON object, got {_kind(data)}")
        name = data.get("name")
        if not isinstance(name, str) or not name.strip():
            raise GoatlabInputError(f"{source}: 'name' must be a non-empty string, got {_kind(name)}")
        if name in RESERVED_NAMES:
            raise GoatlabInputError(f"{source}: the stage name {name!r} is taken (a fit's timings has "
                                    f"{', '.join(RESERVED_NAMES)}); choose another")  # fmt: skip
        where = f"{source} {name!r}"
        fields = [f.name for f in dataclasses.fields(cls)]
        unknown = [k for k in data if k not in fields]
        if unknown:
            raise GoatlabInputError(f"{where}: unknown key {unknown[0]!r} (a stage has {', '.join(fields)})")
        missing = [k for k in ("free", "weights") if k not in data]
        if missing:
            raise GoatlabInputError(f"{where}: lacks {' and '.join(repr(k) for k in missing)}")
        free = data["free"]
        if not isinstance(free, list) or not free or not all(isinstance(p, str) for p in free):
            raise GoatlabInputError(f"{where}: 'free' must be a non-empty list of parameter names "
                                    f"({', '.join(parameters)}), got {_kind(free)}")  # fmt: skip
        bad = [p for p in free if p not in parameters]
        if bad:
            raise GoatlabInputError(f"{where}: 'free' names {bad[0]!r}, not a parameter of this fit "
                                    f"({', '.join(parameters)})")  # fmt: skip
        if len(set(free)) < len(free):
            raise GoatlabInputError(f"{where}: 'free' names a parameter twice")
        kw: dict[str, Any] = {"name": name, "free": tuple(free)}
        kw["weights"] = _number_map(data["weights"], "weights", "term", terms, where, positive=False)
        kw["part_stiffness"] = _number_map(data.get("part_stiffness", {}), "part_stiffness", "part", None, where,
                                           positive=False)  # fmt: skip
        if "lr_scale" in data:
            kw["lr_scale"] = _number_map(data["lr_scale"], "lr_scale", "parameter", parameters, where, positive=True)
        for key in ("lr", "max_distance", "sigma"):
            if key in data:
                kw[key] = _number(data[key], key, where, positive=True)
        if "tol" in data:
            kw["tol"] = _number(data["tol"], "tol", where, positive=False)
            if kw["tol"] >= 1:
                raise GoatlabInputError(f"{where}: 'tol' (a relative improvement) must be below 1, got {kw['tol']!r}")
        for key in ("max_iters", "patience", "match_every"):
            if key in data:
                kw[key] = _count(data[key], key, where, lowest=1)
        if data.get("num_betas") is not None:
            kw["num_betas"] = _count(data["num_betas"], "num_betas", where, lowest=0)
        if "solver" in data:
            if data["solver"] not in solvers:
                raise GoatlabInputError(f"{where}: 'solver' must be {' or '.join(solvers)} in this fit, "
                                        f"got {data['solver']!r}")  # fmt: skip
            kw["solver"] = data["solver"]
            bad = [p for p in free if p not in GAUSS_NEWTON_PARAMETERS]
            if kw["solver"] == "gauss_newton" and bad:
                raise GoatlabInputError(f"{where}: a gauss_newton stage frees {', '.join(GAUSS_NEWTON_PARAMETERS)} "
                                        f"only, not {bad[0]!r}")  # fmt: skip
        return cls(**kw)


def _kind(value: Any) -> str:
    """What a JSON value is, for a message."""
    names = {list: "a list", dict: "an object", str: "a string", bool: "a boolean", type(None): "null"}
    return names.get(type(value), repr(value))


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _number(value: Any, key: str, where: str, positive: bool) -> float:
    """A finite number, positive (or not negative)."""
    if not _is_number(value) or (value <= 0 if positive else value < 0):
        want = "a positive number" if positive else "a number of at least 0"
        raise GoatlabInputError(f"{where}: {key!r} must be {want}, got {_kind(value)}")
    return float(value)


def _count(value: Any, key: str, where: str, lowest: int) -> int:
    """A whole number of at least ``lowest``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < lowest:
        raise GoatlabInputError(f"{where}: {key!r} must be a whole number of at least {lowest}, got {_kind(value)}")
    return value


def _number_map(value: Any, key: str, what: str, known: Sequence[str] | None, where: str, positive: bool) -> dict:
    """An object of numbers by name (names among ``known`` unless None)."""
    if not isinstance(value, dict):
        raise GoatlabInputError(f"{where}: {key!r} must be an object of numbers by {what} name, got {_kind(value)}")
    for k, v in value.items():
        if known is not None and k not in known:
            raise GoatlabInputError(f"{where}: {key!r} names {k!r}, not a {what} of this fit ({', '.join(known)})")
        _number(v, f"{key}.{k}", where, positive)
    return {k: float(v) for k, v in value.items()}


def check_part_names(stages: Sequence[Stage], part_names: Sequence[str], source: str = "stages") -> None:
    """Refuse stages whose ``part_stiffness`` names a part the model lacks.

    Raises:
        GoatlabInputError: naming ``source``, the stage and the part.
    """
    known = [str(n) for n in part_names]
    for stage in stages:
        bad = [n for n in stage.part_stiffness if n not in known]
        if bad:
            raise GoatlabInputError(f"{source}: stage {stage.name!r}: part_stiffness names {bad[0]!r}, not a part "
                                    f"of the model ({', '.join(known)})")  # fmt: skip


def stages_from_json(
    data: Any, source: str = "stages", terms: Sequence[str] = TERMS, parameters: Sequence[str] = PARAMETERS,
    solvers: Sequence[str] = SOLVERS,
) -> tuple[Stage, ...]:  # fmt: skip
    """The stages of a stage file's content (:data:`STAGES_FORMAT`).

    Raises:
        GoatlabInputError: naming ``source``: another format, unknown keys, no stages, two stages of
            one name, or a bad stage (:meth:`Stage.from_json`).
    """
    data = check_format(data, STAGES_FORMAT, source)
    unknown = [k for k in data if k not in ("format", "stages", "description")]
    if unknown:
        raise GoatlabInputError(f"{source}: unknown key {unknown[0]!r} (a stage file has format, stages, description)")
    entries = data.get("stages")
    if not isinstance(entries, list) or not entries:
        raise GoatlabInputError(f"{source}: 'stages' must be a non-empty list of stages, got {_kind(entries)}")
    stages = tuple(Stage.from_json(e, f"{source}: stage {i + 1}", terms, parameters, solvers)
                   for i, e in enumerate(entries))  # fmt: skip
    names = [s.name for s in stages]
    twice = next((n for n in names if names.count(n) > 1), None)
    if twice is not None:
        raise GoatlabInputError(f"{source}: two stages are named {twice!r} (the fit's timings and log go by name)")
    return stages


def stages_to_json(stages: Sequence[Stage], description: str | None = None) -> dict:
    """A stage file's content (:func:`stages_from_json` reads it back)."""
    data: dict[str, Any] = {"format": STAGES_FORMAT}
    if description is not None:
        data["description"] = description
    data["stages"] = [s.to_json() for s in stages]
    return data


def read_stage_file(
    path: str | os.PathLike, terms: Sequence[str] = TERMS, parameters: Sequence[str] = PARAMETERS,
    solvers: Sequence[str] = SOLVERS,
) -> tuple[Stage, ...]:  # fmt: skip
    """The stages of a stage file (see the module's docstring).

    Args:
        terms, parameters: what the fit that will run them computes and can free (a registration's:
            :data:`REGISTRATION_TERMS`; a single view's: :data:`SINGLE_VIEW_TERMS`,
            :data:`SINGLE_VIEW_PARAMETERS`).
        solvers: the solvers it runs (a registration's: adam; a single view's: :data:`SOLVERS`).

    Raises:
        GoatlabInputError: one line naming the file (see :func:`stages_from_json`; also a missing or
            unreadable file, invalid JSON).
    """
    return stages_from_json(read_json_format(path, STAGES_FORMAT), str(path), terms, parameters, solvers)


def write_stage_file(path: str | os.PathLike, stages: Sequence[Stage], description: str | None = None) -> Path:
    """Write a stage file atomically (an existing one is kept as ``<stem>.prev.json``); returns the path."""
    return atomic_write_text(path, json.dumps(stages_to_json(stages, description), indent=1) + "\n")


# Registration to a fused scan, coarse to fine. The paper's loss weights are the starting
# point: pose fitting scale 0.1, landmark 0.1, correspondence 0.2, collision 0.1, pose prior 0.15;
# shape fitting per part vertex 0.5, smooth 0.1, edge 0.1, normal 0.1, global 0.2. They are
# rescaled here to this code's units (residuals in cm, Adam steps) and tuned on synthetic scans.
REGISTRATION_STAGES: tuple[Stage, ...] = (
    Stage(
        "landmarks", ("orient", "transl", "scale", "pose", "betas"),
        {"landmark": 1.0, "scale_to_umeyama": 0.1, "pose_limits": 100.0, "pose_l2": 0.5, "shape": 0.05},
        lr=0.02, max_iters=150, num_betas=4,
    ),
    Stage(
        "pose", ("orient", "transl", "scale", "pose", "betas"),
        {"landmark": 0.3, "scan_to_model": 1.0, "model_to_scan": 1.0, "scale_to_umeyama": 0.1, "collision": 10.0,
         "pose_limits": 100.0, "pose_l2": 0.2, "shape": 0.05},
        lr=0.01, max_iters=200, max_distance=0.08, sigma=0.03,
    ),  # fmt: skip
    Stage(
        "shape", ("orient", "transl", "scale", "pose", "betas"),
        {"landmark": 0.1, "scan_to_model": 1.0, "model_to_scan": 1.0, "collision": 10.0, "pose_limits": 100.0,
         "pose_l2": 0.05, "shape": 0.01},
        lr=0.005, max_iters=200, max_distance=0.04, sigma=0.015,
    ),  # fmt: skip
    Stage(
        "detail", ("displacements",),
        {"landmark": 0.05, "scan_to_model": 1.0, "model_to_scan": 1.0, "laplacian": 200.0, "edge": 20.0,
         "normal": 5.0},
        lr=0.001, max_iters=200, max_distance=0.025, sigma=0.01,
        part_stiffness={"fore_legs": 3.0, "hind_legs": 3.0, "ears": 3.0, "tail": 2.0},
    ),  # fmt: skip
)


# Single view (goatlab.fit.rgbd.FrameFitter; the terms: goatlab.fit.frame_terms). Cold fit: place
# (from the heading the outline gives, more when unsure: FrameFitter.place), then pose, then shape, then detail.
# Tracking: one short stage warm-started from the previous frame. Weights tuned on synthetic frames
# (benchmarks/bench_rgbd.py); the paper's single-view weights (silhouette 0.1, keypoints 0.02, depth 0.002, normal 0.002,
# regularisation 0.01) are relative to its own units and renderer.
FRAME_DATA_WEIGHTS = {"depth": 1.0, "model_to_depth": 1.0, "depth_normal": 0.2, "silhouette": 1.0, "coverage": 0.5,
         "keypoints": 0.5, "ground": 1.0, "collision": 10.0, "pose_limits": 100.0}  # fmt: skip
# The detail stage (last): the smooth, mirrored rest-pose displacement of goatlab.model.detail_basis
# on the trunk, neck and upper legs, the pose and shape held; its priors weigh the displacement's mean
# square and mean squared gradient (goatlab.fit.priors.detail_terms).
DETAIL_PRIOR_WEIGHTS = {"detail_size": 0.01, "detail_smooth": 0.005}
RGBD_STAGES: tuple[Stage, ...] = (
    Stage("place", ("orient", "transl", "scale"), {**FRAME_DATA_WEIGHTS, "pose_l2": 1.0, "shape": 0.1},
          lr=0.03, max_iters=25, patience=8, match_every=5, max_distance=0.25, sigma=0.05, num_betas=0),
    Stage("pose", ("orient", "transl", "scale", "pose", "betas"), {**FRAME_DATA_WEIGHTS, "pose_l2": 0.5, "shape": 0.1},
          lr=0.015, max_iters=80, patience=10, match_every=5, max_distance=0.1, sigma=0.03, num_betas=4),
    Stage("shape", ("orient", "transl", "scale", "pose", "betas"), {**FRAME_DATA_WEIGHTS, "pose_l2": 0.3, "shape": 0.02},
          lr=0.008, max_iters=80, patience=10, match_every=5, max_distance=0.05, sigma=0.015),
    Stage("detail", ("detail",), {**FRAME_DATA_WEIGHTS, **DETAIL_PRIOR_WEIGHTS},
          lr=0.05, max_iters=60, patience=10, match_every=5, max_distance=0.04, sigma=0.012),
)  # fmt: skip
# A calibrated rig's capture of two views or more gives the shape stage more of the body (both flanks,
# or the back from above): the stage named "shape" weighs its shape prior RIG_SHAPE_PRIOR_FACTOR times
# a single view's (rig_stages); a single camera, also a rig's one, keeps RGBD_STAGES. Measured
# (benchmarks/bench_placement.py, cold single frames, 6 a set-up; the shape stage's prior 0.02 ->
# 0.005 -> 0.001): side + overhead in family chest width 3.6 -> 3.3 -> 2.2 mm MAE, hip width
# 10.1 -> 7.3 -> 6.0, chest girth 12.0 -> 7.8 -> 5.1; on held-out body plans 8.1 -> 7.5 -> 8.0,
# 7.7 -> 5.6 -> 4.7, 38.6 -> 34.3 -> 31.3; two sides in family hip width 12.1 -> 10.8 -> 10.6, the
# rest within 0.5 mm. A longer shape stage (160 iterations) or a weaker prior in the pose stage too
# did no better; a weaker detail prior changed nothing.
RIG_SHAPE_PRIOR_FACTOR = 0.05


def rig_stages(stages: Sequence[Stage]) -> tuple[Stage, ...]:
    """The cold stages for a rig's capture of two views or more: ``stages`` with the shape prior of
    the stage named ``shape`` weighed :data:`RIG_SHAPE_PRIOR_FACTOR` times theirs."""
    return tuple(dataclasses.replace(st, weights={**st.weights, "shape": st.weights["shape"] * RIG_SHAPE_PRIOR_FACTOR})
                 if st.name == "shape" and "shape" in st.weights else st for st in stages)  # fmt: skip


TRACK_ITERS = 3  # Gauss-Newton steps a tracking step may take (TRACK_STAGE, below)
# Tracking frees the pose alone: the shape (betas, scale) stays the cold fit's, so the measurements of
# a tracked frame need no measuring (FrameFitter.track_step), and the joint shape fit over the
# sequence's keyframes (goatlab.fit.joint) refines it. The pose is solved by Gauss-Newton
# (goatlab.fit.gauss_newton), up to TRACK_ITERS steps, stopping once the loss is settled
# (gauss_newton.SETTLED_LOSS). Measured (benchmarks/bench_live.py): on the shipped walk one step
# gave a chamfer of 4.8 mm in 22 ms where Adam's ten iterations gave 5.9 mm in 110 ms; on the
# synthetic walks the steps after the first cut the error against the truth from 7.3 to 6.4 mm and
# the recoveries from 6.7 to 0.8 per 100 frames.
# A step that gains less than TRACK_TOL of the loss ends the stage: the next would gain less still.
# Measured on the shipped walk fitted every third frame (the live app's pace), most steps ran all
# three iterations, the third taking 1.26 -> 1.23 or so; with 0.2 the tracked frames took 0.07 s
# instead of 0.10 at the same chamfer (5.4 mm), every frame 0.05 s both ways.
TRACK_TOL = 0.2
TRACK_STAGE = Stage("track", ("orient", "transl", "pose"), {**FRAME_DATA_WEIGHTS, "pose_l2": 0.3, "shape": 0.02},
                    max_iters=TRACK_ITERS, match_every=1, max_distance=0.08, sigma=0.02,
                    solver="gauss_newton", tol=TRACK_TOL)  # fmt: skip
# Recovery of a lost track (goatlab.fit.rgbd.FrameFitter.recover): the last good pose, turned about the
# floor's normal when its loss is high (rgbd.RECOVER_TURNS_DEG), placed by position and heading alone.
RECOVER_STAGE = Stage("recover", ("orient", "transl"), {**FRAME_DATA_WEIGHTS, "pose_l2": 0.3, "shape": 0.02},
                      lr=0.02, max_iters=15, patience=5, match_every=5, max_distance=0.25, sigma=0.05)  # fmt: skip
# The placing stage's search (FrameFitter.place): headings about the goat's main axis.
HEADINGS_DEG = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)


def single_view_stages(stages: Sequence[Stage], source: str = "stages") -> tuple[tuple[Stage, ...], Stage]:
    """The cold stages and the tracking stage that a stage file gives a
    :class:`goatlab.fit.rgbd.FrameFitter`.

    A stage named ``track`` (:data:`TRACK_STAGE`'s name) replaces the tracking stage; the others, in
    their order, replace the cold stages (:data:`RGBD_STAGES`; the first places the goat,
    :meth:`goatlab.fit.rgbd.FrameFitter.place`). What the file does not give keeps its default: a
    file of a ``track`` stage alone changes tracking only, a file without one keeps :data:`TRACK_STAGE`.

    Raises:
        GoatlabInputError: naming ``source``: one cold stage only (a cold fit needs a placing stage
            and at least one after it; a one-stage fit would read as a tracking step).
    """
    track = next((s for s in stages if s.name == TRACK_STAGE.name), TRACK_STAGE)
    cold = tuple(s for s in stages if s.name != TRACK_STAGE.name) or RGBD_STAGES
    if len(cold) < 2:
        raise GoatlabInputError(f"{source}: one cold stage ({cold[0].name!r}); a single-view fit needs two at least "
                                f"(the first places the goat from {len(HEADINGS_DEG)} headings), or none to keep "
                                f"the default ones ({', '.join(s.name for s in RGBD_STAGES)})")  # fmt: skip
    return cold, track
