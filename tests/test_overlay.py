"""The measurements drawn in 3D (goatlab.measure.overlay): on the rest mesh the segments are the
measurements; they follow the goat through a rigid motion and a pose; heights end on the ground."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from goatlab.measure.goat import measure_model_mesh
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.measure.overlay import measurement_segments
from goatlab.model import GoatModel


def test_segments_on_the_rest_mesh_are_the_measurements(model_data) -> None:
    v = model_data.v_template.astype(float)
    m = measure_model_mesh(model_data, v)
    segs = measurement_segments(model_data, v)
    assert list(segs) == list(MEASUREMENT_KEYS)
    counts = {k: len(s.segments) for k, s in segs.items()}
    assert counts == {"body_length": 2, "body_height": 1, "hip_height": 1, "chest_width": 1, "hip_width": 1,
                      "chest_girth": 12}  # fmt: skip
    for key in ("body_height", "hip_height", "chest_width", "hip_width"):
        assert abs(1000 * segs[key].length - getattr(m, key)) < 1e-6, key
    assert abs(1000 * segs["body_length"].length / 2 - m.body_length) < 1e-6
    # The ring's polygon is inscribed in the ellipse fitted through it: a little shorter.
    ring = 1000 * segs["chest_girth"].length
    assert 0.95 * m.chest_girth_ellipse < ring < m.chest_girth_ellipse
    ring_pts = segs["chest_girth"].segments
    assert np.allclose(ring_pts[:, 1], np.roll(ring_pts[:, 0], -1, axis=0))  # closed
    # Heights go straight down to the lowest vertex's level; the girth label is the ring's bottom.
    for key in ("body_height", "hip_height"):
        top, foot = segs[key].segments[0]
        assert np.allclose(foot[:2], top[:2]) and abs(foot[2] - v[:, 2].min()) < 1e-12
        assert np.allclose(segs[key].label_at, top)
    assert segs["chest_girth"].label_at[2] == ring_pts[:, 0, 2].min()
    assert np.allclose(segs["hip_width"].label_at, segs["hip_width"].segments[0].mean(axis=0))
    # Seen from the goat's right (-Y), the two-sided measures are labelled on the right side.
    right = measurement_segments(model_data, v, viewpoint=(0.0, -3.0, 0.5))
    for key in ("chest_width", "hip_width"):
        assert np.allclose(right[key].label_at, right[key].segments[0, 1])  # the _r keypoint
    assert np.allclose(right["body_length"].label_at, right["body_length"].segments[1].mean(axis=0))


def test_segments_follow_a_posed_goat_in_a_camera_frame(model_data) -> None:
    goat = GoatModel(model_data, dtype=torch.float64)
    pose = torch.zeros(1, model_data.num_joints, 3, dtype=torch.float64)
    pose[0, model_data.joint_names.tolist().index("neck_base"), 1] = 0.4  # head lowered
    with torch.no_grad():
        posed = goat(betas=torch.zeros(1, model_data.num_betas, dtype=torch.float64), pose=pose).vertices[0].numpy()
    # A camera 2 m away, pitched down 20 degrees, OpenCV axes (y down): the floor's normal is "up".
    rot = Rotation.from_euler("xyz", [-90 - 20, 0, 90], degrees=True).as_matrix().T  # model -> camera
    shift = np.array([0.1, 0.4, 2.0])
    cam = posed @ rot.T + shift
    up = rot @ [0.0, 0.0, 1.0]
    floor = posed[:, 2].min()
    offset = -float(up @ shift) - floor  # height(p) = up . p + offset is the model-frame z above the floor
    eye = np.array([0.3, -2.0, 0.8])  # in the model frame, on the goat's right
    in_cam = measurement_segments(model_data, cam, up, offset, viewpoint=rot @ eye + shift)
    in_model = measurement_segments(model_data, posed, viewpoint=eye)
    for key in MEASUREMENT_KEYS:
        assert np.allclose(in_cam[key].segments, in_model[key].segments @ rot.T + shift, atol=1e-9), key
        assert np.allclose(in_cam[key].label_at, in_model[key].label_at @ rot.T + shift, atol=1e-9), key
    for key in ("body_height", "hip_height"):
        foot = in_cam[key].segments[0, 1]
        assert abs(up @ foot + offset) < 1e-9  # on the ground
        assert np.allclose(np.cross(in_cam[key].segments[0, 0] - foot, up), 0.0, atol=1e-9)  # vertical


def test_the_live_overlay_moves_its_nodes_in_place(model_data, served) -> None:
    """A redraw of the measures moves the nodes already drawn (the same handles, new points, new
    text where the value changed); a measure no longer given, and then every one, is taken away."""
    from goatlab.ui.overlays import MeasureOverlay

    v = model_data.v_template.astype(float)
    values = measure_model_mesh(model_data, v).as_dict()
    overlay = MeasureOverlay(served.server.scene, "/m")
    overlay.draw(measurement_segments(model_data, v), values)
    first = dict(overlay.nodes)
    moved = v + np.array([0.3, 0.0, 0.0])
    overlay.draw(measurement_segments(model_data, moved), {**values, "body_length": 812.0})
    assert all(overlay.nodes[k][0] is first[k][0] and overlay.nodes[k][1] is first[k][1] for k in first)
    lines, label = overlay.nodes["hip_width"]
    assert np.allclose(lines.points, measurement_segments(model_data, moved)["hip_width"].segments, atol=1e-6)
    assert overlay.nodes["body_length"][1].text == "BL 81.2 cm"
    fewer = {k: s for k, s in measurement_segments(model_data, moved).items() if k != "chest_girth"}
    overlay.draw(fewer, values)
    assert set(overlay.nodes) == set(fewer)
    overlay.remove()
    assert overlay.nodes == {}
