"""Metrics on closed-form cases, and depth fusion of ray-cast views of known objects."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from goatlab.capture import Camera, Intrinsics
from goatlab.capture.fusion import depth_to_points, fuse_depth_views, fuse_to_points
from goatlab.capture.sim import Raycaster, Scene, SceneObject
from goatlab.eval import metrics
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.measurements import MEASUREMENT_KEYS

CENTRE = np.array([0.0, 0.0, 0.5])
RADIUS = 0.25
# A small depth camera (half the Azure Kinect's NFOV resolution and focal length): fast to ray-cast.
INTRINSICS = Intrinsics(width=320, height=288, fx=252.0, fy=252.0, cx=159.5, cy=143.5)
SPHERE_ID, POST_ID = 1, 2  # object ids of the sphere and the fence post in renders
GREY = (0.5, 0.5, 0.5)


def _sphere_points(n: int, radius: float, seed: int = 0) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return radius * d / np.linalg.norm(d, axis=1, keepdims=True)


def _ring_cameras(n: int = 8, distance: float = 1.5) -> list[Camera]:
    """``n - 1`` cameras around the centre at alternating heights, and one looking down."""
    cameras = []
    for i in range(n - 1):
        a, el = 2 * np.pi * i / (n - 1), (0.6 if i % 2 else -0.4)
        eye = CENTRE + distance * np.array([np.cos(a) * np.cos(el), np.sin(a) * np.cos(el), np.sin(el)])
        cameras.append(Camera.look_at(f"ring{i}", eye, CENTRE, intrinsics=INTRINSICS))
    above = CENTRE + [0.0, 0.0, distance]
    cameras.append(Camera.look_at("top", above, CENTRE, up=(1.0, 0.0, 0.0), intrinsics=INTRINSICS))
    return cameras


def _view(raycaster: Raycaster, camera: Camera) -> tuple[tuple, np.ndarray]:
    """A fusion view ``(depth mm uint16, None, intrinsics, camera_to_world)`` and the object id per pixel."""
    render = raycaster.render(camera)
    depth = np.round(1000.0 * np.where(render.hit, render.depth, 0.0)).astype(np.uint16)
    return (depth, None, camera.intrinsics, camera.camera_to_world), render.object_id


@pytest.fixture(scope="module")
def sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=5, radius=RADIUS).apply_translation(CENTRE)


@pytest.fixture(scope="module")
def post() -> trimesh.Trimesh:
    """A fence post beside the sphere, in view of most cameras."""
    return trimesh.creation.box((0.1, 0.1, 1.0)).apply_translation(CENTRE + [0.0, 0.5, 0.0])


@pytest.fixture(scope="module")
def scene_views(sphere, post) -> tuple[list, list]:
    """Views of sphere + post, and the sphere's masks."""
    objects = [SceneObject("sphere", sphere, SPHERE_ID, GREY), SceneObject("post", post, POST_ID, GREY)]
    raycaster = Raycaster(Scene(objects))
    views, masks = [], []
    for camera in _ring_cameras():
        view, object_id = _view(raycaster, camera)
        views.append(view)
        masks.append(object_id == SPHERE_ID)
    return views, masks


# --- metrics -------------------------------------------------------------------------------------


def test_scan_to_mesh_is_the_radial_gap(sphere):
    points = CENTRE + _sphere_points(5000, RADIUS - 0.01)
    assert metrics.scan_to_mesh(points, sphere) == pytest.approx(10.0, abs=0.1)  # faceting: < 0.1 mm
    outer = trimesh.creation.icosphere(subdivisions=5, radius=RADIUS + 0.02).apply_translation(CENTRE)
    assert metrics.scan_to_mesh(sphere, outer) == pytest.approx(20.0, abs=0.1)


