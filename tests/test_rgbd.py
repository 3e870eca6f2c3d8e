"""Single-view RGBD fitting: normals, a full fit of a synthetic frame, tracking, aggregation, refusals."""

from __future__ import annotations

import dataclasses
import itertools
import json
import time

import numpy as np
import pytest
import torch
import trimesh
from shared_data import need_third_party

from goatlab.capture.cameras import azure_nfov_unbinned
from goatlab.capture.frames import RGBDFrame
from goatlab.capture.sim.corridor import GOAT_CENTRE
from goatlab.eval import metrics as M
from goatlab.fit.fit_dir import FitSource, read_fit_dir
from goatlab.fit.joint import Keyframes, ShapeRefiner, fit_sequence_shape
from goatlab.fit.placement import PLACEMENT_MAE_MM, POOR_FACTOR, RECOMMENDED, CameraPose, camera_pose, placement_warnings
from goatlab.fit.quality import FRAME_BANDS, REGISTRATION_BANDS, grade
from goatlab.fit.observation import observe, pixel_normals
from goatlab.fit.result import RGBDFit
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.uncertainty import MODEL_ERROR_MM
from goatlab.fit.sequence import aggregate_measurements, fit_frames
from goatlab.fit.frame_terms import sole_vertices
from goatlab.fit.subset import SubsetGoat, hoof_bottoms, spread_vertices
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.measurements import MEASUREMENT_KEYS, Measurements
from goatlab.model import GoatModel
from goatlab.synth.herd import sample_herd
from goatlab.synth.single_view import single_view_cases


@pytest.fixture(scope="module")
def goat() -> GoatModel:
    return GoatModel.load()


@pytest.fixture(scope="module")
def cases(goat):
    rng = np.random.default_rng(5)
    herd = sample_herd(1, rng, goat.data)
    # A gait cycle in 20 frames (a goat walks a cycle in about 0.7 s: 30 frames a second); the first 4.
    return list(itertools.islice(single_view_cases(goat.data, herd, ["walking"], 20, rng, views=["side"]), 4))


@pytest.fixture(scope="module")
def fitter(goat) -> FrameFitter:
    return FrameFitter(goat)


def test_subset_model_matches_the_full_model(goat):
    sub = SubsetGoat(goat, spread_vertices(goat, 1500))
    torch.manual_seed(0)
    betas, pose = torch.randn(1, goat.num_betas) * 0.5, torch.randn(1, goat.num_joints, 3) * 0.2
    transl, scale = torch.tensor([[0.1, -0.2, 1.5]]), torch.tensor([[1.05]])
    full, part = goat(betas, pose, transl, scale), sub(betas, pose, transl, scale)
    ids = torch.as_tensor(sub.vertex_ids)
    torch.testing.assert_close(part.vertices[0], full.vertices[0, ids], atol=1e-5, rtol=0)
    torch.testing.assert_close(part.landmarks, full.landmarks, atol=1e-5, rtol=0)
    torch.testing.assert_close(part.joints, full.joints, atol=1e-5, rtol=0)


def test_the_subset_holds_every_hoof_bottom(goat):
    """Sole, toe and heel of each hoof are in the fitting subset, and the floor term's soles are them."""
    sub = SubsetGoat(goat, spread_vertices(goat, 2000))
    bottoms = hoof_bottoms(goat)
    assert all(np.isin(b, sub.vertex_ids).all() and len(b) >= 10 for b in bottoms)
    soles = sole_vertices(sub)
    assert [len(s) for s in soles] == [len(b) for b in bottoms]
    assert all(np.isin(np.asarray(sub.vertex_ids)[s], b).all() for s, b in zip(soles, bottoms))


