"""The wide herd: a training herd spanning what dairy goats vary in, and the sets held out of it.

Populations (:data:`POPULATIONS`, each a :class:`~goatlab.synth.breeds.Breed`): the paper's 6-18-month
Saanen cohort (``saanen_cohort``, sizes following age as :func:`goatlab.template.anatomy.anatomy_for_age`),
the body plans of :mod:`goatlab.synth.breeds` kept for training (adult Saanen, Turkish Hair, Saanen kids),
and body plans from the published figures of ``shared/spec/goat_proportions.md``: the Wendeng growth
stages (3, 8, 18 months, adult), Laoshan and Xinong Saanen adults, a mature standard doe (~80 cm
withers) and the Chilean criollo doe. Their mean factors are solved by
``scripts/solve_breed_anatomy.py`` (the table :data:`_SOLVED`). Moroccan and Hezhang stay out of
training (:data:`HELD_OUT_POPULATIONS`).

Each doe is her population's mean factors moved by :data:`WIDE_SD` standard deviations drawn
normal and clipped to +-:data:`TRAINING_Z` (and to the generator's
:data:`~goatlab.synth.breeds.FACTOR_BOUNDS`), wider than the cohort's
:data:`~goatlab.template.anatomy.ANATOMY_SD`:

========== ======== ============ ====================================================
factor     ANATOMY  WIDE_SD      what it spans (training: mean +- 2 WIDE_SD)
========== ======== ============ ====================================================
size       0.035    0.04         within a population (populations span 0.6-1.15)
length     0.035    0.05         trunk length against height
leg_length 0.03     0.07         leg length against trunk depth (long and shallow, short and deep)
chest_depth 0.04    0.07         chest and barrel depth
chest_width 0.08    0.12         chest and barrel width
hip_width  0.07     0.10         pelvis and rump width
condition  0.05     0.10         body condition: thin (0.8) to fat (1.2)
neck_length 0.05    0.10         neck length
head_size  0.04     0.08         head length and size
udder_size 0.2      0.25         udder (at least the kid's 0.4)
rump_rise  0.4      0.7          rump slope, units of 25 mm of rise (at least 0)
========== ======== ============ ====================================================

Each doe also carries her individual detail (:func:`goatlab.synth.herd.sample_detail`) and a
**deformation no factor holds**: :data:`DEFORM_BUMPS` Gaussian bumps along the normals, radius
6-15 cm and amplitude 1-2.5 cm (both scaled by her size), on body and neck, drawn from her own
deformation seed. They go in as extra bulges of the detail, so :func:`goatlab.synth.herd.rest_mesh`
applies them and takes them back where they would push the surface through itself.

Held-out sets the space never sees (:func:`held_out_body_plans`, :func:`held_out_deformations`):
whole body plans (Moroccan, Hezhang, and training populations' does with two factors at 2.5-3 SD,
outside the training clip: :data:`EXTREME_COMBINATIONS`), and does of the training populations whose
deformation seeds are odd (training seeds are even: disjoint by construction).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from goatlab.eval.metrics import self_intersecting_faces
from goatlab.model.model_file import ModelData
from goatlab.model.skeleton import PART_NAMES
from goatlab.synth.breeds import _CV, BREEDS, FACTOR_BOUNDS, UDDER_FLOOR, Breed, _sd, anatomy_from_z
from goatlab.synth.herd import SyntheticGoat, sample_detail, template_correspondence
from goatlab.template.anatomy import GROWTH_PER_MONTH, GoatAnatomy
from goatlab.template.morph import Correspondence, shape_goat

WIDE_SD: dict[str, float] = {
    "size": 0.04, "length": 0.05, "leg_length": 0.07, "chest_depth": 0.07, "chest_width": 0.12, "hip_width": 0.10,
    "condition": 0.10, "neck_length": 0.10, "head_size": 0.08, "udder_size": 0.25, "rump_rise": 0.7,
}  # fmt: skip
TRAINING_Z = 2.0  # training does' factors lie within mean +- TRAINING_Z * WIDE_SD
DEFORM_BUMPS = (3, 6)  # bumps per doe: at least, at most
DEFORM_RADIUS_M = (0.06, 0.15)
DEFORM_AMPLITUDE_M = (0.010, 0.025)
# Held-out factor combinations outside the training clip: (factor, sign) pairs set at 2.5-3 WIDE_SD.
EXTREME_COMBINATIONS: dict[str, tuple[tuple[str, int], ...]] = {
    "fat_short_legged": (("condition", +1), ("leg_length", -1)),
    "thin_deep_chested": (("condition", -1), ("chest_depth", +1)),
    "narrow_chest_wide_hips": (("chest_width", -1), ("hip_width", +1)),
    "steep_rump_long_neck": (("rump_rise", +1), ("neck_length", +1)),
}
EXTREME_Z = (2.5, 3.0)
MAX_DRAWS = 20  # draws of a doe's factors until her (unprojected) morph does not cross itself

_PAPER = {"body_height": 715.0, "hip_height": 740.0, "body_length": 779.0, "chest_girth": 945.0, "chest_width": 214.0,
          "hip_width": 231.0}  # fmt: skip
_WENDENG_SOURCE = "Shandong standard DB37/T 1829-2011, mydoc123.com/d-1485948.html"
_W3 = {"body_height": 580.0, "body_length": 600.0, "chest_girth": 620.0}
_W8 = {"body_height": 630.0, "body_length": 660.0, "chest_girth": 680.0}
_W18 = {"body_height": 660.0, "body_length": 700.0, "chest_girth": 780.0}
_WADULT = {"body_height": 720.0, "body_length": 850.0, "chest_girth": 900.0}

# Mean factors solved by ``scripts/solve_breed_anatomy.py --wide`` (its output pasted; projected
# doe's residuals, achieved - published, mm, in the comments; every one under 0.02 SD). Where only
# the withers height is published (Laoshan, Xinong, the standard, criollo) the solver's prior keeps
# the other proportions at the template's; the udder is set (kids 0.4, the 8-month doe 0.6), not
# solved. The mean does' unpublished measures (mm): wendeng_3mo HH 600, CW 143, HW 163, depth 245;
# wendeng_8mo HH 652, CW 157, HW 178, depth 268; wendeng_18mo HH 683, CW 178, HW 197, depth 308;
# wendeng_adult HH 747, CW 206, HW 225, depth 356; laoshan_adult BL 774, CG 938, CW 213, HW 228;
# xinong_adult BL 807, CG 978; chilean_criollo BL 718, CG 870 (the template's CG/WH 1.32 where
# only the withers are published).
_SOLVED: dict[str, GoatAnatomy] = {
    "wendeng_3mo": GoatAnatomy(size=0.7793, length=0.9806, leg_length=1.0816, chest_depth=0.8833, chest_width=0.9495, hip_width=1.0001, condition=0.8963, udder_size=0.4000, rump_rise=0.9969),  # WH -0.3, BL +0.1, CG +0.5
    "wendeng_8mo": GoatAnatomy(size=0.8496, length=0.9910, leg_length=1.0741, chest_depth=0.8874, chest_width=0.9513, hip_width=1.0000, condition=0.8996, udder_size=0.6000, rump_rise=0.9984),  # WH -0.3, BL +0.0, CG +0.5
    "wendeng_18mo": GoatAnatomy(size=0.9009, length=0.9911, leg_length=1.0457, chest_depth=0.9378, chest_width=0.9725, hip_width=1.0000, condition=0.9440, rump_rise=0.9985),  # WH -0.2, BL +0.0, CG +0.3
    "wendeng_adult": GoatAnatomy(size=1.0155, length=1.0804, leg_length=0.9801, chest_depth=0.9561, chest_width=0.9817, hip_width=0.9997, condition=0.9585, rump_rise=1.0107),  # WH +0.1, BL -0.4, CG +0.3
    "laoshan_adult": GoatAnatomy(size=0.9888, length=1.0000, leg_length=1.0000, chest_depth=1.0000, condition=1.0000),  # WH -0.0
    "xinong_adult": GoatAnatomy(size=1.0306, length=1.0000, leg_length=1.0000, chest_depth=1.0000, condition=1.0000),  # WH -0.0
    "mature_standard": GoatAnatomy(size=1.1141, length=1.0000, leg_length=1.0000, chest_depth=1.0000, condition=1.0000),  # WH -0.0
    "chilean_criollo": GoatAnatomy(size=0.9164, length=1.0000, leg_length=1.0000, chest_depth=1.0000, condition=1.0000),  # WH -0.0
}  # fmt: skip

# The populations the solver fits (new here): published means, SDs (published, a range's quarter, or the CVs).
NEW_BREEDS: dict[str, Breed] = {
    b.name: b
    for b in (
        Breed("wendeng_3mo", "Wendeng dairy goat does, 3 months", _WENDENG_SOURCE, 3.0, _W3, _sd(_W3, _CV),
              _SOLVED["wendeng_3mo"]),
        Breed("wendeng_8mo", "Wendeng dairy goat does, 8 months", _WENDENG_SOURCE, 8.0, _W8, _sd(_W8, _CV),
              _SOLVED["wendeng_8mo"]),
        Breed("wendeng_18mo", "Wendeng dairy goat does, 18 months", _WENDENG_SOURCE, 18.0, _W18, _sd(_W18, _CV),
              _SOLVED["wendeng_18mo"]),
        Breed("wendeng_adult", "Wendeng dairy goat does, adult", _WENDENG_SOURCE, 36.0, _WADULT,
              _sd(_WADULT, _CV), _SOLVED["wendeng_adult"]),
        Breed("laoshan_adult", "Laoshan does, adult; withers 68-74 cm (the range taken as +-2 SD)",
              "613935.com/y565/148732.html", 36.0, {"body_height": 710.0}, {"body_height": 15.0},
              _SOLVED["laoshan_adult"]),
        Breed("xinong_adult", "Xinong Saanen does, adult; withers 70-78 cm (the range taken as +-2 SD)",
              "naixunwei.com/caipu/info969.html", 36.0, {"body_height": 740.0}, {"body_height": 20.0},
              _SOLVED["xinong_adult"]),
        Breed("mature_standard", "the breed standards' mature Saanen doe: withers >=76 (Canada), ~80 (Swiss), 81 (NZ)",
              "goats.ca; oziv.ch; nzdgba.co.nz", 48.0, {"body_height": 800.0}, {"body_height": 40.0},
              _SOLVED["mature_standard"]),
        Breed("chilean_criollo", "Chilean criollo does (head length 19.5 cm is not a measure here)",
              "revistaschilenas.uchile.cl/handle/2250/13186", 36.0, {"body_height": 658.0}, {"body_height": 32.9},
              _SOLVED["chilean_criollo"]),
    )
}  # fmt: skip

SAANEN_COHORT = Breed("saanen_cohort", "the paper's female Saanen, 6-18 months (sizes follow age)",
                      "project anatomy spec", 12.0, _PAPER, _sd(_PAPER, _CV), GoatAnatomy())  # fmt: skip
COHORT_AGES = (6.0, 18.0)
HELD_OUT_POPULATIONS: tuple[str, ...] = ("moroccan", "hezhang")
TRAINING_POPULATIONS: tuple[str, ...] = (
    "saanen_cohort", *(b for b in BREEDS if b not in HELD_OUT_POPULATIONS), *NEW_BREEDS,
)  # fmt: skip
# Every population by name: training and held out (the breed priors know each).
POPULATIONS: dict[str, Breed] = {**BREEDS, "saanen_cohort": SAANEN_COHORT, **NEW_BREEDS}


@dataclasses.dataclass(frozen=True)
class WideGoat(SyntheticGoat):
    """A doe of the wide herd: her population (a key of :data:`POPULATIONS`, or ``"<population>/<combination>"``
    for a held-out factor combination), the seed of her deformation and its bumps ((B, 5) metres, the
    last B rows of ``detail.bulges``)."""

    population: str
    deformation_seed: int
    deformation: np.ndarray


def _deformation_bumps(seed: int, body: np.ndarray, labels: np.ndarray, size: float) -> np.ndarray:
    """(B, 5) bumps (centre (3), radius, signed amplitude; metres) on body and neck of ``body`` (N, 3)
    metres, radius and amplitude scaled by the doe's ``size`` factor, drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    on_body = np.flatnonzero(np.isin(labels, [PART_NAMES.index(p) for p in ("body", "neck")]))
    n = int(rng.integers(DEFORM_BUMPS[0], DEFORM_BUMPS[1] + 1))
    centres = body[rng.choice(on_body, size=n, replace=False)]
    radius = size * rng.uniform(*DEFORM_RADIUS_M, size=n)
    amplitude = size * rng.uniform(*DEFORM_AMPLITUDE_M, size=n) * rng.choice([-1.0, 1.0], size=n)
    return np.column_stack([centres, radius, amplitude])


