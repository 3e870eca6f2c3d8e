"""The fit's free parameters and the generic stage loop (Adam, weighted terms, a stopping rule).

Scan registration and single-view fitting differ only in their data terms: each passes a function
that returns the unweighted terms (dimensionless, see :mod:`goatlab.fit.stages`) for the current
model output, and this loop weights them, steps, and stops when converged.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from torch import Tensor

from goatlab.fit.rigid import Similarity
from goatlab.fit.stages import Stage
from goatlab.model.goat_model import GoatModel, GoatOutput

UNIT = 0.01  # metres: every squared residual is divided by UNIT^2 (see goatlab.fit.stages)


@dataclasses.dataclass
class FitParams:
    """Leaf tensors of one goat's fit (batch of one).

    ``orient`` is the pelvis rotation (axis-angle, model to output frame), ``pose`` the other joints,
    ``log_scale`` the log of the uniform scale, ``displacements`` the rest-pose offsets (metres).
    """

    orient: Tensor  # (1, 3)
    pose: Tensor  # (1, J - 1, 3)
    transl: Tensor  # (1, 3) metres
    log_scale: Tensor  # (1, 1)
    betas: Tensor  # (1, K)
    displacements: Tensor  # (1, N, 3) metres

    @classmethod
    def zeros(cls, model: GoatModel) -> FitParams:
        z = model.v_template.new_zeros
        return cls(z(1, 3), z(1, model.num_joints - 1, 3), z(1, 3), z(1, 1), z(1, model.num_betas),
                   z(1, model.num_vertices, 3))  # fmt: skip

    @classmethod
    def from_similarity(cls, model: GoatModel, sim: Similarity) -> FitParams:
        """The mean goat placed by ``sim`` (model -> output frame; the root rotates about the pelvis joint)."""
        p = cls.zeros(model)
        j0 = (model.J_regressor[0] @ model.v_template).double().numpy()
        t = sim.translation - sim.scale * j0 + sim.scale * sim.rotation @ j0
        p.orient[:] = torch.as_tensor(Rotation.from_matrix(sim.rotation).as_rotvec(), dtype=p.orient.dtype)
        p.transl[:] = torch.as_tensor(t, dtype=p.transl.dtype)
        p.log_scale[:] = float(np.log(sim.scale))
        return p

    def tensors(self) -> dict[str, Tensor]:
        return {"orient": self.orient, "pose": self.pose, "transl": self.transl, "scale": self.log_scale,
                "betas": self.betas, "displacements": self.displacements}  # fmt: skip

    def full_pose(self) -> Tensor:
        """(1, J, 3) axis-angle pose, the root first."""
        return torch.cat([self.orient[:, None], self.pose], dim=1)

    def scale(self) -> Tensor:
        return self.log_scale.exp()

    def forward(self, model: GoatModel, num_betas: int | None = None) -> GoatOutput:
        k = model.num_betas if num_betas is None else num_betas
        return model(self.betas[:, :k], self.full_pose(), self.transl, self.scale(), self.displacements)

    def copy(self) -> FitParams:
        return FitParams(**{f.name: getattr(self, f.name).detach().clone() for f in dataclasses.fields(self)})

    def to_json(self) -> dict:
        """Parameters of ``fit.json``: betas, pose (J, 3), translation, scale (see
        :meth:`goatlab.fit.result.ModelFit.fit_result`)."""
        return {
            "betas": self.betas[0].tolist(),
            "pose": self.full_pose()[0].tolist(),
            "translation": self.transl[0].tolist(),
            "scale": float(self.scale()[0, 0]),
        }


@dataclasses.dataclass
class StageLog:
    """What one stage did: iterations run, final weighted terms, seconds, whether it converged."""

    name: str
    iterations: int
    converged: bool
    seconds: float
    loss: float
    terms: dict[str, float]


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

    Args:
        forward: ``(params, stage) -> model output`` (:func:`full_forward`, or a vertex subset's).
        terms_fn: ``(output, params, stage, refresh) -> {term: unweighted loss}``; ``refresh`` asks it to
            recompute its correspondences (every ``stage.match_every`` iterations).
        callback: called as ``(stage name, iteration, params)`` every ``callback_every`` steps, for a
            live view.
    """
    t0 = time.perf_counter()
    leaves = params.tensors()
    for name, t in leaves.items():
        t.requires_grad_(name in stage.free)
    groups = [{"params": [leaves[name]], "lr": stage.lr * stage.lr_scale.get(name, 1.0)} for name in stage.free]
    opt = torch.optim.Adam(groups, lr=stage.lr)
    best, since_best, it, converged = float("inf"), 0, 0, False
    terms: dict[str, Tensor] = {}
    loss = torch.zeros(())
    for it in range(1, stage.max_iters + 1):
        opt.zero_grad(set_to_none=True)
        out = forward(params, stage)
        terms = terms_fn(out, params, stage, (it - 1) % stage.match_every == 0)
        loss = sum(stage.weight(k) * v for k, v in terms.items())
        loss.backward()
        opt.step()
        if callback is not None and it % callback_every == 0:
            callback(stage.name, it, params)
        value = float(loss.detach())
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
                    {k: float(stage.weight(k) * v.detach()) for k, v in terms.items()})  # fmt: skip