def test_subset_model_uses_the_pose_blend_shapes(goat):
    """A model file with pose blend shapes: the subset is fitted with the model that is reported."""
    data = goat.data
    rng = np.random.default_rng(3)
    posedirs = rng.normal(scale=0.01, size=(data.num_vertices, 3, 9 * (data.num_joints - 1)))
    model = GoatModel(dataclasses.replace(data, posedirs=posedirs.astype(np.float32)), dtype=torch.float64)
    assert model.posedirs is not None
    sub = SubsetGoat(model, spread_vertices(model, 1500))
    torch.manual_seed(1)
    betas = torch.randn(1, model.num_betas, dtype=torch.float64) * 0.5
    pose = torch.randn(1, model.num_joints, 3, dtype=torch.float64) * 0.2
    transl, scale = torch.tensor([[0.1, -0.2, 1.5]], dtype=torch.float64), torch.tensor([[1.05]], dtype=torch.float64)
    full, part = model(betas, pose, transl, scale), sub(betas, pose, transl, scale)
    ids = torch.as_tensor(sub.vertex_ids)
    torch.testing.assert_close(part.vertices[0], full.vertices[0, ids], atol=1e-12, rtol=0)
    torch.testing.assert_close(part.landmarks, full.landmarks, atol=1e-12, rtol=0)
    torch.testing.assert_close(part.joints, full.joints, atol=1e-12, rtol=0)
    # The pose blend shapes move the surface here (by centimetres), so the check above has teeth.
    plain = GoatModel(data, dtype=torch.float64)(betas, pose, transl, scale)
    assert float((full.vertices - plain.vertices).abs().max()) > 0.01


def test_pixel_normals_of_a_tilted_plane_face_the_camera():
    k = azure_nfov_unbinned()
    rays = k.pixel_rays()
    n_true = np.array([0.0, -0.6, -0.8])  # a floor-like plane seen from above and in front
    depth = 2.0 / (rays @ -n_true)  # points x with n . x = -2
    xyz = rays * depth[..., None]
    rows, cols = np.array([100, 300, 575]), np.array([50, 320, 600])
    n = pixel_normals(xyz, rows, cols)
    np.testing.assert_allclose(n[:2], np.tile(n_true, (2, 1)), atol=1e-6)
    assert np.isnan(n[2]).all()  # the border row has no central difference


def test_fit_of_a_synthetic_side_view(cases, fitter, tmp_path):
    case = cases[0]
    fit = fitter.fit(observe(case.frame))
    mesh = trimesh.Trimesh(fit.posed_vertices, fit.faces, process=False)
    gt_chamfer = 0.5 * (M.scan_to_mesh(case.gt_mesh, mesh) + M.mesh_to_scan(mesh, case.gt_mesh))
    # Measured on this frame: 8 mm against the true surface; measures within 25 mm (the far side
    # of the goat is unseen, so widths rest on the shape prior).
    assert gt_chamfer < 15.0
    assert fit.quality["flag"] == "good"
    for key in MEASUREMENT_KEYS:
        assert abs(getattr(fit.measurements, key) - getattr(case.gt_measurements, key)) < 40.0, key
    assert all(np.isfinite(v) and v > 0 for v in fit.std.values())
    # The floor found in the depth agrees with the truth: hooves on it; and the fitted goat stands
    # on it too, no hoof's toe or heel through it (every vertex of the full mesh, not the subset's).
    soles = fit.ground.height(case.gt_mesh.vertices).min()
    assert abs(soles) < 0.02
    assert fit.ground.height(fit.posed_vertices).min() > -0.005
    out = fit.write(tmp_path / "fit", FitSource("frame"))
    assert read_fit_dir(out).measurements is not None
    assert (out / "measurements.json").is_file()
    # Where the camera stood, from the floor and the fit, against the simulator's camera.
    pose = camera_pose(fit.ground, fit.posed_vertices, fit.params.orient[0].detach().double().numpy())
    centre = case.camera.center
    assert pose.height_m == pytest.approx(centre[2], abs=0.03)
    flat = np.linalg.norm((centre - np.array(GOAT_CENTRE))[:2])
    assert pose.distance_m == pytest.approx(flat, abs=0.15)
    assert abs(pose.azimuth_deg) < 20.0  # a side view: within 10 degrees of square, the goat's heading jittered
    assert pose.placement().startswith("side_")
    assert json.loads((out / "fit.json").read_text())["quality"]["camera"]["placement"] == pose.placement()


@pytest.fixture(scope="module")
def tracked(cases, fitter) -> tuple[list, Keyframes]:
    """The four frames tracked, their good frames kept as keyframes."""
    keyframes = Keyframes(capacity=4)
    return list(fit_frames(((str(i), c.frame) for i, c in enumerate(cases)), fitter, keyframes=keyframes)), keyframes


