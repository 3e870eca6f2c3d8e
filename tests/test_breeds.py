"""The wider herd (``goatlab.synth.breeds``) and the foreign body (``goatlab.synth.foreign``).

- Each breed's sampled does measure, on average, within one within-population SD of its published
  means; the solved factors are within their bounds.
- The third-party cow loads in the model frame at 0.72 m withers, watertight, with its poses, and a
  rendered side frame holds its pixels, whose depth lies on the returned camera-frame truth.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from shared_data import need_third_party

from goatlab.io.errors import GoatlabInputError
from goatlab.measure.goat import measure_model_mesh
from goatlab.model import ModelData
from goatlab.synth.breeds import (
    BREED_MEASURES,
    BREEDS,
    FACTOR_BOUNDS,
    SOLVED_FACTORS,
    breed_measures,
    sample_breed_herd,
)
from goatlab.synth.foreign import (
    FOREIGN_DATA,
    WITHERS_HEIGHT_M,
    hoof_points,
    load_foreign_body,
    load_foreign_posed,
    render_foreign_view,
    withers_height_m,
)
from goatlab.synth.herd import template_correspondence
from goatlab.synth.single_view import single_view_camera
from goatlab.template.morph import shape_goat


def test_solved_factors_within_bounds() -> None:
    for breed in BREEDS.values():
        assert breed.means_mm and set(breed.means_mm) <= set(BREED_MEASURES), breed.name
        assert set(breed.sd_mm) == set(breed.means_mm) and all(v > 0 for v in breed.sd_mm.values()), breed.name
        for k in SOLVED_FACTORS:
            lo, hi = FACTOR_BOUNDS[k]
            assert lo <= getattr(breed.anatomy, k) <= hi, (breed.name, k)


@pytest.mark.parametrize("name", list(BREEDS))
def test_breed_does_measure_the_published_means(model_data: ModelData, name: str) -> None:
    """Three does (one morph each): their mean is within one SD of every published mean."""
    breed = BREEDS[name]
    rng = np.random.default_rng([7, list(BREEDS).index(name)])  # each breed its own draws
    goats = sample_breed_herd(breed, 3, rng, model_data)
    assert [g.goat_id for g in goats] == [f"{name}_{i:03d}" for i in range(3)]
    corr = template_correspondence(model_data)
    measured = [breed_measures(model_data, shape_goat(corr, g.anatomy)) for g in goats]
    for k, published in breed.means_mm.items():
        mean = float(np.mean([m[k] for m in measured]))
        print(f"{name} {k}: published {published:.0f} +- {breed.sd_mm[k]:.0f}, three does {mean:.0f} mm")
        assert abs(mean - published) <= breed.sd_mm[k], (name, k, mean, published)


def test_chest_depth_of_the_mean_doe(model_data: ModelData) -> None:
    """The template's doe: ~0.38 m deep (its design, body_plan), and the girth the tape gives."""
    m = breed_measures(model_data, model_data.rig_template)
    assert 355.0 < m["chest_depth"] < 395.0
    assert m["chest_girth"] == pytest.approx(measure_model_mesh(model_data, model_data.rig_template).chest_girth)


def test_cow_loads_in_the_model_frame_at_doe_withers() -> None:
    need_third_party(FOREIGN_DATA / "cow" / "cow_clean.obj")
    body = load_foreign_posed("cow")
    rest = body.rest
    assert rest.is_watertight and len(rest.vertices) == 11666
    assert withers_height_m(rest) == pytest.approx(WITHERS_HEIGHT_M, abs=1e-9)
    assert rest.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-12)
    hooves = hoof_points(rest)
    assert hooves.fore[0] == pytest.approx(-hooves.hind[0])  # hooves centred about x = 0
    # +X toward the head: the horns (top 5 % of the height) stand ahead of the fore hooves; +Z up.
    top = rest.vertices[rest.vertices[:, 2] > 0.95 * rest.vertices[:, 2].max()]
    assert top[:, 0].mean() > hooves.fore[0]
    # Its poses: same vertices and faces, same scale (skinned rigid bones: the median edge keeps its
    # length), each on the ground.
    assert len(body.poses) == 7
    for posed in body.poses:
        assert np.array_equal(posed.faces, rest.faces) and posed.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-12)
        ratio = np.median(posed.edges_unique_length / rest.edges_unique_length)
        assert ratio == pytest.approx(1.0, abs=0.01)
    assert np.array_equal(load_foreign_body("cow").vertices, rest.vertices)
    with pytest.raises(GoatlabInputError, match="unknown foreign body"):
        load_foreign_body("horse")


def test_withers_rule_on_the_mean_doe(model_data: ModelData) -> None:
    """On the template's doe the rule lands within 10 mm of the withers keypoint's height."""
    goat = trimesh.Trimesh(model_data.rig_template.astype(np.float64), model_data.f, process=False)
    keypoint = measure_model_mesh(model_data, model_data.rig_template).body_height / 1000.0
    assert withers_height_m(goat) == pytest.approx(keypoint, abs=0.010)


def test_cow_side_frame_holds_the_cow() -> None:
    need_third_party(FOREIGN_DATA / "cow" / "cow_clean.obj")
    rest = load_foreign_body("cow")
    rng = np.random.default_rng(3)
    cam = single_view_camera("side", 2.0, rng)
    view = render_foreign_view(rest, cam, rng)
    assert view.frame.depth.shape == cam.intrinsics.shape and view.mask.sum() > 5000
    pts = cam.intrinsics.unproject(view.frame.depth.astype(np.float64) / 1000.0)[view.mask]
    _, dist, _ = trimesh.proximity.closest_point(view.gt_mesh, pts[:: max(1, len(pts) // 2000)])
    assert np.median(dist) < 0.005  # the readings lie on the camera-frame truth (sensor noise aside)
