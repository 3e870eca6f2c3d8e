"""Scan registration: rigid alignment, priors, and full fits of shipped synthetic scans."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from goatlab.fit.fit_dir import read_fit_dir
from goatlab.fit.priors import CollisionModel, joint_limits
from goatlab.fit.register import GroundTruth, Scan, register_files, register_scan
from goatlab.fit.rigid import umeyama
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import Landmark, LandmarkSet, read_landmarks
from goatlab.io.meshes import load_mesh
from goatlab.model import GoatModel
from goatlab.model.skeleton import JOINT_INDEX, LANDMARK_NAMES

from conftest import REPO

SCAN_DIR = REPO / "sample_data" / "synth" / "goat_002" / "walking_00"


@pytest.fixture(scope="module")
def goat() -> GoatModel:
    return GoatModel.load()


@pytest.fixture(scope="module")
def scan() -> Scan:
    return Scan.from_geometry(load_mesh(SCAN_DIR / "scan.ply"), "scan.ply")


@pytest.fixture(scope="module")
def truth() -> GroundTruth:
    gt = GroundTruth.from_dir(SCAN_DIR / "gt")
    assert gt is not None
    return gt


def test_umeyama_recovers_a_similarity_with_weights():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3))
    rot = Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix()
    dst = 1.7 * src @ rot.T + [0.5, -2.0, 3.0]
    w = np.ones(20)
    dst[:5] += 10.0  # outliers with zero weight must not matter
    w[:5] = 0.0
    sim = umeyama(src, dst, w)
    np.testing.assert_allclose(sim.rotation, rot, atol=1e-10)
    assert sim.scale == pytest.approx(1.7)
    assert sim.rms(src, dst, w) < 1e-10
    with pytest.raises(GoatlabInputError, match="at least 3"):
        umeyama(src, dst, np.r_[np.ones(2), np.zeros(18)])


def test_joint_limits_mirror_left_and_right():
    lo, hi = joint_limits()
    left, right = JOINT_INDEX["hip_l"], JOINT_INDEX["hip_r"]
    np.testing.assert_allclose(lo[left, 1], lo[right, 1])  # flexion is the same on both sides
    np.testing.assert_allclose(lo[left, [0, 2]], -hi[right, [0, 2]])  # roll and yaw mirror
    assert np.isinf(lo[0]).all()  # the root is free


def test_collision_term_is_zero_at_rest_and_grows_when_legs_cross(goat):
    d = goat.data
    coll = CollisionModel.build(d.v_template, d.J_regressor @ d.v_template, d.weights, d.parents)
    rest = goat()
    at_rest = float(coll.loss(rest.vertices, rest.joints))
    assert at_rest < 5e-6  # the udder touches the thighs: about 2 mm RMS, below the capsules' slack
    pose = torch.zeros(1, goat.num_joints, 3)
    pose[0, JOINT_INDEX["hip_l"], 0] = -0.2  # swing both hind legs under the body, into each other
    pose[0, JOINT_INDEX["hip_r"], 0] = 0.2
    crossed = goat(pose=pose)
    assert float(coll.loss(crossed.vertices, crossed.joints)) > 20 * at_rest


@pytest.fixture(scope="module")
def fit_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("reg") / "fit"


@pytest.fixture(scope="module")
def full_fit(goat, fit_dir):
    return register_files(SCAN_DIR / "scan.ply", SCAN_DIR / "scan.landmarks.json", fit_dir, goat, goat_id="goat_002")


def test_registration_recovers_pose_and_shape(full_fit):
    m = full_fit.metrics
    # Measured on this scan: gt chamfer 1.2 mm, joints 4 mm, rest shape 7 mm (the rest error holds
    # the goat's out-of-space detail), landmark residual 2.4 mm.
    assert m["gt_chamfer"] < 3.0
    assert m["gt_joint_error"] < 15.0
    assert m["gt_rest_vertex_error"] < 15.0
    assert m["landmark_rms"] < 10.0
    assert full_fit.quality["flag"] == "good"
    assert [s.name for s in full_fit.stages] == ["landmarks", "pose", "shape", "detail"]
    assert sum(s.converged for s in full_fit.stages) >= 2  # stages stop on convergence, not a count
    assert all(s.iterations < 200 for s in full_fit.stages if s.converged)


def test_rest_mesh_is_the_inverse_lbs_of_the_posed_mesh(full_fit, goat):
    """Posing the rest mesh (displacements included) with the fitted pose gives the posed mesh."""
    p = full_fit.params
    with torch.no_grad():
        out = p.forward(goat)
        rest = out.v_shaped[0] * p.scale()[0, 0]
    np.testing.assert_allclose(rest.numpy(), full_fit.rest_vertices, atol=1e-6)
    np.testing.assert_allclose(out.vertices[0].numpy(), full_fit.posed_vertices, atol=1e-6)
    assert np.abs(p.displacements.numpy()).max() > 1e-4  # the detail stage moved the surface


def test_registration_with_a_third_of_the_landmarks_occluded(goat, scan, truth):
    lms = read_landmarks(SCAN_DIR / "scan.landmarks.json")
    rng = np.random.default_rng(1)
    hidden = set(rng.choice(LANDMARK_NAMES, size=11, replace=False))
    occluded = LandmarkSet(
        [Landmark(lm.name, "occluded", None) if lm.name in hidden else lm for lm in lms], lms.units, lms.scan
    )
    reg = register_scan(scan, occluded, goat, ground_truth=truth)
    assert reg.metrics["gt_chamfer"] < 4.0
    assert reg.metrics["gt_joint_error"] < 20.0


def test_bad_landmarks_are_refused(goat, scan):
    lms = read_landmarks(SCAN_DIR / "scan.landmarks.json")
    few = LandmarkSet([lm if i < 3 else Landmark(lm.name, "occluded", None) for i, lm in enumerate(lms)], "m", lms.scan)
    with pytest.raises(GoatlabInputError, match="only 3 landmarks"):
        register_scan(scan, few, goat)
    moved = LandmarkSet([dataclasses.replace(lm, position=lm.position + [0.0, 0.4, 0.0]) for lm in lms if lm.position is not None], "m")
    with pytest.raises(GoatlabInputError, match="off the scan"):
        register_scan(scan, moved, goat)


def test_a_box_is_not_reported_as_a_good_goat(goat):
    box = trimesh.creation.box(extents=(0.9, 0.3, 0.6)).subdivide_to_size(0.01)  # vertices within a centimetre
    box.apply_translation([0.1, 0.0, 0.6])
    rng = np.random.default_rng(0)
    rest = goat.data.landmark_positions(goat.data.v_template.astype(float))
    # Landmarks snapped onto the box where the mean goat's would be.
    on_box = trimesh.proximity.closest_point(box, rest)[0]
    lms = LandmarkSet([Landmark(n, "placed", p) for n, p in zip(LANDMARK_NAMES, on_box)], "m")
    reg = register_scan(Scan.from_geometry(box, "box.ply"), lms, goat, seed=int(rng.integers(100)))
    assert reg.quality["flag"] != "good"
    assert reg.quality["reasons"]


def test_register_files_writes_a_fit_folder(full_fit, fit_dir):
    reg, out = full_fit, fit_dir
    result = read_fit_dir(out)
    assert result.source.goat_id == "goat_002"
    assert result.metrics["chamfer"] == pytest.approx(reg.metrics["chamfer"])
    rest = load_mesh(out / "rest.ply", units="m")
    np.testing.assert_allclose(rest.vertices, reg.rest_vertices, atol=1e-6)
    gt = json.loads((SCAN_DIR / "gt" / "measurements.json").read_text())
    for key in ("body_length", "body_height", "hip_height", "chest_girth"):
        assert abs(getattr(result.measurements, key) - gt[key]) < 25.0, key