def true_chamfer(fit: RGBDFit, case) -> float:
    """The fit's surface against the case's true posed surface (mm, both ways averaged)."""
    mesh = trimesh.Trimesh(fit.posed_vertices, fit.faces, process=False)
    return 0.5 * (M.scan_to_mesh(case.gt_mesh, mesh) + M.mesh_to_scan(mesh, case.gt_mesh))


def test_tracking_warm_starts_and_stays_on_the_goat(cases, fitter, tracked):
    outcomes = tracked[0]
    assert all(o.fit is not None for o in outcomes)
    assert [o.warm for o in outcomes] == [False, True, True, True]
    for o, case in zip(outcomes, cases):
        mesh = trimesh.Trimesh(o.fit.posed_vertices, o.fit.faces, process=False)
        assert M.mesh_to_scan(mesh, case.gt_mesh) < 20.0
    agg = aggregate_measurements([o.fit for o in outcomes])
    assert agg.frames_used == 4
    assert abs(agg.values["body_length"] - cases[0].gt_measurements.body_length) < 40.0
    # Against the slow (cold) fit of the same frame: measured on frame 3 (one Gauss-Newton step a
    # frame), the tracked surface 5.9 mm from the truth against the cold fit's 4.7, its measures (the
    # first frame's shape, kept) within 3.4 mm of the cold fit's.
    slow = fitter.fit(observe(cases[3].frame))
    assert true_chamfer(outcomes[3].fit, cases[3]) < true_chamfer(slow, cases[3]) + 3.0
    for key in MEASUREMENT_KEYS:
        assert abs(getattr(outcomes[3].fit.measurements, key) - getattr(slow.measurements, key)) < 10.0, key
    # No hidden state: a tracking step is a function of the frame and the last fit alone (fitting
    # another frame in between changes nothing).
    again = fitter.next_fit(cases[2].frame, outcomes[1].fit, outcomes[0].fit.metrics["chamfer"], before=outcomes[0].fit)
    assert again.start == outcomes[2].start == "tracked"
    np.testing.assert_array_equal(again.fit.posed_vertices, outcomes[2].fit.posed_vertices)


def test_one_shape_fitted_to_the_sequence(cases, fitter, tracked):
    """The joint fit: one shape (betas, scale) for all keyframes, a pose each; every keyframe's mesh
    stays on its own frame's goat, the measures are the one rest shape's, with one std."""
    outcomes, keyframes = tracked
    assert [k.name for k in keyframes.items] == [o.name for o in outcomes if o.fit.quality["flag"] == "good"]
    shape = fit_sequence_shape(fitter, keyframes.items)
    assert len(shape.fits) == len(keyframes) >= 2
    first = shape.fits[0]
    for fit, k in zip(shape.fits, keyframes.items):
        np.testing.assert_array_equal(fit.params.betas, first.params.betas)
        np.testing.assert_array_equal(fit.params.log_scale, first.params.log_scale)
        assert fit.measurements == first.measurements and fit.std == first.std
        case = cases[int(k.name)]
        mesh = trimesh.Trimesh(fit.posed_vertices, fit.faces, process=False)
        # Measured on these frames: 5-7 mm (tracked fits 6-7 mm).
        assert M.mesh_to_scan(mesh, case.gt_mesh) < 15.0, k.name
    # The poses differ: a walking goat moves its legs between frames.
    assert not torch.equal(shape.fits[0].params.pose, shape.fits[-1].params.pose)
    truth = cases[0].gt_measurements
    for key in MEASUREMENT_KEYS:
        # Measured: BL, HH and HW 13-15 mm high on this small doe (the shape prior's pull), the rest
        # within 8 mm; the tolerance leaves room for another CPU's rounding.
        assert abs(getattr(shape.measurements, key) - getattr(truth, key)) < 30.0, key
        assert np.isfinite(shape.std[key]) and shape.std[key] > 0, key
    name, best = shape.best()
    assert best.metrics["chamfer"] == min(f.metrics["chamfer"] for f in shape.fits)


