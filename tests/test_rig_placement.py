"""Rig set-ups: recognised from their cameras' poses about the goat, warned about when the placement
benchmark gives them as poor, the rig's std from its own model error, and a side + overhead rig fitted
jointly closer to the truth than its side camera alone."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from goatlab.eval import metrics as M
from goatlab.fit import uncertainty
from goatlab.fit.placement import (RIG_MAE_MM, RIG_RECOMMENDED, RIG_SETUPS, recognise_setup, rig_camera_poses,
                                   rig_warnings, setup_warnings)  # fmt: skip
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.rig_observation import RigFrame, observe_rig
from goatlab.model import GoatModel
from goatlab.synth.herd import rest_mesh, template_correspondence
from goatlab.synth.rig_views import matched_rig_cases, rig_cameras
from goatlab.synth.sequences import pose_goat, sequence
from goatlab.synth.wide_herd import training_herd

SEED = 1011  # bench_placement's in-family rig row (--seed 11), where the margins below were measured


@pytest.fixture(scope="module")
def model() -> GoatModel:
    return GoatModel.load()


@pytest.fixture(scope="module")
def goat_in_corridor(model):
    """A training doe standing and walking in the corridor: posed vertices (N, 3) world, root rotation (3,)."""
    data = model.data
    goat = training_herd(1, 3, data)[0]
    rest = rest_mesh(goat, data, template_correspondence(data))
    out = []
    for category, seed in (("standing", 0), ("walking", 1)):
        posed = sequence(category, 1, np.random.default_rng(seed))[0]
        out.append((pose_goat(data, rest, posed)[0], np.asarray(posed.pose[0], float)))
    return out


@pytest.mark.parametrize("setup", list(RIG_SETUPS))
def test_each_setup_is_recognised_from_its_drawn_cameras(goat_in_corridor, setup):
    for seed in range(4):
        for verts, orient in goat_in_corridor:
            cameras = rig_cameras(setup, np.random.default_rng([seed, 7]))
            poses = rig_camera_poses(cameras, verts, orient)
            assert recognise_setup(poses) == setup, [p.summary() for p in poses]
            # The cameras' order in the rig file does not matter.
            assert recognise_setup(poses[::-1]) == setup


def test_a_lone_overhead_or_three_cameras_are_no_known_setup(goat_in_corridor):
    verts, orient = goat_in_corridor[0]
    rng = np.random.default_rng(3)
    overhead = [c for c in rig_cameras("side+overhead", rng) if c.name == "overhead"]
    assert recognise_setup(rig_camera_poses(overhead, verts, orient)) is None
    three = rig_cameras("side+oblique", rng) + overhead
    assert recognise_setup(rig_camera_poses(three, verts, orient)) is None
    # Two side cameras on the same side are not two sides.
    a, b = rig_cameras("side", np.random.default_rng(1))[0], rig_cameras("side", np.random.default_rng(1))[0]
    same = rig_camera_poses([a, b], verts, orient)
    assert same[0].left == same[1].left and recognise_setup(same) is None


def test_a_poor_setup_is_warned_about_and_a_good_one_is_not():
    poor = [s for s in RIG_MAE_MM if setup_warnings(s)]
    assert "side" in poor and "side+oblique" in poor
    line = setup_warnings("side")[0]
    assert "chest girth" in line and RIG_RECOMMENDED.replace("_", " ") in line
    assert setup_warnings(RIG_RECOMMENDED) == [] and setup_warnings("corridor") == [] and setup_warnings(None) == []
    assert rig_warnings({"cameras": ["a"], "missing": {}, "setup": "side+oblique"}) == setup_warnings("side+oblique")
    assert rig_warnings({"cameras": ["a", "b"], "missing": {}, "setup": RIG_RECOMMENDED}) == []


def test_a_rig_that_sees_the_far_side_keeps_a_smaller_model_error():
    for setup in ("two_sides", "side+overhead", "corridor"):
        err = uncertainty.rig_model_error(setup)
        assert all(err[k] < uncertainty.MODEL_ERROR_MM[k] for k in uncertainty.PRIOR_DECIDED)
    assert uncertainty.rig_model_error(None) == uncertainty.MODEL_ERROR_MM


def _true_chamfer(fit, gt: trimesh.Trimesh) -> float:
    mesh = trimesh.Trimesh(fit.posed_vertices, fit.faces, process=False)
    return 0.5 * (M.scan_to_mesh(gt, mesh) + M.mesh_to_scan(mesh, gt))


def test_side_and_overhead_fitted_jointly_beat_the_side_camera_alone(model):
    """Three standing does (bench_placement's in-family row). Measured: the side camera alone 8.6 mm
    of true surface error, chest width 21.4 and hip width 20.2 mm MAE; with the overhead camera 3.5,
    2.2 and 5.7 mm (per doe the surface 4.8 -> 4.1, 10.2 -> 3.6, 10.7 -> 2.8 mm). The margins asserted
    are a third to a half of those gaps."""
    fitter = FrameFitter(model)
    goats = training_herd(3, SEED, model.data)
    rows = {"joint": [], "side": []}
    for case in matched_rig_cases(model.data, goats, ["standing"], "side+overhead", SEED):
        side = [n for n in case.frame.cameras if n != "overhead"]
        alone = RigFrame({n: case.frame.frames[n] for n in side}, {n: case.frame.cameras[n] for n in side})
        for label, frame, setup in (("joint", case.frame, "side+overhead"), ("side", alone, "side")):
            fit = fitter.fit(observe_rig(frame))
            assert fit.rig["setup"] == setup
            truth = case.gt_measurements
            rows[label].append((_true_chamfer(fit, case.gt_mesh), abs(fit.measurements.chest_width - truth.chest_width),
                                abs(fit.measurements.hip_width - truth.hip_width)))  # fmt: skip
    joint, alone = np.mean(rows["joint"], axis=0), np.mean(rows["side"], axis=0)
    assert joint[0] <= alone[0] - 2.0  # true surface error, mm (measured gap 5.1)
    assert joint[1] <= alone[1] - 8.0  # chest width (19.2)
    assert joint[2] <= alone[2] - 5.0  # hip width (14.5)