def _clip_factors(values: dict[str, float], mean: GoatAnatomy, z_limit: float) -> dict[str, float]:
    """Factors within mean +- ``z_limit`` WIDE_SD and the generator's bounds (size left free)."""
    out = dict(values)
    for k, sd in WIDE_SD.items():
        m = getattr(mean, k)
        lo, hi = (m - z_limit * sd, m + z_limit * sd) if k == "rump_rise" else (m * (1 - z_limit * sd), m * (1 + z_limit * sd))
        if k in FACTOR_BOUNDS and k != "size":
            lo, hi = max(lo, FACTOR_BOUNDS[k][0]), min(hi, FACTOR_BOUNDS[k][1])
        out[k] = float(np.clip(out[k], lo, hi))
    out["udder_size"] = max(UDDER_FLOOR, out["udder_size"])
    out["rump_rise"] = max(0.0, out["rump_rise"])
    return out


def population_mean(name: str, age_months: float | None = None) -> GoatAnatomy:
    """A population's mean factors; the cohort's size follows ``age_months`` (default: its 12 months)."""
    breed = POPULATIONS[name]
    if name != "saanen_cohort" or age_months is None:
        return breed.anatomy
    return dataclasses.replace(breed.anatomy, size=1.0 + GROWTH_PER_MONTH * (age_months - 12.0))


