"""Measurements on shapes with closed-form answers; mesh and landmark file I/O and their errors.

Shapes are in the canonical frame (metres, +Z up, +X toward the head, +Y left); measurements are mm.
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
import trimesh
from scipy.special import ellipe
from shapely.geometry import Polygon

from goatlab.io.atomic import previous_version_path
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import (
    LANDMARKS_FORMAT,
    Landmark,
    LandmarkSet,
    read_landmarks,
    read_pp,
    write_landmarks,
    write_pp,
)
from goatlab.io.meshes import UnitsWarning, load_mesh, load_points, save_mesh
from goatlab.measure import (
    Measurements,
    ellipse_perimeter,
    girth_section,
    keypoints_from_landmarks,
    measure_from_keypoints,
    measure_from_landmarks,
    tape_girth,
)
from goatlab.model.skeleton import LANDMARK_NAMES, MEASUREMENT_KEYPOINT_NAMES

X = np.array([1.0, 0.0, 0.0])


def box(extents: tuple[float, float, float], center: tuple[float, float, float]) -> trimesh.Trimesh:
    return trimesh.creation.box(extents, trimesh.transformations.translation_matrix(center))


def cylinder_along_x(
    radius: float, length: float, center_z: float, sections: int = 512, scale_yz: tuple[float, float] = (1, 1)
) -> trimesh.Trimesh:
    """A (possibly elliptic: semi-axes radius * scale_yz) cylinder along x, centred at (0, 0, center_z)."""
    mesh = trimesh.creation.cylinder(radius, length, sections=sections)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))  # axis z -> x
    mesh.apply_scale([1.0, *scale_yz])
    mesh.apply_translation([0, 0, center_z])
    return mesh


def ring_keypoints(x: float, a: float, b: float, center_z: float) -> dict[str, np.ndarray]:
    """Girth ring keypoints on the ellipse (y/a)^2 + ((z - center_z)/b)^2 = 1 at ``x``, from the top toward +Y."""
    angles = np.radians(30 * np.arange(12))
    return {f"girth_{i:02d}": np.array([x, a * np.sin(t), center_z + b * np.cos(t)]) for i, t in enumerate(angles)}


# --- a box goat stand-in: trunk x in [-0.5, 0.5], y in [-0.15, 0.15], z in [0.3, 0.7], raised rump ---
TRUNK = dict(extents=(1.0, 0.3, 0.4), center=(0.0, 0.0, 0.5))
BOX_LANDMARKS = {
    "shoulder_point_l": (0.4, 0.15, 0.55), "shoulder_point_r": (0.4, -0.15, 0.55),
    "pin_l": (-0.5, 0.1, 0.6), "pin_r": (-0.5, -0.1, 0.6),
    "hip_l": (-0.3, 0.15, 0.65), "hip_r": (-0.3, -0.15, 0.65),
    "withers": (0.3, 0.0, 0.7), "sacrum": (-0.35, 0.0, 0.74),
    "elbow_l": (0.25, 0.15, 0.35), "elbow_r": (0.25, -0.15, 0.35),
}  # fmt: skip


@pytest.fixture(scope="module")
def box_goat() -> trimesh.Trimesh:
    rump = box((0.3, 0.24, 0.09), (-0.35, 0.0, 0.695))  # top at z = 0.74, behind the girth plane
    return trimesh.util.concatenate([box(**TRUNK), rump])


def test_box_goat_from_landmarks(box_goat: trimesh.Trimesh) -> None:
    lm = {k: np.array(v) for k, v in BOX_LANDMARKS.items()}
    kp = keypoints_from_landmarks(box_goat, lm)
    assert set(kp) == set(MEASUREMENT_KEYPOINT_NAMES)
    # girth plane: 3 cm behind the elbows' midpoint, square to the x axis
    np.testing.assert_allclose([kp[f"girth_{i:02d}"][0] for i in range(12)], 0.22, atol=1e-9)
    np.testing.assert_allclose(kp["girth_00"], [0.22, 0.0, 0.7], atol=1e-9)  # straight up first
    np.testing.assert_allclose(kp["girth_03"][1:], [0.15, kp["girth_03"][2]], atol=1e-9)  # then toward +Y
    assert kp["chest_l"][1] == pytest.approx(0.15) and kp["chest_r"][1] == pytest.approx(-0.15)
    m = measure_from_keypoints(box_goat, kp, ground_z=0.0)
    bl = np.linalg.norm([0.9, 0.05, -0.05])  # shoulder point (0.4, +-0.15, 0.55) to pin (-0.5, +-0.1, 0.6)
    assert m.body_length == pytest.approx(1000 * bl, abs=1e-6)
    assert m.body_height == pytest.approx(700.0, abs=1e-6)
    assert m.hip_height == pytest.approx(740.0, abs=1e-6)
    assert m.hip_width == pytest.approx(300.0, abs=1e-6)
    assert m.chest_width == pytest.approx(300.0, abs=1e-6)
    assert m.chest_girth == pytest.approx(2 * (300 + 400), abs=1e-6)  # the rectangle's perimeter
    assert math.isfinite(m.chest_girth_ellipse)
    # the default ground is the lowest surface point (the trunk's underside here)
    assert measure_from_landmarks(box_goat, lm).body_height == pytest.approx(400.0, abs=1e-6)


def test_highest_point_search_respects_radius() -> None:
    near = box((0.02, 0.02, 0.03), (0.32, 0.01, 0.715))  # top 0.73, 2.2 cm from the withers landmark
    far = box((0.02, 0.02, 0.1), (0.3, 0.08, 0.75))  # top 0.80, 7 cm away: outside the 5 cm radius
    mesh = trimesh.util.concatenate([box(**TRUNK), near, far])
    lm = {k: np.array(v) for k, v in BOX_LANDMARKS.items()} | {"sacrum": np.array([-0.35, 0.0, 0.7])}
    kp = keypoints_from_landmarks(mesh, lm)
    assert kp["withers_top"][2] == pytest.approx(0.73)
    assert np.abs(kp["withers_top"][:2] - [0.32, 0.01]).max() <= 0.01 + 1e-9  # on the near bump's top
    assert kp["sacrum_top"][2] == pytest.approx(0.7)
    assert keypoints_from_landmarks(mesh, lm, top_radius=0.1)["withers_top"][2] == pytest.approx(0.8)


def test_cylinder_girth_is_circumference() -> None:
    r, z0 = 0.2, 0.5
    mesh = cylinder_along_x(r, 1.2, z0)
    kp = {name: np.zeros(3) for name in MEASUREMENT_KEYPOINT_NAMES} | ring_keypoints(0.1, r, r, z0)
    m = measure_from_keypoints(mesh, kp)
    assert m.chest_girth == pytest.approx(2000 * np.pi * r, rel=5e-3)
    assert m.chest_girth_ellipse == pytest.approx(2000 * np.pi * r, rel=1e-6)
    # the same from landmarks: ring points found on the tessellated surface
    lm = {"shoulder_point_l": [0.5, 0.1, 0.6], "shoulder_point_r": [0.5, -0.1, 0.6], "pin_l": [-0.5, 0.1, 0.6],
          "pin_r": [-0.5, -0.1, 0.6], "hip_l": [-0.4, 0.15, 0.6], "hip_r": [-0.4, -0.15, 0.6],
          "withers": [0.3, 0, 0.7], "sacrum": [-0.3, 0, 0.7],
          "elbow_l": [0.2, 0.1, 0.35], "elbow_r": [0.2, -0.1, 0.35]}  # fmt: skip
    m2 = measure_from_landmarks(mesh, lm)
    assert m2.chest_girth == pytest.approx(2000 * np.pi * r, rel=5e-3)
    assert m2.chest_girth_ellipse == pytest.approx(2000 * np.pi * r, rel=5e-3)
    assert m2.chest_width == pytest.approx(2000 * r, rel=1e-3)
    assert m2.body_height == pytest.approx(2000 * r, rel=1e-3)  # top of the cylinder above its bottom


def test_elliptic_cylinder_matches_ramanujan() -> None:
    a, b, z0 = 0.15, 0.2, 0.5  # semi-axes along y and z
    mesh = cylinder_along_x(1.0, 1.2, z0, scale_yz=(a, b))
    expected = 1000 * ellipse_perimeter(a, b)
    kp = {name: np.zeros(3) for name in MEASUREMENT_KEYPOINT_NAMES} | ring_keypoints(-0.2, a, b, z0)
    m = measure_from_keypoints(mesh, kp)
    assert m.chest_girth == pytest.approx(expected, rel=1e-3)
    assert m.chest_girth_ellipse == pytest.approx(expected, rel=1e-6)


def test_ellipse_perimeter_closed_forms() -> None:
    assert ellipse_perimeter(0.3, 0.3) == pytest.approx(2 * np.pi * 0.3, rel=1e-12)
    a, b = 0.2, 0.1
    assert ellipse_perimeter(a, b) == pytest.approx(4 * a * ellipe(1 - (b / a) ** 2), rel=1e-8)


def star_prism(outer: float, inner: float, points: int, center_z: float) -> trimesh.Trimesh:
    """A prism along x, x in [-0.5, 0.5], whose cross-section is a star centred at (y, z) = (0, center_z)."""
    t = np.pi * np.arange(2 * points) / points
    radii = np.where(np.arange(2 * points) % 2 == 0, outer, inner)
    star = Polygon(np.stack([radii * np.cos(t), radii * np.sin(t)], axis=1))
    mesh = trimesh.creation.extrude_polygon(star, 1.0)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))  # extrusion z -> x
    mesh.apply_translation([-0.5, 0.0, center_z])
    return mesh


def test_concave_section_uses_convex_hull() -> None:
    outer, inner, n = 0.2, 0.08, 5
    mesh = star_prism(outer, inner, n, 0.5)
    origin = np.array([0.0, 0.0, 0.5])
    hull = 2 * n * outer * np.sin(np.pi / n)  # the pentagon through the star's tips
    outline = 2 * n * np.sqrt(outer**2 + inner**2 - 2 * outer * inner * np.cos(np.pi / n))  # into the hollows
    loop = girth_section(mesh, origin, X)
    raw = float(np.linalg.norm(np.diff(np.vstack([loop, loop[:1]]), axis=0), axis=1).sum())
    assert raw == pytest.approx(outline, rel=1e-9)
    assert tape_girth(mesh, origin, X) == pytest.approx(hull, rel=1e-9)
    assert outline > 1.2 * hull


def test_section_picks_chest_loop_not_leg() -> None:
    r = 0.15
    body = cylinder_along_x(r, 1.0, 0.6)  # z in [0.45, 0.75]
    leg = trimesh.creation.cylinder(0.04, 0.4, sections=32)
    leg.apply_translation([0.0, 0.05, 0.2])  # z in [0, 0.4], cut by the girth plane x = 0
    mesh = trimesh.util.concatenate([body, leg])
    origin = np.array([0.0, 0.0, 0.6])
    assert len(mesh.section(plane_origin=origin, plane_normal=X).discrete) == 2
    loop = girth_section(mesh, origin, X)
    assert loop[:, 2].min() > 0.44
    assert tape_girth(mesh, origin, X) == pytest.approx(2 * np.pi * r, rel=5e-3)
    kp = {name: np.zeros(3) for name in MEASUREMENT_KEYPOINT_NAMES} | ring_keypoints(0.0, r, r, 0.6)
    kp["withers_top"] = np.array([0.3, 0.0, 0.75])
    m = measure_from_keypoints(mesh, kp)
    assert m.chest_girth == pytest.approx(2000 * np.pi * r, rel=5e-3)
    assert m.body_height == pytest.approx(750.0)  # ground: the leg's bottom


def test_open_section_is_refused() -> None:
    mesh = cylinder_along_x(0.2, 1.0, 0.5, sections=64)
    hole = (np.abs(mesh.triangles_center[:, 0]) < 0.2) & (mesh.triangles_center[:, 1] > 0.1)  # side strips
    holed = trimesh.Trimesh(mesh.vertices, mesh.faces[~hole], process=False)
    with pytest.raises(GoatlabInputError, match="no closed loop"):
        tape_girth(holed, np.array([0.0, 0.0, 0.5]), X)


def test_measurement_errors(box_goat: trimesh.Trimesh) -> None:
    lm = {k: np.array(v) for k, v in BOX_LANDMARKS.items() if k != "elbow_r"} | {"sacrum": np.full(3, np.nan)}
    with pytest.raises(GoatlabInputError, match="sacrum, elbow_r"):
        keypoints_from_landmarks(box_goat, lm)
    with pytest.raises(GoatlabInputError, match="misses the mesh"):
        tape_girth(box_goat, np.array([5.0, 0.0, 0.5]), X)
    with pytest.raises(GoatlabInputError, match="encloses the body-axis point"):
        tape_girth(box_goat, np.array([0.0, 0.0, 0.5]), X, inside=np.array([0.0, 0.5, 0.5]))
    with pytest.raises(GoatlabInputError, match="girth_11"):
        measure_from_keypoints(box_goat, {n: np.zeros(3) for n in MEASUREMENT_KEYPOINT_NAMES if n != "girth_11"})


def test_measurements_json_round_trip() -> None:
    m = Measurements(779.0, 715.0, 740.0, 214.0, 231.0, 945.0, 950.5)
    d = m.to_json_dict()
    assert d["format"] == "goatlab.measurements/1" and d["units"] == "mm" and d["chest_girth"] == 945.0
    assert Measurements.from_json_dict(json.loads(json.dumps(d))) == m
    with pytest.raises(GoatlabInputError, match="format tag"):
        Measurements.from_json_dict({**d, "format": "other/1"})


# --- meshes ---


def test_units_detection_and_warning(tmp_path) -> None:
    mesh = box((1.0, 0.3, 0.4), (0.0, 0.0, 0.5))
    mm_path, m_path = tmp_path / "goat_mm.ply", tmp_path / "goat_m.obj"
    save_mesh(mm_path, mesh.vertices * 1000, mesh.faces)
    save_mesh(m_path, mesh.vertices, mesh.faces)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loaded = load_mesh(mm_path)
        np.testing.assert_allclose(loaded.vertices, mesh.vertices, atol=1e-12)  # same order, metres
        np.testing.assert_array_equal(loaded.faces, mesh.faces)
        np.testing.assert_allclose(load_mesh(m_path).vertices, mesh.vertices, atol=1e-12)
        np.testing.assert_allclose(load_mesh(mm_path, units="mm").vertices, mesh.vertices, atol=1e-12)
    with pytest.warns(UnitsWarning, match="looks like 'mm'"):
        assert load_mesh(mm_path, units="m").extents[0] == pytest.approx(1000.0)  # explicit unit obeyed
    with pytest.warns(UnitsWarning, match="looks like 'm'"):
        assert load_mesh(m_path, units="mm").extents[0] == pytest.approx(1e-3)


def test_mesh_formats_and_points(tmp_path) -> None:
    mesh = box((1.0, 0.3, 0.4), (0.0, 0.0, 0.5))
    mesh.export(tmp_path / "goat.glb")
    assert len(load_mesh(tmp_path / "goat.glb").faces) == 12
    points = np.random.default_rng(0).uniform(-500, 500, (100, 3))
    trimesh.PointCloud(points).export(tmp_path / "cloud.ply")
    np.testing.assert_allclose(load_points(tmp_path / "cloud.ply"), points / 1000, atol=1e-9)
    np.testing.assert_allclose(load_points(tmp_path / "goat.glb"), mesh.vertices, atol=1e-6)
    save_mesh(tmp_path / "goat.ply", mesh.vertices, mesh.faces)
    save_mesh(tmp_path / "goat.ply", mesh.vertices + 1, mesh.faces)
    assert previous_version_path(tmp_path / "goat.ply").exists()


def test_mesh_errors(tmp_path) -> None:
    with pytest.raises(GoatlabInputError, match="not found"):
        load_mesh(tmp_path / "absent.ply")
    (tmp_path / "empty.obj").write_text("")
    with pytest.raises(GoatlabInputError, match="empty.obj: the file holds no vertices"):
        load_mesh(tmp_path / "empty.obj")
    trimesh.PointCloud(np.random.default_rng(0).random((10, 3))).export(tmp_path / "cloud.ply")
    with pytest.raises(GoatlabInputError, match="no faces"):
        load_mesh(tmp_path / "cloud.ply")
    (tmp_path / "nan.obj").write_text("v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(GoatlabInputError, match="NaN"):
        load_mesh(tmp_path / "nan.obj")
    (tmp_path / "garbage.ply").write_bytes(b"\x00\x01garbage")
    with pytest.raises(GoatlabInputError, match="garbage.ply: not a readable"):
        load_mesh(tmp_path / "garbage.ply")
    with pytest.raises(GoatlabInputError, match="unsupported"):
        (tmp_path / "goat.xyz").write_text("0 0 0\n")
        load_mesh(tmp_path / "goat.xyz")
    with pytest.raises(GoatlabInputError, match="unknown units 'cm'"):
        load_mesh(tmp_path / "empty.obj", units="cm")
    try:
        import open3d  # noqa: F401
    except ImportError:
        (tmp_path / "cloud.pcd").write_text("VERSION .7\n")
        with pytest.raises(GoatlabInputError, match="open3d"):
            load_points(tmp_path / "cloud.pcd")


# --- landmarks ---


def sample_landmarks() -> LandmarkSet:
    rng = np.random.default_rng(1)
    statuses = ["placed", "unsure", "occluded"]
    landmarks = []
    for i, name in enumerate(LANDMARK_NAMES):
        status = statuses[i % 3]
        landmarks.append(Landmark(name, status, None if status == "occluded" else rng.normal(size=3) / 3))
    return LandmarkSet(landmarks, "m", "scan.ply")


def test_landmark_json_round_trip_keeps_previous(tmp_path) -> None:
    path = tmp_path / "goat.landmarks.json"
    first = sample_landmarks()
    write_landmarks(path, first)
    assert read_landmarks(path) == first
    second = LandmarkSet([Landmark("nose", "placed", np.array([1.0, 2.0, 3.0]))], "m", "scan.ply")
    write_landmarks(path, second)
    assert read_landmarks(path) == second
    assert read_landmarks(previous_version_path(path)) == first
    assert json.loads(path.read_text())["format"] == LANDMARKS_FORMAT
    # a millimetre file reads in metres
    write_landmarks(tmp_path / "mm.landmarks.json", first.in_units("mm"))
    back = read_landmarks(tmp_path / "mm.landmarks.json")
    assert back.units == "m"
    np.testing.assert_allclose(back.positions(), first.positions(), atol=1e-15)


def test_landmark_helpers() -> None:
    lms = sample_landmarks()
    pos, w = lms.positions(["nose", "eye_l", "eye_r", "teat_l"]), lms.weights(["nose", "eye_l", "eye_r"])
    assert np.isfinite(pos[:2]).all() and np.isnan(pos[2]).all()
    np.testing.assert_array_equal(w, [1.0, 0.5, 0.0])
    assert set(lms.placed_positions()) == {lm.name for lm in lms if lm.status != "occluded"}


def test_pp_round_trip_lossless(tmp_path) -> None:
    path = tmp_path / "goat.pp"
    first = sample_landmarks()
    write_pp(path, first)
    text = path.read_text()
    assert text.startswith("<!DOCTYPE PickedPoints>\n<PickedPoints>") and 'active="0"' in text
    assert read_pp(path) == first
    write_pp(path, first.in_units("mm"))
    assert read_pp(previous_version_path(path)) == first
    np.testing.assert_allclose(read_pp(path, units="mm").positions(), first.positions(), atol=1e-15)


def test_pp_as_meshlab_writes_it(tmp_path) -> None:
    path = tmp_path / "meshlab.pp"
    path.write_text(
        "<!DOCTYPE PickedPoints>\n<PickedPoints>\n <DocumentData>\n"
        '  <DateTime time="10:00:00" date="2024-05-01"/>\n  <User name="anna"/>\n'
        '  <DataFileName name="goat_07.ply"/>\n  <templateName name=""/>\n </DocumentData>\n'
        ' <point x="12.5" y="-3" z="700.25" active="1" name="withers"/>\n'
        ' <point x="0" y="0" z="0" active="0" name="nose"/>\n</PickedPoints>\n'
    )
    lms = read_pp(path, units="mm")
    assert lms.scan == "goat_07.ply" and lms.names == ("withers", "nose")
    np.testing.assert_allclose(lms["withers"].position, [0.0125, -0.003, 0.70025])
    assert lms["nose"].status == "occluded" and lms["nose"].position is None


def write_json(path, **overrides) -> None:
    data = {"format": LANDMARKS_FORMAT, "units": "m", "scan": "s.ply",
            "landmarks": [{"name": "nose", "status": "placed", "position": [0.1, 0.2, 0.3]}]} | overrides  # fmt: skip
    path.write_text(json.dumps(data))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"format": "something/1"}, "not a goatlab.landmarks/1 file"),
        ({"format": "goatlab.landmarks/2"}, "a version this goatlab does not read"),
        ({"landmarks": [{"name": "snout", "status": "placed", "position": [0, 0, 0]}]}, "unknown landmark names"),
        ({"landmarks": [{"name": "nose", "status": "lost", "position": [0, 0, 0]}]}, "unknown status 'lost'"),
        ({"landmarks": [{"name": "nose", "status": "placed", "position": [0, float("nan"), 0]}]}, "NaN"),
        ({"landmarks": [{"name": "nose", "status": "placed", "position": None}]}, "has no position"),
        ({"landmarks": [{"name": "nose", "status": "occluded", "position": [0, 0, 0]}]}, "occluded but has a position"),
        ({"landmarks": [{"name": "nose", "status": "placed", "position": [0, 0, 0]}] * 2}, "duplicate landmark"),
        ({"units": "cm"}, "unknown landmark units 'cm'"),
    ],
)
def test_landmark_file_errors(tmp_path, overrides, message) -> None:
    path = tmp_path / "bad.landmarks.json"
    write_json(path, **overrides)
    with pytest.raises(GoatlabInputError, match=message) as info:
        read_landmarks(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_landmark_extra_names_and_missing_file(tmp_path) -> None:
    path = tmp_path / "extra.landmarks.json"
    write_json(path, landmarks=[{"name": "snout", "status": "placed", "position": [0, 0, 0]}])
    assert read_landmarks(path, allow_extra=True).names == ("snout",)
    with pytest.raises(GoatlabInputError, match="not found"):
        read_landmarks(tmp_path / "absent.landmarks.json")
    (tmp_path / "bad.pp").write_text("<NotPicked/>")
    with pytest.raises(GoatlabInputError, match="not a MeshLab PickPoints file"):
        read_pp(tmp_path / "bad.pp")
