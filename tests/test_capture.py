"""Capture: cameras and rig files, the corridor, ray casting, frame folders, and the sensor model
validated against the real Azure Kinect figures of shared/spec/sensor_stats.md with the same methods
(goatlab.capture.depth_stats)."""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from goatlab.capture import (
    Camera, Intrinsics, RGBDFrame, azure_nfov_unbinned, edge_crossings, invalid_fraction_by_bin, patch_noise,
    quantisation, read_cameras, read_frame, write_cameras, write_frame,
)  # fmt: skip
from goatlab.capture.sim import (
    FENCE_ID, GOAT_CENTRE, GOAT_ID, WALL_ID, CorridorLayout, Raycaster, Scene, SensorParams, corridor_cameras,
    corridor_scene, fov_mask, goat_mask, render_view, simulate_depth,
)  # fmt: skip
from goatlab.capture.sim.validation import (
    AZURE_EDGES,
    AZURE_NOISE,
    FOV_FRACTION,
    box_and_wall_scene,
    plane_camera,
    plane_noise,
    plane_scene,
)  # fmt: skip
from goatlab.io.errors import GoatlabInputError
from goatlab.model import GoatModel

AZURE = azure_nfov_unbinned()


@pytest.fixture(scope="module")
def plane_raycaster() -> Raycaster:
    return Raycaster(plane_scene())


@pytest.fixture(scope="module")
def goat_mesh() -> trimesh.Trimesh:
    gm = GoatModel.load()
    return trimesh.Trimesh(gm().vertices[0].detach().numpy().astype(np.float64), gm.faces.numpy(), process=False)


@pytest.fixture(scope="module")
def corridor(goat_mesh):
    """(cameras, corridor views, goat-only views)."""
    cameras = corridor_cameras()
    full = Raycaster(corridor_scene(goat_mesh))
    alone = Raycaster(Scene([corridor_scene(goat_mesh).objects[0]]))
    return cameras, [full.render(c) for c in cameras], [alone.render(c) for c in cameras]


# --- cameras -------------------------------------------------------------------------------------


def test_intrinsics_json_round_trip_and_errors() -> None:
    assert Intrinsics.from_json(json.loads(json.dumps(AZURE.to_json()))) == AZURE
    assert AZURE.to_json()["format"] == "goatlab.intrinsics/1"
    good = AZURE.to_json()
    for bad, words in [
        ({**good, "format": "goatlab.intrinsics/9"}, "format"),
        ({k: v for k, v in good.items() if k != "fx"}, "lack fx"),
        ({**good, "fy": float("nan")}, "fy"),
        ({**good, "fx": -1.0}, "positive"),
        ({**good, "width": 640.5}, "width"),
        ([1, 2], "not an object"),
    ]:
        with pytest.raises(GoatlabInputError, match=words):
            Intrinsics.from_json(bad, source="x.json")


def test_rays_project_and_unproject_agree() -> None:
    rays = AZURE.pixel_rays()
    assert rays.shape == (576, 640, 3) and np.all(rays[..., 2] == 1.0)
    depth = np.random.default_rng(0).uniform(0.5, 3.0, AZURE.shape)
    depth[0, 0] = 0.0
    pts = AZURE.unproject(depth)
    assert np.isnan(pts[0, 0]).all()
    uv = AZURE.project(pts.reshape(-1, 3)[1:])
    v, u = np.divmod(np.arange(1, depth.size), AZURE.width)
    np.testing.assert_allclose(uv, np.stack([u, v], axis=1), atol=1e-9)


def test_look_at_points_the_axis_at_the_target_with_up_up() -> None:
    cam = Camera.look_at("c", [2.0, 1.0, 1.0], [0.0, 0.0, 0.5])
    np.testing.assert_allclose(cam.project([[0.0, 0.0, 0.5]])[0], [AZURE.cx, AZURE.cy], atol=1e-9)
    assert cam.project([[0.0, 0.0, 0.8]])[0, 1] < AZURE.cy  # higher in the world = higher in the image
    np.testing.assert_allclose(cam.world_to_camera @ cam.camera_to_world, np.eye(4), atol=1e-12)
    with pytest.raises(GoatlabInputError, match="parallel"):
        Camera.look_at("down", [0, 0, 2], [0, 0, 0])


