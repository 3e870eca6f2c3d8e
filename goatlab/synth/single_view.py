"""Single-view synthetic frames: one Azure-Kinect-like camera beside the corridor, side or oblique, at
1.5-2.5 m, with the sensor model's noise and defects, and the truth in the camera's frame.

Used by the single-view benchmark and tests, and to write a sample sequence for the live view
(:func:`write_case`: a frame folder with ``gt/`` inside).
"""

from __future__ import annotations

import dataclasses
import json
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import trimesh

from goatlab.capture.cameras import Camera
from goatlab.capture.frames import RGBDFrame, write_frame
from goatlab.capture.sim.corridor import GOAT_CENTRE, corridor_scene
from goatlab.capture.sim.raycast import Raycaster
from goatlab.capture.sim.sensor import SensorParams, goat_mask, simulate_depth
from goatlab.capture.sources import NamedFrame
from goatlab.closing import Closing
from goatlab.io.errors import GoatlabInputError
from goatlab.io.meshes import save_mesh
from goatlab.measure.goat import measure_model_mesh
from goatlab.measure.measurements import Measurements
from goatlab.model import DEFAULT_MODEL_PATH, load_model
from goatlab.model.model_file import ModelData
from goatlab.synth.herd import SyntheticGoat, rest_mesh, sample_herd, template_correspondence
from goatlab.synth.sequences import PosedFrame, pose_goat, sequence

VIEWS = ("side", "oblique")
DISTANCES_M = (1.5, 2.5)


@dataclasses.dataclass(frozen=True)
class Placement:
    """A camera mount a farm can make beside the corridor (ranges drawn uniformly; metres, degrees).

    Attributes:
        distance_m: horizontal distance from the goat's centre (None: from ``down_deg``).
        height_m: height of the camera over the floor.
        azimuth_deg: off square to the corridor; positive toward the goat's head.
        down_deg: the angle the camera looks down at the goat's centre (sets the distance with the
            height, when ``distance_m`` is None).
    """

    distance_m: tuple[float, float] | None
    height_m: tuple[float, float]
    azimuth_deg: tuple[float, float]
    down_deg: tuple[float, float] | None = None


# The placements the single-view benchmark compares (benchmarks/bench_placement.py).
PLACEMENTS: dict[str, Placement] = {
    "side_1.5m": Placement((1.5, 1.5), (0.8, 1.0), (-5.0, 5.0)),
    "side_2.0m": Placement((2.0, 2.0), (0.8, 1.0), (-5.0, 5.0)),
    "side_2.5m": Placement((2.5, 2.5), (0.8, 1.0), (-5.0, 5.0)),
    "oblique_high": Placement(None, (1.6, 2.2), (-5.0, 5.0), down_deg=(25.0, 40.0)),
    "front_quarter": Placement((1.8, 2.2), (0.9, 1.2), (35.0, 55.0)),
    "rear_quarter": Placement((1.8, 2.2), (0.9, 1.2), (-55.0, -35.0)),
}


def placement_camera(name: str, rng: np.random.Generator, side: float | None = None) -> Camera:
    """A camera of placement ``name`` (a key of :data:`PLACEMENTS`) on a random side of the corridor
    (``side``: +1 or -1, that side), looking at the goat's centre."""
    if name not in PLACEMENTS:
        raise ValueError(f"unknown placement {name!r}; known: {', '.join(PLACEMENTS)}")
    p = PLACEMENTS[name]
    target = np.asarray(GOAT_CENTRE, float) + rng.normal(0.0, 0.03, 3)
    height = rng.uniform(*p.height_m)
    if p.distance_m is not None:
        flat = rng.uniform(*p.distance_m)
    else:
        flat = (height - target[2]) / np.tan(np.radians(rng.uniform(*p.down_deg)))
    side = float(rng.choice([-1.0, 1.0])) if side is None else side
    return _camera_at(name, target, flat, height, np.radians(rng.uniform(*p.azimuth_deg)), side)


def _camera_at(name: str, target: np.ndarray, flat: float, height: float, azimuth: float, side: float) -> Camera:
    eye = target + np.array([flat * np.sin(azimuth), side * flat * np.cos(azimuth), 0.0])
    eye[2] = height
    return Camera.look_at(name, eye, target)