class _Drawer:
    """Draws wide-herd does on one model (its correspondence computed once)."""

    def __init__(self, model: ModelData) -> None:
        self.model = model
        self.corr: Correspondence = template_correspondence(model)

    @staticmethod
    def _anatomy(mean: GoatAnatomy, rng: np.random.Generator, extreme: str | None) -> GoatAnatomy:
        """Factors ``WIDE_SD`` z from ``mean`` (clipped to +-TRAINING_Z; an extreme's pair at 2.5-3)."""
        z = {k: float(np.clip(rng.standard_normal(), -TRAINING_Z, TRAINING_Z)) for k in WIDE_SD}
        limit = TRAINING_Z
        if extreme is not None:
            for factor, sign in EXTREME_COMBINATIONS[extreme]:
                z[factor] = sign * float(rng.uniform(*EXTREME_Z))
            limit = EXTREME_Z[1]
        return GoatAnatomy(**_clip_factors(dataclasses.asdict(anatomy_from_z(mean, z, WIDE_SD)), mean, limit))

    def goat(self, goat_id: str, population: str, rng: np.random.Generator, held_out_seed: bool,
             extreme: str | None = None) -> WideGoat:  # fmt: skip
        base = population.split("/")[0]
        age = float(rng.uniform(*COHORT_AGES)) if base == "saanen_cohort" else POPULATIONS[base].age_months
        mean = population_mean(base, age)
        for _ in range(MAX_DRAWS):  # redraw a doe whose morph crosses itself (thin hips round a big udder)
            anatomy = self._anatomy(mean, rng, extreme)
            body = shape_goat(self.corr, anatomy, project=False)
            if len(self_intersecting_faces(body, self.model.f)) == 0:
                break
        detail = sample_detail(rng, body, self.model.part_labels)
        deform_seed = 2 * int(rng.integers(0, 2**30)) + int(held_out_seed)  # training even, held-out odd
        bumps = _deformation_bumps(deform_seed, body, self.model.part_labels, anatomy.size)
        detail = dataclasses.replace(detail, bulges=np.concatenate([detail.bulges, bumps]))
        return WideGoat(goat_id, age, anatomy, detail, population, deform_seed, bumps)


