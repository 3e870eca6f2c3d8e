"""Ground plane and depth-only goat segmentation on the shipped synthetic views (truth: cameras.json
and mask.png), on simulated corridor scenes (a person, an empty corridor), and their refusals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from goatlab.capture import Camera, Intrinsics, read_cameras, read_frame
from goatlab.capture.ground import NoGroundPlane, fit_ground_plane
from goatlab.capture.recording import open_recording
from goatlab.capture.segment import (
    BadDepth, NoGoatInView, PersonInView, SegmentParams, WrongIntrinsics, segment_goat,
)  # fmt: skip
from goatlab.capture.sim import (
    Raycaster, Scene, SceneObject, corridor_cameras, corridor_scene, goat_mask, simulate_depth,
)  # fmt: skip
from goatlab.io.errors import GoatlabInputError

from conftest import REPO, SHARED_DATA

SYNTH = REPO / "sample_data" / "synth"
RECORDING = SHARED_DATA / "azure_kinect_pyk4a_recording" / "recording.mkv"
# Measured on the 48 shipped views (benchmarks/bench_segment.py): IoU against mask.png mean 0.911,
# min 0.800 (a rear view with 24 % of its goat pixels without depth). The bounds leave a margin.
IOU_MEAN_BOUND, IOU_MIN_BOUND = 0.89, 0.77
PERSON_RGB = np.array([0.35, 0.35, 0.5])


@dataclasses.dataclass
class View:
    name: str
    frame: object
    camera: Camera


@pytest.fixture(scope="module")
def views() -> list[View]:
    out = []
    for frame_dir in sorted(SYNTH.glob("goat_*/*/")):
        cameras = {c.name: c for c in read_cameras(frame_dir / "cameras.json")}
        for v in sorted((frame_dir / "views").iterdir()):
            out.append(View(f"{frame_dir.parent.name}/{frame_dir.name}/{v.name}", read_frame(v), cameras[v.name]))
    assert len(out) == 48
    return out


@pytest.fixture(scope="module")
def goat_mesh() -> trimesh.Trimesh:
    return trimesh.load(SYNTH / "goat_000" / "standing_00" / "gt" / "mesh.ply", process=False)


def person(at: tuple[float, float]) -> SceneObject:
    """A person in light clothes: a cylinder 1.75 m tall, 0.4 m across, standing at ``at`` (x, y)."""
    body = trimesh.creation.cylinder(radius=0.2, height=1.75,
                                     transform=trimesh.transformations.translation_matrix((*at, 0.875)))  # fmt: skip
    return SceneObject("person", body, 5, PERSON_RGB, 0.9, smooth=True)


def simulate(scene: Scene, camera_names: tuple[str, ...]) -> dict[str, np.ndarray]:
    raycaster = Raycaster(scene)
    cams = {c.name: c for c in corridor_cameras()}
    return {n: simulate_depth(raycaster.render(cams[n]), np.random.default_rng(0)) for n in camera_names}


def test_ground_plane_matches_the_rig_on_every_view(views) -> None:
    for v in views:
        ground = fit_ground_plane(v.frame.intrinsics.unproject(v.frame.depth_m))
        up = v.camera.camera_to_world[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # world +Z in the camera frame
        angle = np.degrees(np.arccos(np.clip(ground.normal @ up, -1, 1)))
        assert angle < 1.0, (v.name, angle)
        assert abs(ground.offset - v.camera.camera_to_world[2, 3]) < 0.01, v.name  # the camera's height
        assert 0.2 < ground.inlier_fraction < 0.9 and ground.rms_m < 0.01


def test_ground_plane_helpers(views) -> None:
    v = next(v for v in views if v.name.endswith("/left"))
    ground = fit_ground_plane(v.frame.intrinsics.unproject(v.frame.depth_m))
    to_floor = ground.camera_to_floor()
    world = v.camera.camera_to_world
    # The floor frame and the world differ by a turn about the vertical and a shift along the floor.
    assert to_floor[2, 3] == pytest.approx(world[2, 3], abs=0.01) and to_floor[:2, 3] == pytest.approx([0, 0])
    assert (to_floor[:3, :3] @ world[:3, :3].T)[2] == pytest.approx([0, 0, 1], abs=0.01)
    assert ground.tilt_deg == pytest.approx(14.2, abs=0.5)  # the left camera looks 14 degrees down
    on_floor = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.0]]) @ world[:3, :3] - world[:3, 3] @ world[:3, :3]
    assert ground.height(on_floor) == pytest.approx([0, 0], abs=0.01)
    assert ground.height(np.zeros(3)) == pytest.approx(ground.offset)


def test_segmentation_iou_on_the_shipped_views(views) -> None:
    ious = []
    for v in views:
        seg = segment_goat(v.frame.depth, v.frame.intrinsics)
        truth = v.frame.mask
        ious.append((seg.mask & truth).sum() / (seg.mask | truth).sum())
        assert seg.points.shape == (len(seg.pixels), 3) and seg.mask[seg.pixels[:, 0], seg.pixels[:, 1]].all()
        assert 0.5 <= seg.blob.length_m <= 1.7 and seg.blob.height_m <= 1.25
    assert np.mean(ious) >= IOU_MEAN_BOUND and np.min(ious) >= IOU_MIN_BOUND, (np.mean(ious), np.min(ious))


def test_float_metres_give_the_same_goat(views) -> None:
    v = views[5]
    a = segment_goat(v.frame.depth, v.frame.intrinsics)
    b = segment_goat(v.frame.depth_m, v.frame.intrinsics)  # NaN = no reading
    assert np.array_equal(a.mask, b.mask)


def test_bad_depth_is_refused(views) -> None:
    k = views[0].frame.intrinsics
    h, w = k.shape
    cases = {
        "every pixel is 0": np.zeros((h, w), np.uint16),
        "every pixel is 0 or NaN": np.full((h, w), np.nan),
        "infinite": np.where(np.arange(w) < 5, np.inf, 1.5) * np.ones((h, 1)),
        "millimetres": views[0].frame.depth.astype(np.float64),
        "2-D image": np.zeros((h, w, 3), np.uint16),
    }
    for reason, depth in cases.items():
        with pytest.raises(BadDepth, match=reason):
            segment_goat(depth, k)


def test_wrong_intrinsics_are_refused(views) -> None:
    v = views[0]
    k = v.frame.intrinsics
    half = Intrinsics(320, 288, k.fx / 2, k.fy / 2, k.cx / 2, k.cy / 2)  # the 2x2 binned mode's
    with pytest.raises(WrongIntrinsics, match="intrinsics are for a 320x288 image, the depth image is 640x576"):
        segment_goat(v.frame.depth, half)
    for fx in (k.fx * 10, 0.4928):  # a focal length 10x too long; the calibration's normalised value
        with pytest.raises(WrongIntrinsics, match="field of view"):
            segment_goat(v.frame.depth, dataclasses.replace(k, fx=fx, fy=fx))


def test_no_ground_plane_is_refused(views) -> None:
    k = views[0].frame.intrinsics
    scattered = np.random.default_rng(0).uniform(0.5, 4.5, k.shape)  # depth with no surface in it
    with pytest.raises(NoGroundPlane, match="no ground plane"):
        segment_goat(scattered, k)
    few = np.zeros(k.shape, np.uint16)
    few[300, 300:350] = 1500
    with pytest.raises(NoGroundPlane, match="only 50 points have depth"):
        segment_goat(few, k)


@pytest.mark.skipif(not RECORDING.is_file(), reason="shared/data recording not present")
def test_the_mug_on_a_table_is_no_goat() -> None:
    with open_recording(RECORDING) as rec:
        frame = rec.frame(0).frame
    with pytest.raises(NoGoatInView, match="no goat in view"):
        segment_goat(frame.depth, frame.intrinsics)


def test_a_person_in_the_corridor_is_refused(goat_mesh) -> None:
    corridor = [o for o in corridor_scene(goat_mesh).objects if o.name != "goat"]
    alone = simulate(Scene(corridor + [person((0.0, 0.0))]), ("left", "top", "back_left"))
    for name, depth in alone.items():
        with pytest.raises(PersonInView, match=r"a person \(or something taller than a goat\) is in view"):
            segment_goat(depth, corridor_cameras()[0].intrinsics)
    with_goat = corridor_scene(goat_mesh).objects
    holding = simulate(Scene(with_goat + [person((0.75, 0.0))]), ("left",))["left"]  # at the goat's head
    with pytest.raises(PersonInView):
        segment_goat(holding, corridor_cameras()[0].intrinsics)
    outside = simulate(Scene(with_goat + [person((1.0, -1.0))]), ("left",))["left"]  # beyond the far fence
    seg = segment_goat(outside, corridor_cameras()[0].intrinsics)
    assert 0.9 <= seg.blob.length_m <= 1.2


def test_a_goat_against_the_fence_is_cut_from_its_rails(goat_mesh) -> None:
    """Moved 10 cm toward the left fence (its flank 3 cm from the rails): without cutting the rails
    out, the goat and the fence are one blob (IoU 0.45 in the side view, refused from the top)."""
    goat = goat_mesh.copy().apply_translation((0.0, 0.10, 0.0))
    raycaster = Raycaster(corridor_scene(goat))
    no_rail_cut = dataclasses.replace(SegmentParams(), bar_linearity=0.0)
    for camera in corridor_cameras(2):  # top, left
        view = raycaster.render(camera)
        depth, truth = simulate_depth(view, np.random.default_rng(0)), goat_mask(view)
        seg = segment_goat(depth, camera.intrinsics)
        assert (seg.mask & truth).sum() / (seg.mask | truth).sum() > 0.8, camera.name
        try:
            merged = segment_goat(depth, camera.intrinsics, no_rail_cut).mask
            merged_iou = (merged & truth).sum() / (merged | truth).sum()
        except NoGoatInView:  # goat and fence together are too long for a goat
            merged_iou = 0.0
        assert merged_iou < 0.6, camera.name


def test_an_empty_corridor_is_no_goat(goat_mesh) -> None:
    corridor = [o for o in corridor_scene(goat_mesh).objects if o.name != "goat"]
    for depth in simulate(Scene(corridor), ("left", "top")).values():
        with pytest.raises(NoGoatInView, match="no goat in view"):
            segment_goat(depth, corridor_cameras()[0].intrinsics)


def test_refusals_are_input_errors() -> None:
    for error in (BadDepth, WrongIntrinsics, NoGroundPlane, NoGoatInView, PersonInView):
        assert issubclass(error, GoatlabInputError)