def test_nearest_distances_to_points_and_mesh(sphere):
    points = CENTRE + _sphere_points(1000, RADIUS + 0.005, seed=1)
    to_mesh = metrics.nearest_distances(points, sphere)
    assert to_mesh.shape == (1000,)
    assert np.allclose(to_mesh, 0.005, atol=1e-4)
    to_points = metrics.nearest_distances(points, CENTRE + _sphere_points(200_000, RADIUS, seed=2))
    assert np.all(to_points >= 0.005 - 1e-9) and np.median(to_points) == pytest.approx(0.005, abs=1e-3)
    far = CENTRE + np.array([[0.0, 0.0, 10.0]])  # far from the origin: float32 rounding stays small
    assert metrics.nearest_distances(far, sphere)[0] == pytest.approx(10.0 - RADIUS, abs=1e-5)


def test_mesh_to_scan_and_chamfer_symmetry(sphere):
    box = trimesh.creation.box((0.4, 0.3, 0.6)).apply_translation(CENTRE)
    shifted = sphere.vertices + [0.003, 0.0, 0.0]
    assert metrics.mesh_to_scan(shifted, sphere.vertices) == pytest.approx(3.0, abs=0.2)
    assert metrics.chamfer(sphere, box) == pytest.approx(metrics.chamfer(box, sphere), rel=1e-6)
    pa, pb = sphere.vertices, box.sample(5000, seed=0)
    assert metrics.chamfer(pa, pb) == pytest.approx(metrics.chamfer(pb, pa), rel=1e-9)
    assert metrics.chamfer(sphere, sphere) == pytest.approx(0.0, abs=1e-3)


def test_completeness_of_a_half_covered_sphere(sphere):
    top = sphere.sample(100_000, seed=3)
    top = top[top[:, 2] > CENTRE[2]]
    assert metrics.completeness(sphere, top, threshold_m=0.005) == pytest.approx(0.5, abs=0.02)
    assert metrics.completeness(sphere, sphere) == 1.0
    stats = metrics.accuracy_stats(top, sphere)
    assert stats["mean_mm"] < 0.1 and stats["p95_mm"] < 0.1
    assert stats["completeness"] == pytest.approx(0.5, abs=0.02)


def test_measurement_errors_by_hand():
    truth = {"format": "goatlab.measurements/1", "units": "mm", **{k: 500.0 for k in MEASUREMENT_KEYS}}
    truth["chest_girth"] = 1000.0
    pred = dict(truth, body_length=510.0, chest_girth=970.0)  # 10 mm (2 %), 30 mm (3 %)
    err = metrics.measurement_errors(pred, truth)
    assert err["body_length"] == {"mae_mm": pytest.approx(10.0), "mape_pct": pytest.approx(2.0)}
    assert err["chest_girth"] == {"mae_mm": pytest.approx(30.0), "mape_pct": pytest.approx(3.0)}
    assert err["hip_width"]["mae_mm"] == 0.0
    assert err["mean"]["mae_mm"] == pytest.approx(40.0 / 6) and err["mean"]["mape_pct"] == pytest.approx(5.0 / 6)


def test_measurement_errors_over_goats():
    truth = {k: [400.0, 800.0] for k in MEASUREMENT_KEYS}
    pred = {k: [404.0, 792.0] for k in MEASUREMENT_KEYS}  # 4 mm (1 %), 8 mm (1 %)
    err = metrics.measurement_errors(pred, truth)
    assert err["mean"] == {"mae_mm": pytest.approx(6.0), "mape_pct": pytest.approx(1.0)}


def test_metric_input_errors(sphere):
    with pytest.raises(GoatlabInputError, match="chest_girth"):
        metrics.measurement_errors({k: 1.0 for k in MEASUREMENT_KEYS[:-1]}, {k: 1.0 for k in MEASUREMENT_KEYS})
    with pytest.raises(GoatlabInputError, match="mm"):
        metrics.measurement_errors(
            {"units": "m", **{k: 1.0 for k in MEASUREMENT_KEYS}}, {k: 1.0 for k in MEASUREMENT_KEYS}
        )
    with pytest.raises(GoatlabInputError, match="no points"):
        metrics.nearest_distances(sphere.vertices, np.zeros((0, 3)))
    with pytest.raises(GoatlabInputError, match=r"\(N, 3\)"):
        metrics.scan_to_mesh(np.zeros((5, 2)), sphere)


# --- fusion --------------------------------------------------------------------------------------


