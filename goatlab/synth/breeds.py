"""A wider herd: body plans of goat populations other than the paper's 6-18-month Saanen cohort.

Each :class:`Breed` holds a population's published means (only the measures published), its source,
the within-population standard deviations, and the :class:`~goatlab.template.anatomy.GoatAnatomy`
factors of its mean doe. The factors are solved, not set by hand: ``scripts/solve_breed_anatomy.py``
fits them (bounded least squares) so that the template generator's doe with those factors measures
the published means, and prints the table below. :func:`sample_breed_herd` draws does around a
breed's factors with the herd's spreads, as :func:`goatlab.synth.herd.sample_herd` does for the
Saanen cohort, so they go through :func:`goatlab.synth.herd.rest_mesh` and the single-view renderer
the same way.

Figures are from ``shared/spec/goat_proportions.md``. Spreads: a published SD where given, otherwise
the CVs that document lists (heights ~5 %, lengths and girth 6-8 %: 7 % here, widths ~10 %).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
import trimesh

from goatlab.measure.girth import chest_loop, fit_plane, plane_frame
from goatlab.measure.goat import measure_model_mesh, model_keypoints
from goatlab.measure.measurements import GIRTH_KEYPOINT_NAMES, MEASUREMENT_KEYS
from goatlab.model.model_file import ModelData
from goatlab.synth.herd import SyntheticGoat, sample_detail, template_correspondence
from goatlab.template.anatomy import ANATOMY_SD, GoatAnatomy
from goatlab.template.morph import shape_goat

# The measures a breed may publish: the six (``goatlab.measure.measurements``) and chest depth.
BREED_MEASURES: tuple[str, ...] = (*MEASUREMENT_KEYS, "chest_depth")
# The factors the solver fits; the others (neck, head) no published measure constrains: they stay
# at 1.0, and the udder is set per breed (a kid's is the smallest, :data:`UDDER_FLOOR`).
SOLVED_FACTORS: tuple[str, ...] = (
    "size", "length", "leg_length", "chest_depth", "chest_width", "hip_width", "condition", "rump_rise",
)  # fmt: skip
# Bounds of the solved factors: a goat the template generator can still build.
FACTOR_BOUNDS: dict[str, tuple[float, float]] = {
    "size": (0.6, 1.3),
    "length": (0.7, 1.3),
    "leg_length": (0.7, 1.4),
    "chest_depth": (0.6, 1.4),
    "chest_width": (0.6, 1.4),
    "hip_width": (0.6, 1.4),
    "condition": (0.7, 1.3),
    "rump_rise": (0.0, 3.0),
}
# Smallest udder drawn (as :func:`goatlab.template.anatomy.anatomy_for_age`): a kid's, set not solved.
# Below it the morph folds the udder into the thighs (hundreds of crossing faces at 0.15).
UDDER_FLOOR = 0.4


def _sd(means: Mapping[str, float], cv: Mapping[str, float]) -> dict[str, float]:
    """SDs (mm) from CVs (fractions), for the measures in ``means``."""
    return {k: round(means[k] * cv[k], 1) for k in means}


# The doc's general CVs: heights ~5 %, lengths and girth 6-8 %, widths ~10 %; chest depth as Hezhang.
_CV = {"body_height": 0.05, "hip_height": 0.05, "body_length": 0.07, "chest_girth": 0.07, "chest_width": 0.10,
       "hip_width": 0.10, "chest_depth": 0.067}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Breed:
    """A population's body plan.

    Attributes:
        name: id prefix of its does, e.g. ``"saanen_adult"``.
        description: who was measured.
        source: where the means come from.
        age_months: the age its does are given (published, or 36 for "adult" where no age is given).
        means_mm: published means, millimetres, keys of :data:`BREED_MEASURES` (only those published).
        sd_mm: within-population SDs, millimetres, same keys.
        anatomy: the mean doe's factors (solved by ``scripts/solve_breed_anatomy.py``).
    """

    name: str
    description: str
    source: str
    age_months: float
    means_mm: Mapping[str, float]
    sd_mm: Mapping[str, float]
    anatomy: GoatAnatomy


_SAANEN_ADULT = {"body_height": 754.0, "hip_height": 757.0, "body_length": 802.0, "chest_girth": 866.0}
_HAIR = {"body_height": 748.0, "hip_height": 758.0, "body_length": 806.0, "chest_girth": 868.0}
_MOROCCAN = {"body_height": 718.0, "chest_girth": 750.0}
_HEZHANG = {"body_height": 610.0, "chest_depth": 309.0, "chest_width": 191.0, "hip_width": 159.0}
_KIDS = {"body_height": 516.0, "hip_height": 521.0, "body_length": 517.0, "chest_girth": 511.0}

# Mean factors solved by ``scripts/solve_breed_anatomy.py`` (its output pasted; projected doe's
# residuals, achieved - published, mm, in the comments; every one under 0.1 SD). The mean does'
# unpublished measures (mm): saanen_adult CW 199, HW 224, chest depth 341; turkish_hair CW 200, HW 223,
# depth 342; moroccan BL 759, HH 744, CW 173, HW 199, depth 296; hezhang BL 660, HH 632, CG 800; saanen_kid
# CW 119, HW 140, depth 201.
_SOLVED: dict[str, GoatAnatomy] = {
    "saanen_adult": GoatAnatomy(size=1.0154, length=1.0163, leg_length=1.0685, chest_depth=0.9193, chest_width=0.9567, hip_width=1.0000, condition=0.9523, rump_rise=0.2917),  # WH -2.8, HH +2.5, BL +0.0, CG +0.6
    "turkish_hair": GoatAnatomy(size=1.0137, length=1.0224, leg_length=1.0573, chest_depth=0.9249, chest_width=0.9616, hip_width=1.0000, condition=0.9497, rump_rise=0.5023),  # WH -2.0, HH +1.8, BL -0.0, CG +0.5
    "moroccan": GoatAnatomy(size=0.9670, length=1.0025, leg_length=1.0781, chest_depth=0.8675, chest_width=0.9434, condition=0.8823, rump_rise=1.0001),  # WH -0.3, CG +0.6
    "hezhang": GoatAnatomy(size=0.8411, length=1.0007, leg_length=1.0248, chest_depth=0.9994, chest_width=1.0945, hip_width=0.8296, condition=0.9615, rump_rise=1.0000),  # WH -0.1, chest depth +0.0, CW -0.2, HW +0.2
    "saanen_kid": GoatAnatomy(size=0.6774, length=0.9758, leg_length=1.1269, chest_depth=0.8412, chest_width=0.9258, hip_width=1.0001, condition=0.8814, udder_size=0.4000, rump_rise=0.4269),  # WH -1.8, HH +1.4, BL +0.1, CG +0.5
}  # fmt: skip

BREEDS: dict[str, Breed] = {
    b.name: b
    for b in (
        Breed("saanen_adult", "Saanen does, adult", "Russian study, molochnoe.ru/journal/en/node/1046", 36.0,
              _SAANEN_ADULT, _sd(_SAANEN_ADULT, _CV), _SOLVED["saanen_adult"]),
        Breed("turkish_hair", "Turkish Hair goat, adult does, n=675", "eurasianjvetsci.org/summary_en.php3?id=1116",
              36.0, _HAIR, _sd(_HAIR, _CV), _SOLVED["turkish_hair"]),
        Breed("moroccan", "Moroccan goats, adult", "lst.uk.ac.ir/article_1515.html", 36.0, _MOROCCAN,
              {"body_height": 34.1, "chest_girth": 52.6}, _SOLVED["moroccan"]),  # published SDs
        Breed("hezhang", "Hezhang black goat (meat type), n=100; rump width taken as hip width",
              "animbiosci.org/journal/view.php?number=25571", 36.0, _HEZHANG,
              _sd(_HEZHANG, {"body_height": 0.063, "chest_depth": 0.067, "chest_width": 0.109, "hip_width": 0.096}),
              _SOLVED["hezhang"]),  # published CVs
        Breed("saanen_kid", "Turkish Saanen female kids, ~90 days, n=136", "eurasianjvetsci.org/summary_en.php3?id=990",
              3.0, _KIDS, _sd(_KIDS, _CV), _SOLVED["saanen_kid"]),
    )
}  # fmt: skip


def chest_depth_mm(mesh: trimesh.Trimesh, keypoints: Mapping[str, np.ndarray]) -> float:
    """Chest depth, millimetres: the vertical extent of the chest's section in the girth plane (the
    plane of the girth ring keypoints, where the tape goes), i.e. withers to sternum behind the elbows.

    Args:
        mesh: the goat surface in the standing rest pose, metres, model frame.
        keypoints: the measurement keypoints (:func:`goatlab.measure.goat.model_keypoints`).
    """
    centroid, normal = fit_plane(np.stack([keypoints[n] for n in GIRTH_KEYPOINT_NAMES]))
    loop = chest_loop(mesh, plane_frame(centroid, normal), inside=centroid)
    return 1000.0 * float(np.ptp(loop[:, 1]))


def breed_measures(model: ModelData, vertices: np.ndarray) -> dict[str, float]:
    """Every measure of :data:`BREED_MEASURES` (mm) of a rest-pose mesh (N, 3) metres, model topology."""
    out = measure_model_mesh(model, vertices).as_dict()
    mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), model.f, process=False)
    out["chest_depth"] = chest_depth_mm(mesh, model_keypoints(model, mesh.vertices))
    return out


def anatomy_from_z(mean: GoatAnatomy, z: Mapping[str, float], spreads: Mapping[str, float] = ANATOMY_SD) -> GoatAnatomy:
    """A doe ``z`` standard deviations (``spreads``) from a breed's mean factors, per factor.

    Factors vary in proportion to the mean (``mean * (1 + sd z)``), the rump's rise by ``sd z`` about
    its mean (at least 0), the udder at least :data:`UDDER_FLOOR`, as in
    :func:`goatlab.template.anatomy.anatomy_for_age`. A factor missing from ``z`` stays at the mean.
    """
    values = dataclasses.asdict(mean)
    for k, sd in spreads.items():
        m, zk = getattr(mean, k), float(z.get(k, 0.0))
        values[k] = max(0.0, m + sd * zk) if k == "rump_rise" else m * (1.0 + sd * zk)
    values["udder_size"] = max(UDDER_FLOOR, values["udder_size"])
    return GoatAnatomy(**values)


def draw_anatomy(mean: GoatAnatomy, rng: np.random.Generator) -> GoatAnatomy:
    """One doe around a breed's mean factors, with the herd's spreads (:data:`ANATOMY_SD`, see
    :func:`anatomy_from_z`)."""
    return anatomy_from_z(mean, {k: rng.standard_normal() for k in ANATOMY_SD})


def sample_breed_herd(breed: Breed, n: int, rng: np.random.Generator, model: ModelData) -> list[SyntheticGoat]:
    """``n`` does of ``breed`` (ids ``<breed>_000`` ...), each with individual detail.

    The detail (:func:`goatlab.synth.herd.sample_detail`) places its bulges on the doe's own body
    (its anatomy's unprojected shape), so that they sit on a kid as on an adult.
    """
    corr = template_correspondence(model)
    goats = []
    for i in range(n):
        anatomy = draw_anatomy(breed.anatomy, rng)
        body = shape_goat(corr, anatomy, project=False)
        goats.append(SyntheticGoat(f"{breed.name}_{i:03d}", breed.age_months, anatomy,
                                   sample_detail(rng, body, model.part_labels)))  # fmt: skip
    return goats