def test_cameras_json_round_trip_is_exact_and_bad_files_are_refused(tmp_path) -> None:
    cams = corridor_cameras(rng=np.random.default_rng(3))
    path = write_cameras(tmp_path / "cameras.json", cams)
    back = read_cameras(path)
    assert [c.name for c in back] == [c.name for c in cams]
    for a, b in zip(cams, back):
        assert a.intrinsics == b.intrinsics and np.array_equal(a.camera_to_world, b.camera_to_world)
    doc = json.loads(path.read_text())
    assert doc["format"] == "goatlab.cameras/1"
    for mutate, words in [
        (lambda d: d.update(format="other"), "format"),
        (lambda d: d["cameras"][1].update(camera_to_world=np.diag([2.0, 1, 1, 1]).tolist()), "rotation"),
        (lambda d: d["cameras"][1].update(name=d["cameras"][0]["name"]), "duplicate"),
        (lambda d: d["cameras"][2]["intrinsics"].update(cx=None), "cx"),
    ]:
        bad = json.loads(path.read_text())
        mutate(bad)
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        with pytest.raises(GoatlabInputError, match=words):
            read_cameras(tmp_path / "bad.json")
    with pytest.raises(GoatlabInputError, match="not found"):
        read_cameras(tmp_path / "missing.json")


# --- corridor and ray casting ---------------------------------------------------------------------


def test_corridor_cameras_stand_where_a_rig_would_and_all_see_the_goat(corridor) -> None:
    cameras, views, _ = corridor
    layout = CorridorLayout()
    assert len(cameras) == 8
    top = cameras[0]
    assert 2.2 <= top.center[2] <= 2.5 and abs(top.center[0]) < 0.2 and abs(top.center[1]) < 0.2
    np.testing.assert_allclose(top.camera_to_world[:3, 2], [0, 0, -1], atol=1e-9)  # straight down
    for cam in cameras[1:]:
        assert 0.5 <= cam.center[2] <= 1.5, cam.name
        outside = abs(cam.center[1]) > layout.fence_y + 0.05 or cam.center[2] > layout.post_height
        assert outside, cam.name
    sides = {np.sign(c.center[1]) for c in cameras[1:]}
    ends = {np.sign(c.center[0]) for c in cameras[1:] if abs(c.center[0]) > 1.0}
    assert sides >= {-1.0, 1.0} and ends == {-1.0, 1.0}
    fov = fov_mask(*AZURE.shape)
    for cam, view in zip(cameras, views):
        assert 1.0 <= np.linalg.norm(cam.center - GOAT_CENTRE) <= 2.5, cam.name
        assert (goat_mask(view) & fov).sum() > 5000, cam.name
    jittered = corridor_cameras(rng=np.random.default_rng(1))
    again = corridor_cameras(rng=np.random.default_rng(1))
    assert all(np.array_equal(a.camera_to_world, b.camera_to_world) for a, b in zip(jittered, again))
    assert not np.array_equal(jittered[1].camera_to_world, cameras[1].camera_to_world)


def test_fences_hide_part_of_the_goat_in_some_views(corridor) -> None:
    _, views, alone = corridor
    hidden = [((a.object_id == GOAT_ID) & (v.object_id == FENCE_ID)).sum() / (a.object_id == GOAT_ID).sum()
              for v, a in zip(views, alone)]  # fmt: skip
    assert max(hidden) > 0.05, hidden
    assert sum(h > 0.01 for h in hidden) >= 3, hidden


def test_render_gives_exact_optical_axis_depth_and_incidence(plane_raycaster) -> None:
    view = plane_raycaster.render(plane_camera(1.3, 0.0))
    np.testing.assert_allclose(view.depth, 1.3, atol=1e-9)  # z, not ray length
    rays = AZURE.pixel_rays()
    np.testing.assert_allclose(view.cos_incidence, 1.0 / np.linalg.norm(rays, axis=-1), atol=1e-9)
    np.testing.assert_allclose(view.normals, np.broadcast_to([0, 0, 1.0], view.normals.shape), atol=1e-12)
    assert view.color.dtype == np.uint8 and view.color.shape == (576, 640, 3)
    tilted = plane_raycaster.render(plane_camera(1.5, 50.0))
    pts = tilted.camera.to_camera(np.zeros((1, 3)))
    assert tilted.depth[int(round(AZURE.cy)), int(round(AZURE.cx))] == pytest.approx(pts[0, 2], abs=2e-3)
    hit = tilted.hit
    world = (AZURE.unproject(np.where(hit, tilted.depth, 0)).reshape(-1, 3) @ tilted.camera.camera_to_world[:3, :3].T
             + tilted.camera.center)  # fmt: skip
    np.testing.assert_allclose(world[hit.ravel(), 2], 0.0, atol=1e-9)