def test_fused_sphere_is_accurate_and_complete(sphere, scene_views):
    views, masks = scene_views
    fused = fuse_depth_views(views, masks=masks)
    stats = metrics.accuracy_stats(fused, sphere, threshold_m=0.005)
    assert stats["mean_mm"] < 3.0 and stats["p95_mm"] < 6.0
    assert stats["completeness"] > 0.9
    outward = np.einsum("ij,ij->i", fused.face_normals, fused.triangles_center - CENTRE) > 0
    assert outward.mean() > 0.99


def test_masks_exclude_the_second_object(sphere, post, scene_views):
    views, masks = scene_views
    unmasked = fuse_depth_views(views)
    assert (metrics.nearest_distances(unmasked, post) < 0.01).sum() > 1000  # the post is in view
    masked = fuse_depth_views(views, masks=masks)
    assert metrics.nearest_distances(masked, post).min() > 0.05
    assert metrics.nearest_distances(masked, sphere).max() < 0.02


def _with_flying_pixels(views: list, masks: list, n: int = 50, seed: int = 0) -> list:
    """Masked views plus ``n`` isolated pixels per view at random depths of 0.5-2.5 m."""
    rng = np.random.default_rng(seed)
    noisy = []
    for (depth, color, intr, pose), mask in zip(views, masks):
        depth = np.where(mask, depth, 0).astype(np.uint16)
        rows, cols = rng.integers(0, depth.shape[0], n), rng.integers(0, depth.shape[1], n)
        depth[rows, cols] = rng.integers(500, 2500, n)
        noisy.append((depth, color, intr, pose))
    return noisy


def test_floating_noise_is_removed(sphere, scene_views):
    noisy = _with_flying_pixels(*scene_views)
    cloud = fuse_to_points(noisy)
    d = metrics.nearest_distances(cloud, sphere)
    assert d.max() < 0.005 and d.mean() < 0.002
    noisy[0][0][10:14, 10:14] = 900  # and a 4x4-pixel blob floating 0.9 m in front of camera 0
    assert metrics.nearest_distances(fuse_depth_views(noisy), sphere).max() < 0.02


def test_fused_colour_and_back_projection(sphere):
    sphere_only = Raycaster(Scene([SceneObject("sphere", sphere, SPHERE_ID, GREY)]))
    (depth, _, _, pose), _ = _view(sphere_only, _ring_cameras()[0])
    points = depth_to_points(depth, INTRINSICS, pose)
    assert len(points) == np.count_nonzero(depth)
    assert metrics.nearest_distances(points, sphere).max() < 0.001  # mm rounding of depth
    color = np.zeros((*depth.shape, 3), np.uint8)
    color[...] = (200, 100, 50)
    fused = fuse_depth_views([(depth, color, INTRINSICS, pose)])
    assert np.abs(fused.visual.vertex_colors[:, :3].astype(int) - (200, 100, 50)).max() <= 1


def test_fusion_input_errors():
    pose = np.eye(4)
    empty = np.zeros((288, 320), np.uint16)
    with pytest.raises(GoatlabInputError, match="no views"):
        fuse_depth_views([])
    with pytest.raises(GoatlabInputError, match="no depth readings"):
        fuse_depth_views([(empty, None, INTRINSICS, pose)])
    with pytest.raises(GoatlabInputError, match="uint16"):
        fuse_depth_views([(empty.astype(np.float32), None, INTRINSICS, pose)])
    with pytest.raises(GoatlabInputError, match="rigid"):
        fuse_depth_views([(empty, None, INTRINSICS, 2 * pose)])
    with pytest.raises(GoatlabInputError, match="masks"):
        fuse_depth_views([(empty, None, INTRINSICS, pose)], masks=[])
    with pytest.raises(GoatlabInputError, match="within 1.0 m"):
        fuse_depth_views([(np.full((288, 320), 2000, np.uint16), None, INTRINSICS, pose)], depth_max=1.0)
    one_pixel = empty.copy()
    one_pixel[100, 100] = 1000
    with pytest.raises(GoatlabInputError, match="too sparse"):
        fuse_depth_views([(one_pixel, None, INTRINSICS, pose)])
