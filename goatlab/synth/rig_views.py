"""Synthetic captures of calibrated rigs of 2-8 cameras: the same goats and poses as the single-view
cases (:mod:`goatlab.synth.single_view`), seen at once by every camera of a set-up a farm can mount.

:data:`RIG_SETUPS` (held by :mod:`goatlab.fit.placement`, which recognises them in a fit) names the
set-ups the placement benchmark compares (``benchmarks/bench_placement.py``): one side camera, the two-camera rigs (a side camera with an overhead one at 2.0-2.5 m, or with an
oblique one from above; two side cameras facing each other across the corridor; a front quarter
and a rear quarter camera on opposite sides) and the lab corridor's eight cameras
(:func:`goatlab.capture.sim.corridor.corridor_cameras`). Each camera is drawn as its single-view
placement is (:func:`goatlab.synth.single_view.placement_camera`), so a rig's side camera is the
single side camera's. World frame: the floor at z = 0, +Z up, the corridor along +X.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import trimesh

from goatlab.capture.cameras import Camera, write_cameras
from goatlab.capture.frames import RGBDFrame, write_frame
from goatlab.capture.rig import Rig, write_rig
from goatlab.capture.sim.mkv_writer import KinectMkvWriter, RecordingInfo, calibration_json
from goatlab.capture.sim.corridor import GOAT_CENTRE, corridor_cameras, corridor_scene
from goatlab.capture.sim.raycast import Raycaster
from goatlab.capture.sim.sensor import SensorParams, goat_mask, simulate_depth
from goatlab.fit.placement import RIG_SETUPS
from goatlab.fit.rig_observation import RigFrame
from goatlab.measure.goat import measure_model_mesh
from goatlab.measure.measurements import Measurements
from goatlab.model.model_file import ModelData
from goatlab.synth.herd import SyntheticGoat, rest_mesh, template_correspondence
from goatlab.synth.sequences import PosedFrame, pose_goat, sequence
from goatlab.synth.single_view import placement_camera, write_truth

OVERHEAD_HEIGHT_M = (2.0, 2.5)  # an overhead camera's height over the floor, looking straight down
OVERHEAD_OFFSET_M = 0.05  # ... within this of the goat's centre, per horizontal axis

def overhead_camera(name: str, rng: np.random.Generator) -> Camera:
    """A camera 2.0-2.5 m over the floor above the goat's centre, looking straight down, the corridor
    (+X) along its image's wider axis."""
    target = np.asarray(GOAT_CENTRE, float) + np.array([*rng.uniform(-OVERHEAD_OFFSET_M, OVERHEAD_OFFSET_M, 2), 0.0])
    eye = np.array([target[0], target[1], rng.uniform(*OVERHEAD_HEIGHT_M)])
    return Camera.look_at(name, eye, [target[0], target[1], 0.0], up=(0.0, 1.0, 0.0))


def rig_cameras(setup: str, rng: np.random.Generator) -> list[Camera]:
    """The cameras of a set-up of :data:`RIG_SETUPS`, drawn afresh (the first on a random side).

    Raises:
        ValueError: an unknown set-up.
    """
    if setup not in RIG_SETUPS:
        raise ValueError(f"unknown rig set-up {setup!r}; known: {', '.join(RIG_SETUPS)}")
    side = float(rng.choice([-1.0, 1.0]))
    cameras: list[Camera] = []
    for i, spec in enumerate(RIG_SETUPS[setup]):
        if spec == "corridor":
            cameras += corridor_cameras(8, rng)
        elif spec == "overhead":
            cameras.append(overhead_camera("overhead", rng))
        else:
            opposite = spec.startswith("~")
            cam = placement_camera(spec.lstrip("~"), rng, -side if opposite else side)
            cameras.append(dataclasses.replace(cam, name=f"cam{i}_{spec.lstrip('~')}"))
    return cameras


@dataclasses.dataclass
class RigCase:
    """One synthetic capture of a rig with its truth (world frame, metres)."""

    goat_id: str
    category: str
    setup: str
    frame: RigFrame  # every camera's frame, without masks: the fitter finds the goat itself
    masks: dict[str, np.ndarray]  # camera -> (H, W) bool, the true goat pixels
    gt_mesh: trimesh.Trimesh  # posed surface, world
    gt_rest: np.ndarray  # (N, 3) rest surface, model frame
    gt_measurements: Measurements


def render_rig_case(
    model: ModelData, goat: SyntheticGoat, rest: np.ndarray, posed: PosedFrame, category: str, setup: str,
    cameras: Sequence[Camera], rng: np.random.Generator, sensor: SensorParams = SensorParams(),
) -> RigCase:  # fmt: skip
    """Render one capture of ``goat`` (rest surface (N, 3)) in ``posed`` from every camera of ``cameras``."""
    verts, _ = pose_goat(model, rest, posed)
    goat_mesh = trimesh.Trimesh(verts, model.f, process=False)
    caster = Raycaster(corridor_scene(goat_mesh))
    frames, masks = {}, {}
    for cam in cameras:
        view = caster.render(cam)
        depth = simulate_depth(view, rng, sensor)
        frames[cam.name] = RGBDFrame(depth, view.color, cam.intrinsics)
        masks[cam.name] = goat_mask(view) & (depth > 0)
    frame = RigFrame(frames, {c.name: c for c in cameras})
    return RigCase(goat.goat_id, category, setup, frame, masks, goat_mesh, rest, measure_model_mesh(model, rest))