def test_corridor_render_is_fast_enough(goat_mesh, corridor) -> None:
    cameras, _, _ = corridor
    raycaster = Raycaster(corridor_scene(goat_mesh))
    raycaster.render(cameras[0])
    start = time.perf_counter()
    for cam in cameras[1:4]:
        raycaster.render(cam)
    per_view = (time.perf_counter() - start) / 3
    assert per_view < 2.0, per_view  # about 0.3 s on 2 idle cores; generous for a loaded machine


# --- the sensor model against the real figures -----------------------------------------------------


@pytest.mark.parametrize("distance, incidence, real_mm", AZURE_NOISE)
def test_plane_noise_matches_the_real_sensor(plane_raycaster, distance, incidence, real_mm) -> None:
    noise = plane_noise(plane_raycaster, distance, incidence, np.random.default_rng(0))
    assert noise.patches > 50
    assert noise.std_mm == pytest.approx(real_mm, rel=0.3)
    if distance >= 1.1:  # nearer, the 1 mm quantisation (white) dominates the residuals
        assert 0.25 <= noise.lag1 <= 0.5, noise.lag1


def test_frontal_noise_grows_with_range_and_is_quantised_to_1mm(plane_raycaster) -> None:
    stds = []
    for distance in (0.7, 1.1, 1.3, 2.1):
        depth = simulate_depth(plane_raycaster.render(plane_camera(distance, 0.0)), np.random.default_rng(1))
        stds.append(patch_noise(depth, AZURE).std_mm)
        step, occupancy = quantisation(depth)
        assert step == 1.0 and occupancy > 0.95
    assert all(a < b for a, b in zip(stds, stds[1:])), stds


def test_fov_hexagon(plane_raycaster) -> None:
    fov = fov_mask(*AZURE.shape)
    assert fov.mean() == pytest.approx(FOV_FRACTION, abs=0.01)
    assert fov[348, 332] and not fov[0, 0] and not fov[575, 639] and fov[300, 0]
    depth = simulate_depth(plane_raycaster.render(plane_camera(1.0, 0.0)), np.random.default_rng(2))
    assert not depth[~fov].any()
    assert (depth[fov] > 0).mean() > 0.97  # a bright frontal wall: only the 1% floor of random dropout


def test_dropout_grows_at_grazing_incidence(plane_raycaster) -> None:
    view = plane_raycaster.render(Camera.look_at("low", [0, -1.6, 0.6], [0, 0, 0]))  # a floor seen from 0.6 m
    depth = simulate_depth(view, np.random.default_rng(3))
    angle = np.degrees(np.arccos(np.clip(view.cos_incidence, 0, 1)))
    region = fov_mask(*AZURE.shape) & view.hit & (view.depth < 3.0)
    invalid = invalid_fraction_by_bin(depth, angle, np.array([30, 50, 60, 66, 70, 74, 78]), region)
    assert np.all(np.diff(invalid) >= -0.005), invalid
    assert invalid[0] < 0.03 and invalid[-1] > 0.5, invalid


def test_depth_edges_get_an_invalid_band_and_flying_pixels() -> None:
    scene, camera = box_and_wall_scene()
    stats = edge_crossings(simulate_depth(render_view(scene, camera), np.random.default_rng(4)))
    real = AZURE_EDGES
    assert stats.crossings > 1000
    assert stats.flying_fraction == pytest.approx(real["flying_fraction"], abs=0.04)
    assert np.mean(stats.flying[stats.flying > 0]) == pytest.approx(real["flying_px"], abs=0.2)
    assert np.mean(stats.flying_offsets == 1) == pytest.approx(real["flying_at_1px"], abs=0.1)
    assert stats.band_invalid_fraction == pytest.approx(real["band_invalid"], abs=0.06)
    assert stats.band_flying_fraction == pytest.approx(real["band_flying"], abs=0.015)
    assert np.mean(stats.gaps == 0) == pytest.approx(real["gap_0px"], abs=0.08)
    assert np.median(stats.gaps) == real["gap_median_px"]
    assert np.percentile(stats.gaps, 90) == pytest.approx(real["gap_p90_px"], abs=2)


