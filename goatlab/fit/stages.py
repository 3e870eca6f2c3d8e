"""Stages of an optimisation as data: which parameters are free, the term weights, the step size and
the stopping rule. The GUI shows and edits them, the benchmarks compare them.

Term weights are dimensionless: every squared residual is divided by (1 cm)^2 before it is weighted,
so a weight of 1 on a term means "1 cm of that residual costs 1". The scale parameter's two priors are
``scale_to_umeyama`` (the log scale against the landmarks' similarity, registration) and
``scale_to_one`` (against 1: size belongs to the shape space, single view).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

PARAMETERS = ("orient", "transl", "scale", "pose", "betas", "displacements")
TERMS = (
    "landmark", "scan_to_model", "model_to_scan", "scale_to_umeyama", "collision", "pose_limits", "pose_l2",
    "shape", "laplacian", "edge", "normal",
    # single view
    "depth", "model_to_depth", "depth_normal", "silhouette", "coverage", "keypoints", "ground", "scale_to_one",
)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Stage:
    """One stage of a fit.

    Attributes:
        name: shown in logs and the GUI.
        free: the parameters optimised (see PARAMETERS); the others stay fixed.
        weights: weight per term (see TERMS); absent terms are off.
        lr: Adam step size (radians for pose, metres for translation and displacements, 1 for betas).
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

    def __post_init__(self) -> None:
        bad = [p for p in self.free if p not in PARAMETERS] + [t for t in self.weights if t not in TERMS]
        if bad:
            raise ValueError(f"stage {self.name!r}: unknown parameters or terms {bad}")

    def weight(self, term: str) -> float:
        return float(self.weights.get(term, 0.0))

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["weights"], d["part_stiffness"] = dict(self.weights), dict(self.part_stiffness)
        d["lr_scale"] = dict(self.lr_scale)
        return d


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