def test_a_body_the_model_cannot_take_is_not_called_good(fitter):
    """The honest flag on a held-out body plan: a third-party rigged cow at a doe's withers height,
    seen from the side, fits centimetres off (measured: 70-200 mm chamfer against its surface, over
    16 frames) and is flagged failed, its std grown with the residual."""
    from goatlab.synth.foreign import FOREIGN_DATA, load_foreign_body, render_foreign_view
    from goatlab.synth.single_view import single_view_camera

    need_third_party(FOREIGN_DATA / "cow" / "cow_clean.obj")

    rng = np.random.default_rng(2)
    seen = render_foreign_view(load_foreign_body("cow"), single_view_camera("side", 2.0, rng), rng)
    fit = fitter.fit(observe(seen.frame))
    mesh = trimesh.Trimesh(fit.posed_vertices, fit.faces, process=False)
    assert 0.5 * (M.scan_to_mesh(seen.gt_mesh, mesh) + M.mesh_to_scan(mesh, seen.gt_mesh)) > 20.0
    assert fit.quality["flag"] != "good" and fit.quality["reasons"]
    assert fit.std["body_height"] > 3 * MODEL_ERROR_MM["body_height"]


def test_placement_warnings_follow_the_placement_table():
    """A frame from a mount whose widths the placement benchmark gives as poor says so, with the better
    mount's figure; the recommended mount, and one as good, say nothing."""
    high = CameraPose(height_m=2.0, down_deg=32.0, distance_m=2.3, azimuth_deg=3.0)
    assert high.placement() == "oblique_high"
    poor = [k for k, v in PLACEMENT_MAE_MM["oblique_high"].items() if v > POOR_FACTOR * PLACEMENT_MAE_MM[RECOMMENDED][k]]
    (line,) = placement_warnings(high)
    assert poor and all(k.replace("_", " ") in line for k in poor) and "2.0 m high" in line
    assert placement_warnings(CameraPose(0.9, 5.0, 2.0, 0.0)) == []  # the recommended one
    assert CameraPose(0.9, 5.0, 1.4, 0.0).placement() == "side_1.5m"
    assert CameraPose(1.0, 8.0, 2.0, -45.0).placement() == "rear_quarter"


def test_keyframes_stay_evenly_spread_in_bounded_memory():
    good = dataclasses.make_dataclass("F", [("quality", dict)])({"flag": "good"})
    poor = dataclasses.make_dataclass("F", [("quality", dict)])({"flag": "poor"})
    kf = Keyframes(capacity=4)
    assert not kf.offer("p", None, poor)  # only good fits
    kept = [i for i in range(20) if kf.offer(str(i), None, good)]
    assert [k.name for k in kf.items] == ["0", "8", "16"]  # the stride doubled twice
    assert kept[:4] == [0, 1, 2, 3] and 16 in kept and 17 not in kept
    with pytest.raises(ValueError):
        Keyframes(capacity=0)


def test_shape_refiner_refines_as_keyframes_arrive(fitter, tracked):
    outcomes, keyframes = tracked
    refiner = ShapeRefiner(fitter, capacity=4)
    refined = [refiner.offer(k.name, k.observation, k.fit) for k in keyframes.items]
    assert refined == [False] + [True] * (len(refined) - 1)  # from the second keyframe on
    assert refiner.shape is not None and len(refiner.shape.fits) == len(keyframes)
    assert len(refiner.changes_mm) == len(refined) - 2
    assert not refiner.settled  # too few refinements to tell


def test_a_background_refiner_rests_by_its_duty() -> None:
    """A refiner on a quarter of the time rests three times as long as a refinement took before the
    next (the live tracker keeps its rate); offers made meanwhile are refined after the rest."""
    good = dataclasses.make_dataclass("F", [("quality", dict)])({"flag": "good"})
    spans: list[tuple[float, float]] = []

    def refine() -> None:  # a refinement's work, 50 ms of it
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.05:
            pass
        spans.append((t0, time.monotonic()))

    refiner = ShapeRefiner(None, capacity=8, background=True, duty=0.25)
    refiner.refine = refine
    try:
        assert not refiner.offer("0", None, good)  # one keyframe: nothing to refine
        for name in ("1", "2"):
            assert refiner.offer(name, None, good)
            assert refiner.wait_idle(60)
    finally:
        refiner.close()
    (s1, e1), (s2, _) = spans
    assert s2 - e1 >= 3 * (e1 - s1)
    with pytest.raises(ValueError, match="duty"):
        ShapeRefiner(None, duty=0.0)