def test_coat_holes_are_small_and_as_frequent_as_asked(plane_raycaster) -> None:
    params = dataclasses.replace(SensorParams(), hole_object_ids=(WALL_ID,), invalid_floor=0.0)
    view = plane_raycaster.render(plane_camera(1.0, 0.0))
    depth = simulate_depth(view, np.random.default_rng(5), params)
    inside = ndimage.binary_erosion(fov_mask(*AZURE.shape), iterations=3)
    labels, n = ndimage.label((depth == 0) & inside)
    sizes = np.bincount(labels.ravel())[1:]
    expected = params.hole_density * inside.sum()
    assert 0.7 * expected <= n <= 1.2 * expected  # touching holes merge
    assert sizes.max() <= 40 and np.mean(sizes == 1) > 0.45


def test_simulation_is_deterministic_given_the_rng(corridor) -> None:
    view = corridor[1][1]
    a = simulate_depth(view, np.random.default_rng(7))
    b = simulate_depth(view, np.random.default_rng(7))
    c = simulate_depth(view, np.random.default_rng(8))
    assert a.dtype == np.uint16 and np.array_equal(a, b) and not np.array_equal(a, c)


def test_goat_mask_matches_the_goat_readings(corridor) -> None:
    cameras, views, _ = corridor
    rng = np.random.default_rng(9)
    for cam, view in zip(cameras, views):
        depth = simulate_depth(view, rng)
        mask = goat_mask(view)
        # Readings on the goat: valid pixels within 3 cm of the clean goat surface.
        on_goat = (depth > 0) & (view.object_id == GOAT_ID) & (np.abs(depth * 1e-3 - view.depth) < 0.03)
        iou = (mask & on_goat).sum() / (mask | on_goat).sum()
        assert iou > 0.75, (cam.name, iou)


# --- frame folders --------------------------------------------------------------------------------


def test_frame_folder_round_trip_is_exact(corridor, tmp_path) -> None:
    cameras, views, _ = corridor
    view = views[3]
    depth = simulate_depth(view, np.random.default_rng(0))
    frame = RGBDFrame(depth, view.color, cameras[3].intrinsics, goat_mask(view))
    folder = write_frame(tmp_path / "frame", frame.depth, frame.color, frame.intrinsics, frame.mask)
    assert sorted(p.name for p in folder.iterdir()) == ["color.png", "depth.png", "intrinsics.json", "mask.png"]
    back = read_frame(folder)
    assert np.array_equal(back.depth, frame.depth) and back.depth.dtype == np.uint16
    assert np.array_equal(back.color, frame.color) and np.array_equal(back.mask, frame.mask)
    assert back.intrinsics == frame.intrinsics
    assert np.isnan(back.depth_m[frame.depth == 0]).all()


def test_bad_frame_folders_are_refused(tmp_path) -> None:
    import cv2

    small = Intrinsics(8, 6, 5.0, 5.0, 4.0, 3.0)
    folder = write_frame(tmp_path / "f", np.full((6, 8), 1000, np.uint16), np.zeros((6, 8, 3), np.uint8), small)
    assert read_frame(folder).mask is None

    def broken(name: str, content) -> None:
        (tmp_path / "b").mkdir(exist_ok=True)
        for f in folder.iterdir():
            (tmp_path / "b" / f.name).write_bytes(f.read_bytes())
        target = tmp_path / "b" / name
        if content is None:
            target.unlink()
        elif isinstance(content, str):
            target.write_text(content)
        else:
            cv2.imwrite(str(target), content)

    cases = [
        ("depth.png", None, "depth.png: file not found"),
        ("depth.png", np.zeros((6, 8), np.uint8), "16-bit"),
        ("color.png", np.zeros((6, 8), np.uint8), "8-bit RGB"),
        ("color.png", np.zeros((6, 9, 3), np.uint8), "color.png: is for a 9x6 image"),
        ("mask.png", np.zeros((5, 8), np.uint8), "mask.png: is for a 8x5 image"),
        ("intrinsics.json", json.dumps({**small.to_json(), "fx": float("nan")}), "fx"),
        ("intrinsics.json", json.dumps({**small.to_json(), "width": 9}), "intrinsics.json: is for a 9x6 image"),
        ("intrinsics.json", "{not json", "not valid JSON"),
    ]
    for name, content, words in cases:
        broken(name, content)
        with pytest.raises(GoatlabInputError, match=words):
            read_frame(tmp_path / "b")
        for f in (tmp_path / "b").iterdir():
            f.unlink()
    with pytest.raises(GoatlabInputError, match="float"):
        RGBDFrame(np.full((6, 8), np.nan), np.zeros((6, 8, 3), np.uint8), small)
    with pytest.raises(GoatlabInputError, match="not found"):
        read_frame(tmp_path / "nowhere")
