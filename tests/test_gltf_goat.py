"""The held-out Pablo444 goat ("Goat+motions", CC-BY 4.0; ``goatlab.synth.gltf_goat``): the .gltf
with its external .bin read, posed by its animations, scaled, measured by the stated rules and
rendered; and the animation sampler's interpolations on hand-made channels (no file needed)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from shared_data import SHARED_DATA, need_third_party

from goatlab.io.errors import GoatlabInputError
from goatlab.model.gltf_animation import Channel

GOAT_DIR = SHARED_DATA / "goat_pablo444_ccby"


@pytest.fixture(scope="module")
def goat():
    from goatlab.synth.gltf_goat import load_gltf_goat

    return load_gltf_goat(need_third_party(GOAT_DIR))


def test_the_file_loads_with_its_counts(goat) -> None:
    mesh = goat.skin.mesh
    assert mesh.vertices.shape == (1460, 3) and mesh.faces.shape == (2336, 3)
    assert len(mesh.joint_names) == 31 and len(goat.animation_names) == 11
    assert {"walk", "trot", "run", "idle", "laydown"} <= {n.rsplit("_CINEMA_4D_Main", 1)[0] for n in goat.animation_names}
    assert len(goat.keep) == 1188 and goat.faces.shape == (2336, 3)  # welded along the texture seams
    # The horns: two charts of 85 triangles, above the head, one on each side.
    horns = goat.posed().vertices[np.unique(goat.faces[goat.horn_faces])]
    assert goat.horn_faces.sum() == 170
    assert horns[:, 2].min() > 0.85 and (horns[:, 1] > 0).any() and (horns[:, 1] < 0).any()
    with pytest.raises(GoatlabInputError, match="no animation 'gallop'"):
        goat.skin.animation("gallop")


def test_model_frame_and_scale(goat) -> None:
    from goatlab.synth.foreign import WITHERS_HEIGHT_M, withers_height_m

    rest = goat.posed()
    names = goat.skin.mesh.joint_names
    joints = goat.scale * goat.skin.mesh.joint_positions @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]).T + goat.shift
    head, pelvis = joints[names.index("Head_09")], joints[names.index("Spine_01_01")]
    assert head[0] > pelvis[0] + 0.5 and head[2] > pelvis[2]  # faces +X, head up
    assert joints[names.index("L_Hip_021"), 1] > 0 > joints[names.index("R_Hip_025"), 1]  # left is +Y
    assert abs(rest.vertices[:, 2].min()) < 1e-9  # standing on z = 0
    assert withers_height_m(rest) == pytest.approx(WITHERS_HEIGHT_M, abs=1e-9)
    # A goat's proportions (the data README: length : height about 1.36): hip near the withers.
    assert 0.70 < goat.heights.hip_m < 0.76 and goat.heights.withers_m == pytest.approx(WITHERS_HEIGHT_M)


def test_walk_moves_keeps_its_feet_down_and_loops(goat) -> None:
    rest = goat.vertices()
    duration = goat.duration("walk")
    frames = [goat.vertices("walk", s * duration) for s in np.linspace(0.0, 0.9, 7)]
    for v in frames:
        assert np.abs(v - rest).max() > 0.05  # legs and head move by centimetres
        assert abs(v[:, 2].min()) < 0.01  # some hoof on the floor, none below it by a centimetre
    t = 0.3 * duration
    np.testing.assert_allclose(goat.vertices("walk", t + duration), goat.vertices("walk", t), atol=1e-12)
    # The loop's seam (last keyframe to the first) jumps no more than one keyframe step moves it.
    keys = goat.skin.animation("walk").channels[0].times
    step = np.abs(goat.vertices("walk", keys[2]) - goat.vertices("walk", keys[3])).max()
    seam = np.abs(goat.vertices("walk", duration - 1e-9) - goat.vertices("walk", 0.0)).max()
    assert seam < max(step, 0.01) * 1.5
    # The idle animation closes: its last pose is its first.
    idle = goat.duration("idle")
    assert np.abs(goat.vertices("idle", idle - 1e-9) - goat.vertices("idle", 0.0)).max() < 1e-3


def test_a_rendered_frame_has_the_goat_with_depth(goat) -> None:
    from goatlab.synth.gltf_goat import gltf_goat_cases

    case = next(gltf_goat_cases(goat, seed=3, views=("side",), times={"walk": (0.25,)}))
    assert case.name == "pablo walk 0.25 side" and case.view.frame.mask is None
    mask, depth = case.view.mask, case.view.frame.depth
    assert mask.sum() > 5000 and (depth[mask] > 0).all()
    # The goat's depth agrees with its surface's distance from the camera (metres vs millimetres).
    z = case.view.gt_mesh.vertices[:, 2]
    assert z.min() - 0.05 < np.median(depth[mask]) / 1000 < z.max() + 0.05
    no_horns = case.gt_mesh_no_horns
    # The horns' own 40 welded vertices each go with them (their base rings are the head's too).
    assert len(no_horns.faces) == 2336 - 170 and len(no_horns.vertices) == 1188 - 2 * 40
    assert no_horns.vertices[:, 1].min() > case.view.gt_mesh.vertices[:, 1].min() + 0.05  # camera y down: horns on top


def test_case_folder_is_written(goat, tmp_path) -> None:
    import json

    from goatlab.capture.frames import read_frame
    from goatlab.synth.gltf_goat import gltf_goat_cases, write_gltf_goat_case

    case = next(gltf_goat_cases(goat, seed=1, views=("oblique",), times={"idle": (0.5,)}))
    out = write_gltf_goat_case(tmp_path / "frame", case)
    frame = read_frame(out)
    assert frame.mask is None and np.array_equal(frame.depth, case.view.frame.depth)
    truth = json.loads((out / "gt" / "truth.json").read_text())
    assert truth["withers_height_mm"] == pytest.approx(720.0) and "Pablo444" in truth["credit"]
    assert (out / "gt" / "mesh_no_horns.ply").is_file() and (out / "gt" / "mask.png").is_file()


def _channel(path: str, interpolation: str, values: np.ndarray) -> Channel:
    return Channel(0, path, np.array([0.0, 1.0, 3.0]), values, interpolation)


def test_sampler_interpolations() -> None:
    t = np.array([[0.0, 0, 0], [2.0, 0, 0], [2.0, 4.0, 0]])
    linear, step = _channel("translation", "LINEAR", t), _channel("translation", "STEP", t)
    np.testing.assert_allclose(linear.at(0.5), [1.0, 0, 0])
    np.testing.assert_allclose(linear.at(2.0), [2.0, 2.0, 0])
    np.testing.assert_allclose(step.at(0.99), [0.0, 0, 0])
    np.testing.assert_allclose(linear.at(-1.0), t[0])  # held at the ends
    np.testing.assert_allclose(linear.at(9.0), t[-1])
    # Rotation: slerp, constant angular speed along the shorter arc (the second key's sign flipped).
    q = Rotation.from_euler("z", [[0.0], [90.0], [90.0]], degrees=True).as_quat()
    q[1] *= -1.0
    half = _channel("rotation", "LINEAR", q).at(0.5)
    assert Rotation.from_quat(half).as_euler("xyz", degrees=True)[2] == pytest.approx(45.0)
    # Cubic spline with zero tangents: the smoothstep between the keys, the keys themselves at the keys.
    cubic = np.zeros((3, 3, 3))
    cubic[:, 1] = t
    spline = _channel("translation", "CUBICSPLINE", cubic)
    np.testing.assert_allclose(spline.at(1.0), t[1])
    np.testing.assert_allclose(spline.at(0.25), [2.0 * (3 * 0.25**2 - 2 * 0.25**3), 0, 0])