def _fake_fit(values: dict[str, float], flag: str = "good") -> RGBDFit:
    m = Measurements(**{k: values.get(k, 500.0) for k in MEASUREMENT_KEYS}, chest_girth_ellipse=0.0)
    return RGBDFit(params=None, posed_vertices=None, rest_vertices=None, faces=None, stages=[], metrics={},
                   quality={"flag": flag, "reasons": []}, timings_s={}, measurements=m,
                   std={k: 2.0 for k in MEASUREMENT_KEYS}, ground=None, centroid=np.zeros(3))  # fmt: skip


def test_aggregate_rejects_outliers_and_failed_fits():
    fits = [_fake_fit({"body_length": v}) for v in (800, 802, 798, 801, 799, 950)]
    fits.append(_fake_fit({"body_length": 10.0}, flag="failed"))
    agg = aggregate_measurements(fits)
    assert agg.values["body_length"] == pytest.approx(800.0)
    assert (agg.frames_used, agg.frames_rejected) == (6, 1)  # the failed fit is left out
    assert agg.outliers["body_length"] == 1  # and the 950 mm frame is an outlier of that measure
    assert agg.outliers["hip_width"] == 0
    with pytest.raises(GoatlabInputError, match="no measurement"):
        aggregate_measurements([_fake_fit({}, flag="failed")])


def test_quality_bands():
    reg = {"chamfer": 8.0, "landmark_rms": 12.0, "coverage_20mm": 0.95}
    assert grade(reg, REGISTRATION_BANDS) == {"flag": "good", "reasons": []}
    assert grade({**reg, "chamfer": 12.0}, REGISTRATION_BANDS) == {"flag": "poor", "reasons": ["chamfer 12.0 mm > 10"]}
    assert grade({**reg, "chamfer": 25.0}, REGISTRATION_BANDS)["flag"] == "failed"
    low = grade({**reg, "coverage_20mm": 0.6}, REGISTRATION_BANDS)
    assert low == {"flag": "failed", "reasons": ["only 60% of the scan within 20 mm of the fit"]}
    assert grade({**reg, "landmark_rms": 99.0}, REGISTRATION_BANDS)["flag"] == "poor"  # never fails alone
    # A tracked frame's quick metrics have no IoU: judged on the chamfer alone.
    assert grade({"chamfer": 7.0}, FRAME_BANDS)["flag"] == "good"
    assert grade({"chamfer": 26.0}, FRAME_BANDS)["flag"] == "failed"
    assert grade({"chamfer": 6.0, "silhouette_iou": 0.7}, FRAME_BANDS) == {
        "flag": "poor", "reasons": ["silhouette IoU 0.70 < 0.85"]}


def test_bad_frames_are_refused():
    k = azure_nfov_unbinned()
    h, w = k.shape
    blank = RGBDFrame(np.zeros((h, w), np.uint16), np.zeros((h, w, 3), np.uint8), k)
    with pytest.raises(GoatlabInputError):
        observe(blank)
    # An empty corridor: floor only, nothing goat-sized on it.
    rays = k.pixel_rays()
    floor = 1.2 / np.clip(rays @ np.array([0.0, 0.5, 0.0]) + 0.3, 0.05, None)
    depth = np.clip(floor * 1000, 0, 6000).astype(np.uint16)
    with pytest.raises(GoatlabInputError):
        observe(RGBDFrame(depth, np.zeros((h, w, 3), np.uint8), k))


def test_mean_template_fit_keeps_betas_at_zero(cases, goat):
    from goatlab.fit.stages import RGBD_STAGES

    stages = tuple(dataclasses.replace(s, free=tuple(p for p in s.free if p != "betas")) for s in RGBD_STAGES)
    fit = FrameFitter(goat, stages).fit(observe(cases[0].frame))
    assert float(fit.params.betas.abs().max()) == 0.0