def single_view_camera(view: str, distance: float, rng: np.random.Generator) -> Camera:
    """A camera ``distance`` metres from the goat's centre, on a random side, 0.7-1.3 m high; or a
    camera of a named placement (:data:`PLACEMENTS`; ``distance`` unused).

    ``side`` looks across the corridor (azimuth within 10 degrees of square); ``oblique`` from
    30-55 degrees off square, toward the head or the tail.
    """
    if view in PLACEMENTS:
        return placement_camera(view, rng)
    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r}; known: {', '.join((*VIEWS, *PLACEMENTS))}")
    side = rng.choice([-1.0, 1.0])
    off = np.radians(rng.uniform(-10, 10) if view == "side" else rng.choice([-1, 1]) * rng.uniform(30, 55))
    height = rng.uniform(0.7, 1.3)
    target = np.asarray(GOAT_CENTRE, float) + rng.normal(0.0, 0.03, 3)
    flat = np.sqrt(max(distance**2 - (height - target[2]) ** 2, 0.25))
    return _camera_at(f"{view}_{distance:.1f}m", target, flat, height, off, side)


@dataclasses.dataclass
class SingleViewCase:
    """One rendered frame with its truth (camera frame, metres)."""

    goat_id: str
    category: str
    view: str
    frame: RGBDFrame  # without a mask: the fitter must find the goat itself
    mask: np.ndarray  # (H, W) bool, the true goat pixels
    camera: Camera
    gt_mesh: trimesh.Trimesh  # posed surface, camera frame
    gt_rest: np.ndarray  # (N, 3) rest surface, model frame
    gt_measurements: Measurements


def render_case(
    model: ModelData, goat: SyntheticGoat, rest: np.ndarray, posed: PosedFrame, category: str, view: str,
    camera: Camera, rng: np.random.Generator, sensor: SensorParams = SensorParams(),
) -> SingleViewCase:  # fmt: skip
    """Render one frame of ``goat`` (rest surface (N, 3)) in ``posed`` from ``camera``."""
    verts, _ = pose_goat(model, rest, posed)
    goat_mesh = trimesh.Trimesh(verts, model.f, process=False)
    view_ = Raycaster(corridor_scene(goat_mesh)).render(camera)
    depth = simulate_depth(view_, rng, sensor)
    frame = RGBDFrame(depth, view_.color, camera.intrinsics)
    in_cam = trimesh.Trimesh(camera.to_camera(verts), model.f, process=False)
    return SingleViewCase(goat.goat_id, category, view, frame, goat_mask(view_) & (depth > 0), camera, in_cam, rest,
                          measure_model_mesh(model, rest))  # fmt: skip


def single_view_cases(
    model: ModelData, goats: Sequence[SyntheticGoat], categories: Sequence[str], frames: int,
    rng: np.random.Generator, views: Sequence[str] = VIEWS, distances: tuple[float, float] = DISTANCES_M,
    sensor: SensorParams = SensorParams(),
) -> Iterator[SingleViewCase]:  # fmt: skip
    """For each goat, category and view: ``frames`` consecutive frames of one motion from one camera
    at a random distance in ``distances`` (a view of :data:`VIEWS`) or of a named placement
    (:data:`PLACEMENTS`), through the sensor model ``sensor``."""
    corr = template_correspondence(model)
    for goat in goats:
        rest = rest_mesh(goat, model, corr)
        for category in categories:
            motion = sequence(category, frames, rng)
            for view in views:
                cam = single_view_camera(view, float(rng.uniform(*distances)), rng)
                for posed in motion:
                    yield render_case(model, goat, rest, posed, category, view, cam, rng, sensor)


def write_truth(
    gt: Path, posed: np.ndarray, rest: np.ndarray, measurements: Measurements, model: ModelData, meshes: bool = True,
) -> Path:  # fmt: skip
    """A synthetic frame's ``gt/`` folder: ``measurements.json`` and, with ``meshes``, ``mesh.ply`` (the
    posed surface ``posed`` (N, 3), in the frame's frame) and ``rest.ply`` (``rest`` (N, 3)); returns it."""
    gt.mkdir(parents=True, exist_ok=True)
    if meshes:
        save_mesh(gt / "mesh.ply", posed, model.f, keep_previous=False)
        save_mesh(gt / "rest.ply", rest, model.f, keep_previous=False)
    (gt / "measurements.json").write_text(json.dumps(measurements.to_json_dict(), indent=1) + "\n")
    return gt


