"""The shipped shape space: a PCA learned from the wide herd's rest meshes (:mod:`goatlab.synth.wide_herd`).

The training does' rest surfaces (:func:`goatlab.synth.herd.rest_mesh`, already in correspondence
with the rig's topology and in the model's frame, standing on the floor) go through
:func:`goatlab.fit.shape_space.learn_shape_space` without its rigid alignment (``align=False``:
Procrustes would centre a kid on the template's centroid and lift her hooves ~10 cm, a lift the
components would carry): the herd's mean becomes ``v_template`` (so the prior N(0, I) is centred
on the herd), the PCA about it gives ``shapedirs``. The mean is set on the floor (z = 0 at its
lowest vertex, a sub-millimetre shift). The rig (weights, joint regressor, landmarks, keypoints, parts) stays the template's: joints are
regressed from the new mean, and landmarks and keypoints are (face, barycentric) points of the
topology; the template the rig was built on is kept as ``extras["rig_template"]``
(:attr:`goatlab.model.model_file.ModelData.rig_template`), which the synthetic goats are morphed from.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from goatlab.fit.shape_space import LearnedSpace, learn_shape_space
from goatlab.model.model_file import ModelData
from goatlab.synth.herd import SyntheticGoat, rest_mesh, template_correspondence
from goatlab.synth.wide_herd import TRAINING_POPULATIONS, WideGoat, training_herd


@dataclasses.dataclass
class WideSpace:
    """The space learned from a wide training herd.

    model: the complete model (rig of the base, the herd's mean and PCA, no breed priors);
    goats: (G,) the training does; rest: (G, N, 3) metres, their rest surfaces as drawn (on the
    floor, not aligned); learned: the PCA's own record (aligned goats, explained variance).
    """

    model: ModelData
    goats: list[WideGoat]
    rest: np.ndarray
    learned: LearnedSpace


def herd_rest_meshes(goats: Sequence[SyntheticGoat], model: ModelData) -> np.ndarray:
    """(G, N, 3) metres: each doe's rest surface on ``model``'s topology (about 1 s a doe on one core)."""
    corr = template_correspondence(model)
    return np.stack([rest_mesh(goat, model, corr) for goat in goats])


def space_from_rest(rig: ModelData, rest: np.ndarray, goats: Sequence[WideGoat], components: int,
                    seed: int) -> tuple[ModelData, LearnedSpace]:  # fmt: skip
    """The model of the space learned from rest surfaces (G, N, 3) metres of ``goats`` on ``rig``'s topology.

    The mean stands on the floor; the extras record the rig template, the herd plan, its size, seed
    and populations.
    """
    learned = learn_shape_space(rest, [g.goat_id for g in goats], rig, max_components=components, align=False)
    mean = learned.model.v_template.astype(np.float64)
    mean[:, 2] -= mean[:, 2].min()
    pops = sorted({g.population for g in goats}, key=lambda p: (TRAINING_POPULATIONS + (p,)).index(p))
    extras = {
        **learned.model.extras,
        "rig_template": rig.rig_template.astype(np.float32),
        "herd_plan": np.array("wide"),
        "shape_space_herd_size": np.array(len(goats)),
        "shape_space_seed": np.array(seed),
        "shape_space_populations": np.array(pops),
    }
    model = dataclasses.replace(learned.model, v_template=mean.astype(np.float32), extras=extras)
    return model, learned


def learn_wide_space(rig: ModelData, herd_size: int, seed: int, components: int) -> WideSpace:
    """Draw :func:`~goatlab.synth.wide_herd.training_herd` (``herd_size``, ``seed``) on ``rig`` and learn
    at most ``components`` components from it."""
    goats = training_herd(herd_size, seed, rig)
    rest = herd_rest_meshes(goats, rig)
    model, learned = space_from_rest(rig, rest, goats, components, seed)
    return WideSpace(model, goats, rest, learned)