def test_fit_with_2d_keypoints(cases, fitter, goat):
    """True landmarks projected to the image as detector keypoints: the fit takes and follows them."""
    from goatlab.fit.keypoints2d import Keypoints2D

    case = cases[0]
    truth = goat.data.landmark_positions(case.gt_mesh.vertices)
    uv = case.frame.intrinsics.project(truth)
    kp = Keypoints2D(tuple(goat.landmark_names), uv, np.full(len(uv), 0.9))
    fit = fitter.fit(observe(case.frame, kp))
    assert fit.stages[-1].terms["keypoints"] > 0  # the term is on
    with torch.no_grad():
        lm = fit.params.forward(goat).landmarks[0].numpy()
    err_px = np.linalg.norm(case.frame.intrinsics.project(lm) - uv, axis=1)
    assert np.median(err_px) < 6.0


def test_tracking_fits_cold_when_it_drifts_past_recovery(cases, fitter, monkeypatch):
    """A tracked frame whose chamfer grows past the drift bound, and whose recovery grows past the
    recovery's, is fitted cold (the frame itself, not the next)."""
    from goatlab.fit import rgbd

    monkeypatch.setattr(rgbd, "DRIFT_FACTOR", 0.0)  # every tracked or recovered fit counts as drifted
    monkeypatch.setattr(rgbd, "DRIFT_MARGIN_MM", -1e9)
    monkeypatch.setattr(rgbd, "RECOVERY_MARGIN_MM", -1e9)
    outcomes = list(fit_frames(((str(i), c.frame) for i, c in enumerate(cases[:2])), fitter))
    assert [o.start for o in outcomes] == ["cold", "cold"]


def test_a_recovery_a_little_past_the_drift_bound_is_kept_not_fitted_cold(cases, fitter, monkeypatch):
    """Every tracked fit counts as drifted, but the re-placement from the whole frame lies within the
    recovery's margin of the last cold fit: it is kept (a cold fit would take seconds for no better
    fit), the best of its tries."""
    from goatlab.fit import rgbd

    monkeypatch.setattr(rgbd, "DRIFT_FACTOR", 0.0)
    monkeypatch.setattr(rgbd, "DRIFT_MARGIN_MM", -1e9)
    outcomes = list(fit_frames(((str(i), c.frame) for i, c in enumerate(cases[:2])), fitter))
    assert [o.start for o in outcomes] == ["cold", "recovered"]
    assert outcomes[1].fit.metrics["chamfer"] < outcomes[0].fit.metrics["chamfer"] + rgbd.RECOVERY_MARGIN_MM


def test_a_lost_track_is_recovered_from_the_last_good_pose(cases, fitter, tracked, monkeypatch):
    """A constructed drift: the tracking step starts from the last good fit turned 35 degrees about the
    floor's normal and moved 6 cm, as a tracker that lost the goat leaves it. The frame is recovered
    from the good pose (not fitted cold), back on the goat, with the shape (and measurements) kept;
    and a recovery from the wrong pose itself finds the goat too (its heading searched +-30 degrees)."""
    from goatlab.fit.rgbd import FrameFitter
    from goatlab.fit.start import turned

    outcomes = tracked[0]
    good = outcomes[1].fit
    wrong = turned(good.params, good.ground.normal, 35.0, fitter.goat)
    wrong.transl += torch.tensor([[0.06, 0.0, 0.0]], dtype=wrong.transl.dtype)
    anchor = outcomes[0].fit.metrics["chamfer"]
    monkeypatch.setattr(fitter, "track_step", lambda obs, last, **kw: FrameFitter.track_step(fitter, obs, wrong))
    step = fitter.next_fit(cases[2].frame, good, anchor)
    drifted = fitter.track_step(step.observation, good)
    assert drifted.metrics["chamfer"] > anchor + 3.0  # the tracking step alone does not find the goat again
    assert step.start == "recovered" and [s.name for s in step.fit.stages] == ["recover", "track"]
    mesh = trimesh.Trimesh(step.fit.posed_vertices, step.fit.faces, process=False)
    assert M.mesh_to_scan(mesh, cases[2].gt_mesh) < 12.0  # measured: 6 mm
    assert step.fit.measurements == good.measurements  # the shape kept: no measuring
    lost = dataclasses.replace(good, params=wrong)
    from_wrong = fitter.recover(step.observation, lost)
    assert from_wrong.metrics["chamfer"] < anchor + 3.0, from_wrong.metrics
