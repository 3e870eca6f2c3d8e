"""Assisted annotation: from a handful of clicked landmarks, fit the model to them and the scan, and
propose the remaining landmarks on the scan surface.

The fit is registration without the displacement stage (landmarks, pose, shape: about half the
time), then each missing landmark is the model's, moved to the nearest point of the scan. A proposal
whose model point lies far from any scan surface is marked ``unsure`` (the annotator should look),
one on a part the scan does not show at all (further than :data:`OCCLUDED_GAP_M`) ``occluded``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
import torch
import trimesh

from goatlab.fit.register import REGISTRATION_STAGES, Scan, register_scan
from goatlab.fit.stages import Stage
from goatlab.io.landmarks import Landmark, LandmarkSet
from goatlab.model.goat_model import GoatModel

ASSIST_STAGES: tuple[Stage, ...] = tuple(s for s in REGISTRATION_STAGES if s.name != "detail")
UNSURE_GAP_M = 0.01  # the model's landmark this far from the scan: proposed as unsure
OCCLUDED_GAP_M = 0.03  # ... this far: proposed as occluded (no surface there to click)


@dataclasses.dataclass
class Proposal:
    """A proposed landmark: where on the scan, its status, and how far the model's point was from the
    scan (metres; a confidence the GUI can show)."""

    name: str
    position: np.ndarray | None  # (3,) on the scan surface, metres; None when occluded
    status: str  # "placed" | "unsure" | "occluded"
    gap: float


def propose_landmarks(
    scan: Scan, placed: LandmarkSet, model: GoatModel, stages: Sequence[Stage] = ASSIST_STAGES
) -> list[Proposal]:
    """Proposals for every landmark of the model not placed (or unsure) in ``placed``.

    Raises:
        GoatlabInputError: fewer than 4 placed landmarks, or landmarks not on this scan (as
            :func:`goatlab.fit.register.register_scan`).
    """
    reg = register_scan(scan, placed, model, stages)
    with torch.no_grad():
        predicted = reg.params.forward(model).landmarks[0].double().numpy()
    done = set(placed.names)  # placed, unsure, or marked occluded by the annotator
    names = [n for n in model.landmark_names if n not in done]
    idx = [model.landmark_names.index(n) for n in names]
    points = predicted[idx]
    if isinstance(scan.surface, trimesh.Trimesh):
        on_scan, gap, _ = trimesh.proximity.closest_point(scan.surface, points)
    else:
        gap, nearest = scan.tree.query(points, workers=1)
        on_scan = scan.points[nearest]
    out = []
    for name, p, g in zip(names, on_scan, gap):
        status = "occluded" if g > OCCLUDED_GAP_M else ("unsure" if g > UNSURE_GAP_M else "placed")
        out.append(Proposal(name, None if status == "occluded" else np.asarray(p, float), status, float(g)))
    return out


def model_proposer(model: GoatModel) -> Callable[[object, LandmarkSet], dict[str, np.ndarray]]:
    """The annotation session's assisted-mode hook (:data:`goatlab.annotate.session.Proposer`):
    ``(scan with .vertices and .faces, landmarks so far) -> {name: (3,) metres}`` of the proposals
    that lie on the scan."""

    def propose(scan, landmarks: LandmarkSet) -> dict[str, np.ndarray]:
        geometry = trimesh.Trimesh(scan.vertices, scan.faces, process=False) if scan.faces is not None else scan.vertices
        fit_scan = Scan.from_geometry(geometry, str(getattr(scan, "path", "scan")))
        return {p.name: p.position for p in propose_landmarks(fit_scan, landmarks, model) if p.position is not None}

    return propose


def with_proposals(placed: LandmarkSet, proposals: Sequence[Proposal]) -> LandmarkSet:
    """``placed`` completed by ``proposals`` (the placed ones kept as they are)."""
    by_name = {p.name: p for p in proposals}
    lms = [Landmark(lm.name, by_name[lm.name].status, by_name[lm.name].position) if lm.name in by_name else lm
           for lm in placed.in_units("m")]  # fmt: skip
    have = {lm.name for lm in lms}
    lms += [Landmark(p.name, p.status, p.position) for p in proposals if p.name not in have]
    return LandmarkSet(lms, "m", placed.scan)