def write_case(folder: str | os.PathLike, case: SingleViewCase, model: ModelData, meshes: bool = True) -> Path:
    """An RGBD frame folder (:mod:`goatlab.capture.frames`) with ``gt/``: ``measurements.json``, ``info.json`` and, with
    ``meshes``, ``mesh.ply`` (camera frame) and ``rest.ply``. No ``mask.png``: fitting finds the goat."""
    out = Path(folder)
    write_frame(out, case.frame.depth, case.frame.color, case.frame.intrinsics)
    gt = write_truth(out / "gt", case.gt_mesh.vertices, case.gt_rest, case.gt_measurements, model, meshes)
    (gt / "info.json").write_text(json.dumps(
        {"format": "goatlab.synth-view/1", "goat_id": case.goat_id, "category": case.category, "view": case.view,
         "camera": case.camera.to_json()}, indent=1) + "\n")  # fmt: skip
    return out


def write_sequence(
    out: str | os.PathLike, model: ModelData, frames: int, seed: int, category: str = "walking", view: str = "side",
    cycle_frames: int = 30, meshes: bool = True, travel_m: float | None = None,
) -> list[Path]:  # fmt: skip
    """A folder of ``frames`` frame folders (``frame_000`` ...) of one synthetic goat's motion seen by
    one camera, ``cycle_frames`` frames per motion cycle (30: one gait cycle a second at 30 fps).

    ``travel_m``: a walk that far along the corridor over all the frames, a gait cycle every
    ``cycle_frames`` (the goat crosses the view: ``goatlab synth-view --travel``); None: the first
    ``frames`` of a 0.4 m walk of one cycle over ``max(cycle_frames, frames)`` frames.
    """
    rng = np.random.default_rng(seed)
    goat = sample_herd(1, rng, model)[0]
    rest = rest_mesh(goat, model, template_correspondence(model))
    if travel_m is None:
        motion = sequence(category, max(cycle_frames, frames), rng)[:frames]
    else:
        motion = sequence(category, frames, rng, travel_m, frames / cycle_frames)
    cam = single_view_camera(view, float(rng.uniform(*DISTANCES_M)), rng)
    root = Path(out)
    return [write_case(root / f"frame_{i:03d}", render_case(model, goat, rest, posed, category, view, cam, rng), model,
                       meshes) for i, posed in enumerate(motion)]  # fmt: skip


class SyntheticWalk(Closing):
    """A frame source (``goatlab.capture.sources.FrameSource``): one synthetic doe walking past a
    side camera (:func:`single_view_cases`), each frame rendered when first asked for and kept, so a
    second pass replays the same frames at once.

    It is the ``source.synthetic`` plugin (``pyproject.toml``), which
    :func:`goatlab.capture.sources.open_source` opens for the source ``synthetic``.

    Args:
        model: the model the doe is drawn from (None: the shipped one).
        frames: frames of the walk (one stride cycle over all of them).
        seed: the doe, the camera and the sensor noise.
    """

    def __init__(self, model: ModelData | None = None, frames: int = 12, seed: int = 0) -> None:
        if frames < 1:
            raise GoatlabInputError(f"synthetic: a walk of {frames} frames; it needs 1 or more (--frames)")
        if model is None:
            model = load_model(DEFAULT_MODEL_PATH)
        self.description = f"synthetic doe walking past a side camera ({frames} frames, seed {seed})"
        rng = np.random.default_rng(seed)
        self._cases = single_view_cases(model, sample_herd(1, rng, model), ["walking"], frames, rng, views=["side"])
        self._frames: list[RGBDFrame] = []
        self._count = frames
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[NamedFrame]:
        for i in range(self._count):
            yield NamedFrame(f"{i:03d}", self._render(i))

    def prerender(self, progress: Callable[[int, int], None] | None = None) -> None:
        """Render every frame now (about a second each), so that playing the walk waits for none;
        ``progress(done, total)`` after each."""
        for i in range(self._count):
            self._render(i)
            if progress is not None:
                progress(i + 1, self._count)

    def _render(self, i: int) -> RGBDFrame:
        """Frame ``i``, rendered now if it was not yet (frames render in order)."""
        with self._lock:
            while len(self._frames) <= i:
                self._frames.append(next(self._cases).frame)
            return self._frames[i]

    def close(self) -> None:
        """Nothing to release (the frames are kept for the next pass)."""
