"""The shipped model (``goatlab template``): the rig, its shape space by herd plan, a prior for every population.

``herd_plan="wide"`` (the default): the rig (:func:`goatlab.template.build.build_template`) and the
space learned from the wide training herd (:func:`goatlab.synth.wide_space.learn_wide_space`); each
training population's prior from its does in that herd (their rest surfaces projected), each held-out
population's (:data:`~goatlab.synth.wide_herd.HELD_OUT_POPULATIONS`) from
:data:`~goatlab.synth.breed_priors.GOATS_PER_BREED` does drawn as the herd's.
``herd_plan="saanen"``: the template's own single-cohort space, priors as ``goatlab model add-breeds``.
"""

from __future__ import annotations

import numpy as np

from goatlab.fit.shape_space import project_betas
from goatlab.model.model_file import ModelData
from goatlab.synth.breed_priors import GOATS_PER_BREED, priors_from_betas, with_breed_priors, with_priors
from goatlab.synth.wide_herd import HELD_OUT_POPULATIONS, POPULATIONS, population_herd
from goatlab.synth.wide_space import WideSpace, herd_rest_meshes, learn_wide_space
from goatlab.template.build import TemplateConfig, build_template


def wide_priors(space: WideSpace, seed: int, goats: int = GOATS_PER_BREED) -> ModelData:
    """``space.model`` with a prior for every population of :data:`POPULATIONS` (in its order)."""
    model = space.model
    betas = project_betas(model, space.rest)
    pops = np.array([g.population for g in space.goats])
    by_name = {}
    for name in POPULATIONS:
        if name in HELD_OUT_POPULATIONS or not (pops == name).any():
            by_name[name] = project_betas(model, herd_rest_meshes(population_herd(name, goats, seed, model), model))
        else:
            by_name[name] = betas[pops == name]
    return with_priors(model, priors_from_betas(by_name))


def shipped_model(config: TemplateConfig) -> ModelData:
    """What ``goatlab template`` writes for ``config`` (seeds from ``config.seed``)."""
    rig = build_template(config)
    if config.herd_plan == "saanen":
        return with_breed_priors(rig, seed=config.seed)
    return wide_priors(learn_wide_space(rig, config.does, config.seed, config.components), config.seed)
