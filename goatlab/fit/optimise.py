"""The fit's free parameters and the generic stage loop (Adam, weighted terms, a stopping rule).

Scan registration and single-view fitting differ only in their data terms: each passes a function
that returns the unweighted terms (dimensionless, see :mod:`goatlab.fit.stages`) for the current
model output, and this loop weights them, steps, and stops when converged.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from torch import Tensor

from goatlab import tolerances as tol
from goatlab.fit.adam import Adam
from goatlab.fit.rigid import Similarity
from goatlab.fit.stages import PARAMETERS, Stage
from goatlab.model.goat_model import GoatModel, GoatOutput

UNIT = 0.01  # metres: every squared residual is divided by UNIT^2 (see goatlab.fit.stages)
# The FitParams field that holds each stage parameter (goatlab.fit.stages.PARAMETERS): the scale is
# optimised as its log.
FIELD_OF_PARAMETER = {p: "log_scale" if p == "scale" else p for p in PARAMETERS}


@dataclasses.dataclass
class FitParams:
    """Leaf tensors of one goat's fit (batch of one).

    ``orient`` is the pelvis rotation (axis-angle, model to output frame), ``pose`` the other joints,
    ``log_scale`` the log of the uniform scale, ``displacements`` the rest-pose offsets (metres, a
    registration's), ``detail`` the coefficients of the model's detail basis (a single-view fit's
    smooth rest-pose offsets along the normals, :mod:`goatlab.model.detail_basis`; (1, 0): none).
    """

    orient: Tensor  # (1, 3)
    pose: Tensor  # (1, J - 1, 3)
    transl: Tensor  # (1, 3) metres
    log_scale: Tensor  # (1, 1)
    betas: Tensor  # (1, K)
    displacements: Tensor  # (1, N, 3) metres
    detail: Tensor = dataclasses.field(default_factory=lambda: torch.zeros(1, 0))  # (1, M), 1 cm RMS each

    @classmethod
    def zeros(cls, model: GoatModel, detail: bool = False) -> FitParams:
        """The rest pose at the origin, unit scale, no displacements, and the betas at the shape prior's
        mean (zero under the population prior); ``detail``: with the model's M detail coefficients
        (zero; building its basis), else none."""
        z = model.v_template.new_zeros
        prior = model.shape_prior
        betas = z(1, model.num_betas) if prior.mean is None else \
            torch.as_tensor(prior.centre(model.num_betas), dtype=model.v_template.dtype)[None]  # fmt: skip
        return cls(z(1, 3), z(1, model.num_joints - 1, 3), z(1, 3), z(1, 1), betas, z(1, model.num_vertices, 3),
                   z(1, model.num_detail if detail else 0))  # fmt: skip

    @classmethod
    def from_similarity(cls, model: GoatModel, sim: Similarity, detail: bool = False) -> FitParams:
        """The mean goat placed by ``sim`` (model -> output frame; the root rotates about the pelvis
        joint); ``detail`` as :meth:`zeros`."""
        p = cls.zeros(model, detail)
        j0 = (model.J_regressor[0] @ model.v_template).double().numpy()
        t = sim.translation - sim.scale * j0 + sim.scale * sim.rotation @ j0
        p.orient[:] = torch.as_tensor(Rotation.from_matrix(sim.rotation).as_rotvec(), dtype=p.orient.dtype)
        p.transl[:] = torch.as_tensor(t, dtype=p.transl.dtype)
        p.log_scale[:] = float(np.log(sim.scale))
        return p

    def tensors(self) -> dict[str, Tensor]:
        """The leaf tensors by field name (``log_scale`` holds the log of the scale; a stage frees it
        as ``scale``, see :data:`FIELD_OF_PARAMETER`)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def full_pose(self) -> Tensor:
        """(1, J, 3) axis-angle pose, the root first."""
        return torch.cat([self.orient[:, None], self.pose], dim=1)

    def scale(self) -> Tensor:
        return self.log_scale.exp()

    def uses_detail(self) -> bool:
        """Whether the detail coefficients move the surface: some are not zero, or they are being fitted."""
        d = self.detail
        return d.shape[1] > 0 and (d.requires_grad or bool(d.detach().any()))

    def rest_offsets(self, model: GoatModel) -> Tensor | None:
        """(1, N, 3) metres: the rest-pose displacements and the detail's together (None: neither)."""
        d = self.displacements if self.displacements.shape[1] == model.num_vertices else None
        if self.uses_detail():
            dd = model.detail_displacements(self.detail)
            d = dd if d is None else d + dd
        return d

    def forward(self, model: GoatModel, num_betas: int | None = None) -> GoatOutput:
        """The model at these parameters on the whole mesh (the detail's displacement included)."""
        k = model.num_betas if num_betas is None else num_betas
        return model(self.betas[:, :k], self.full_pose(), self.transl, self.scale(), self.rest_offsets(model))

    def copy(self) -> FitParams:
        return FitParams(**{f.name: getattr(self, f.name).detach().clone() for f in dataclasses.fields(self)})

    def to_json(self) -> dict:
        """Parameters of ``fit.json`` under its names: betas, pose (J, 3), transl, scale (the scale itself,
        not its log; see :meth:`goatlab.fit.result.ModelFit.fit_result`), and detail (M,) when the fit
        has detail coefficients."""
        out = {
            "betas": self.betas[0].tolist(),
            "pose": self.full_pose()[0].tolist(),
            "transl": self.transl[0].tolist(),
            "scale": float(self.scale()[0, 0]),
        }
        if self.detail.shape[1]:
            out["detail"] = self.detail[0].tolist()
        return out


@dataclasses.dataclass
class StageLog:
    """What one stage did: iterations run, whether it converged, seconds, the last iteration's loss and
    weighted terms, the loss of every iteration, and the stage itself (None where unknown)."""

    name: str
    iterations: int
    converged: bool
    seconds: float
    loss: float
    terms: dict[str, float]
    history: list[float] = dataclasses.field(default_factory=list)  # weighted loss per iteration, 1 first
    stage: Stage | None = None

    def summary(self) -> dict:
        """The log without the history and the stage (``fit.json``'s ``quality["stages"]`` entries)."""
        return {"name": self.name, "iterations": self.iterations, "converged": self.converged,
                "seconds": self.seconds, "loss": self.loss, "terms": dict(self.terms)}  # fmt: skip

    def to_json(self) -> dict:
        """The stage (:meth:`goatlab.fit.stages.Stage.to_json`) with what it did under ``"run"``:
        ``fit.json``'s ``stages`` entries."""
        stage = self.stage.to_json() if self.stage is not None else {"name": self.name}
        run = {k: v for k, v in self.summary().items() if k != "name"}
        return {**stage, "run": {**run, "history": list(self.history)}}


def loss_curve(logs: Sequence[StageLog]) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """The loss of a fit's iterations end to end, for a plot: iteration numbers (1, 2, ... over all
    stages), the loss of each (floored at ``tol.ZERO``, positive for a log axis), and each stage's first
    iteration number."""
    starts, n = {}, 0
    for log in logs:
        starts[log.name] = n + 1
        n += len(log.history)
    loss = np.array([v for log in logs for v in log.history], dtype=np.float64)
    return np.arange(1, n + 1, dtype=np.float64), np.maximum(loss, tol.ZERO), starts


TermsFn = Callable[[Any, FitParams, Stage, bool], dict[str, Tensor]]
ForwardFn = Callable[[FitParams, Stage], Any]
Callback = Callable[[str, int, FitParams], None]


def full_forward(model: GoatModel) -> ForwardFn:
    """The forward pass of a fit on the whole mesh: ``(params, stage) -> GoatOutput``."""
    return lambda params, stage: params.forward(model, stage.num_betas)


def run_stage(
    forward: ForwardFn, params: FitParams, stage: Stage, terms_fn: TermsFn, callback: Callback | None = None,
    callback_every: int = 10,
) -> StageLog:  # fmt: skip
    """Optimise the stage's free parameters in place.

    The stopping rule: at most ``stage.max_iters`` iterations; it stops earlier (``converged``) at the
    iteration where the loss has failed to beat its best so far by ``stage.tol`` (relative) for
    ``stage.patience`` iterations in a row. Iterations that refresh the correspondences (the first and
    every ``stage.match_every``-th after it) are not judged: the loss jumps when the pairs change.
    The loss of an iteration is that of the parameters it starts from (before its step).

    Args:
        forward: ``(params, stage) -> model output`` (:func:`full_forward`, or a vertex subset's).
        terms_fn: ``(output, params, stage, refresh) -> {term: unweighted loss}``; ``refresh`` asks it to
            recompute its correspondences (every ``stage.match_every`` iterations).
        callback: called as ``(stage name, iteration, params)`` every ``callback_every`` steps, for a
            live view.
    """
    t0 = time.perf_counter()
    leaves = params.tensors()
    free = {FIELD_OF_PARAMETER[name] for name in stage.free}
    for name, t in leaves.items():
        t.requires_grad_(name in free)
    groups = [{"params": [leaves[FIELD_OF_PARAMETER[name]]], "lr": stage.lr * stage.lr_scale.get(name, 1.0)}
              for name in stage.free]  # fmt: skip
    opt = Adam(groups, lr=stage.lr)
    best, since_best, it, converged = float("inf"), 0, 0, False
    terms: dict[str, Tensor] = {}
    loss = torch.zeros(())
    history: list[float] = []
    for it in range(1, stage.max_iters + 1):
        opt.zero_grad()
        out = forward(params, stage)
        terms = terms_fn(out, params, stage, (it - 1) % stage.match_every == 0)
        loss = sum(stage.weight(k) * v for k, v in terms.items())
        loss.backward()
        opt.step()
        if callback is not None and it % callback_every == 0:
            callback(stage.name, it, params)
        value = float(loss.detach())
        history.append(value)
        if (it - 1) % stage.match_every == 0:
            continue  # the loss jumps when correspondences change; judge convergence between refreshes
        if value < best * (1 - stage.tol):
            best, since_best = value, 0
        else:
            since_best += 1
            if since_best >= stage.patience:
                converged = True
                break
    for t in leaves.values():
        t.requires_grad_(False)
    return StageLog(stage.name, it, converged, time.perf_counter() - t0, float(loss.detach()),
                    {k: float(stage.weight(k) * v.detach()) for k, v in terms.items()}, history, stage)  # fmt: skip