def _herd(model: ModelData, populations: list[str], rng: np.random.Generator, held_out_seed: bool,
          extremes: Mapping[int, str] | None = None) -> list[WideGoat]:  # fmt: skip
    drawer = _Drawer(model)
    counts: dict[str, int] = {}
    goats = []
    for i, pop in enumerate(populations):
        extreme = (extremes or {}).get(i)
        name = f"{pop}/{extreme}" if extreme else pop
        j = counts[name] = counts.get(name, -1) + 1
        goats.append(drawer.goat(f"{name.replace('/', '.')}_{j:03d}", name, rng, held_out_seed, extreme))
    return goats


def _round_robin(names: tuple[str, ...], n: int) -> list[str]:
    return [names[i % len(names)] for i in range(n)]


def training_herd(n: int, seed: int, model: ModelData) -> list[WideGoat]:
    """``n`` training does, the training populations in turn (ids ``<population>_000`` ...).

    Args:
        n: does (``n`` a multiple of the 12 populations gives each the same number).
        seed: seed of the draw (the same ``n`` and seed give the same does).
        model: the model whose topology and part labels the does are drawn on.
    """
    return _herd(model, _round_robin(TRAINING_POPULATIONS, n), np.random.default_rng([seed, 0]), False)


def held_out_deformations(n: int, seed: int, model: ModelData) -> list[WideGoat]:
    """``n`` does of the training populations (in turn) whose deformations come from seeds no training
    doe has (odd ones); their factors are drawn as the training does' (another stream)."""
    return _herd(model, _round_robin(TRAINING_POPULATIONS, n), np.random.default_rng([seed, 1]), True)


def held_out_body_plans(n: int, seed: int, model: ModelData) -> list[WideGoat]:
    """``n`` does of body plans outside training, in turn: Moroccan, Hezhang, and each of
    :data:`EXTREME_COMBINATIONS` on a training population (population ``"<population>/<combination>"``)."""
    kinds = (*HELD_OUT_POPULATIONS, *EXTREME_COMBINATIONS)
    pops, extremes = [], {}
    for i in range(n):
        kind = kinds[i % len(kinds)]
        if kind in EXTREME_COMBINATIONS:
            pops.append(TRAINING_POPULATIONS[(i // len(kinds)) % len(TRAINING_POPULATIONS)])
            extremes[i] = kind
        else:
            pops.append(kind)
    return _herd(model, pops, np.random.default_rng([seed, 2]), True, extremes)


def population_herd(name: str, n: int, seed: int, model: ModelData) -> list[WideGoat]:
    """``n`` does of one population (training or held out) drawn as the training herd's."""
    return _herd(model, [name] * n, np.random.default_rng([seed, 3, *name.encode()]), False)