def rig_cases(
    model: ModelData, goats: Sequence[SyntheticGoat], categories: Sequence[str], frames: int, rng: np.random.Generator,
    setup: str, sensor: SensorParams = SensorParams(),
) -> Iterator[RigCase]:  # fmt: skip
    """For each goat and category: ``frames`` consecutive captures of one motion by a rig of ``setup``
    (:data:`RIG_SETUPS`, drawn once per goat and category), through the sensor model ``sensor``."""
    corr = template_correspondence(model)
    for goat in goats:
        rest = rest_mesh(goat, model, corr)
        for category in categories:
            motion = sequence(category, frames, rng)
            cameras = rig_cameras(setup, rng)
            for posed in motion:
                yield render_rig_case(model, goat, rest, posed, category, setup, cameras, rng, sensor)


def matched_rig_cases(
    model: ModelData, goats: Sequence[SyntheticGoat], categories: Sequence[str], setup: str, seed: int,
    sensor: SensorParams = SensorParams(),
) -> Iterator[RigCase]:  # fmt: skip
    """For each goat and category one capture by a rig of ``setup`` (:data:`RIG_SETUPS`), the pose, the
    rig's draw and the sensor's noise each seeded by ``(seed, goat index, category index)`` alone: every
    set-up sees the same does in the same poses, and the set-ups whose first camera is the side camera
    at 2 m share that camera (the placement benchmark's comparison)."""
    corr = template_correspondence(model)
    for i, goat in enumerate(goats):
        rest = rest_mesh(goat, model, corr)
        for j, category in enumerate(categories):
            posed = next(iter(sequence(category, 1, np.random.default_rng([seed, i, j, 0]))))
            cameras = rig_cameras(setup, np.random.default_rng([seed, i, j, 1]))
            yield render_rig_case(model, goat, rest, posed, category, setup, cameras,
                                  np.random.default_rng([seed, i, j, 2]), sensor)  # fmt: skip


def write_rig_case(folder: str | os.PathLike, case: RigCase, model: ModelData, meshes: bool = True) -> Path:
    """A capture folder as ``goatlab synth`` writes one: ``views/<camera>/`` RGBD frames (no masks),
    ``cameras.json`` (``goatlab.cameras/1``), and ``gt/`` with ``measurements.json`` and, with
    ``meshes``, ``mesh.ply`` (world) and ``rest.ply``."""
    out = Path(folder)
    for name, f in case.frame.frames.items():
        write_frame(out / "views" / name, f.depth, f.color, f.intrinsics)
    write_cameras(out / "cameras.json", list(case.frame.cameras.values()), keep_previous=False)
    write_truth(out / "gt", case.gt_mesh.vertices, case.gt_rest, case.gt_measurements, model, meshes)
    return out


def write_rig_recordings(
    folder: str | os.PathLike, cases: Sequence[RigCase], fps: float = 30.0, offset_ms: dict[str, float] | None = None,
    drop: dict[str, set[int]] | None = None,
) -> list[Path]:  # fmt: skip
    """One Azure Kinect recording per camera of a sequence of rig captures (``<camera>.mkv``, depth and
    IR, no colour track) and the rig file ``rig.json`` (``goatlab.rig/1``) of its cameras; returns the
    recordings' paths.

    Args:
        cases: consecutive captures of one rig (the first's cameras are the rig).
        fps: capture rate; capture k is stamped k / fps after the files' zero.
        offset_ms: camera -> its clock's offset (a sync fault when over the matching tolerance).
        drop: camera -> the captures it drops (not written).
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    cameras = list(cases[0].frame.cameras.values())
    offset_ms, drop = offset_ms or {}, drop or {}
    paths = []
    for i, cam in enumerate(cameras):
        serial = f"{i:012d}"
        info = RecordingInfo(calibration_json(cam.intrinsics, None, np.eye(4), serial),
                             depth_size=(cam.intrinsics.width, cam.intrinsics.height), color_size=None, fps=fps,
                             serial=serial)  # fmt: skip
        with KinectMkvWriter(out / f"{cam.name}.mkv", info, uid_seed=i) as w:
            for k, case in enumerate(cases):
                if k in drop.get(cam.name, set()):
                    continue
                depth = case.frame.frames[cam.name].depth
                w.write_capture(int(round(1e6 * k / fps + 1e3 * offset_ms.get(cam.name, 0.0))) + 100_000, depth, depth)
        paths.append(out / f"{cam.name}.mkv")
    write_rig(out / "rig.json", Rig(cameras, {c.name: f"{i:012d}" for i, c in enumerate(cameras)}, {}))
    return paths


WALK_SPEED_M_S = 0.8  # a goat's walk past the rig, metres a second
WALK_CYCLE_HZ = 1.0  # ... a gait cycle a second


def walk_cases(
    model: ModelData, goat: SyntheticGoat, captures: int, fps: float, setup: str, rng: np.random.Generator,
    with_masks: bool = True, sensor: SensorParams = SensorParams(),
) -> list[RigCase]:  # fmt: skip
    """``captures`` consecutive captures, ``fps`` a second, of ``goat`` walking past a rig of ``setup``
    (:data:`RIG_SETUPS`) at :data:`WALK_SPEED_M_S`, a gait cycle every 1 / :data:`WALK_CYCLE_HZ` s;
    ``with_masks``: each frame carries its true goat mask (as ``goatlab fuse``'s segmented views do)."""
    rest = rest_mesh(goat, model, template_correspondence(model))
    span_s = (captures - 1) / fps
    motion = sequence("walking", captures, rng, travel_m=WALK_SPEED_M_S * span_s, cycles=WALK_CYCLE_HZ * span_s)
    cameras = rig_cameras(setup, rng)
    cases = [render_rig_case(model, goat, rest, p, "walking", setup, cameras, rng, sensor) for p in motion]
    for i, case in enumerate(cases):
        case.frame.name = f"capture_{i:05d}"
        if with_masks:
            case.frame.frames = {n: dataclasses.replace(f, mask=case.masks[n]) for n, f in case.frame.frames.items()}
    return cases
