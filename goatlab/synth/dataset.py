"""Write a synthetic capture dataset (what ``goatlab synth`` writes).

``OUT/<goat_id>/<frame_id>/``: ``views/<camera>/`` RGBD frames, ``cameras.json``, ``scan.ply`` (TSDF
fusion of the noisy, masked views, radius-filtered), ``scan.landmarks.json`` (ground-truth landmarks
on the scan, occluded where the scan has no surface), and ``gt/`` (``mesh.ply`` posed surface,
``rest.ply``, ``landmarks.json`` on the posed surface, ``measurements.json`` by ``goatlab measure``
on the rest mesh, ``params.json``). ``OUT/index.json`` lists goats, frames, categories and splits.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import trimesh

from goatlab.capture import Camera, write_cameras, write_frame
from goatlab.capture.fusion import fuse_depth_views
from goatlab.capture.sim import Raycaster, corridor_cameras, corridor_scene, goat_mask, simulate_depth
from goatlab.capture.sim.raycast import RenderedView
from goatlab.io.atomic import atomic_write_text
from goatlab.io.landmarks import Landmark, LandmarkSet, write_landmarks
from goatlab.io.meshes import save_mesh
from goatlab.measure.goat import measure_model_mesh
from goatlab.model.model_file import ModelData
from goatlab.synth.herd import SyntheticGoat, rest_mesh, sample_herd, template_correspondence
from goatlab.synth.sequences import CATEGORIES, PosedFrame, pose_goat, sequence

log = logging.getLogger(__name__)

INDEX_FORMAT = "goatlab.synth-index/1"
PARAMS_FORMAT = "goatlab.synth-params/1"
# A landmark is visible on the scan when the scan has surface within this distance of it (metres).
LANDMARK_ON_SCAN = 0.015


@dataclasses.dataclass(frozen=True)
class SynthConfig:
    """What to make: goats, frames per pose category, cameras, and which parts to write.

    Attributes:
        goats: the number of does in the herd.
        seed: seed of the herd, the rigs, the poses and the sensor noise (the same seed writes the same dataset).
        frames: frames per goat and pose category.
        views: cameras of the corridor rig (:func:`goatlab.capture.sim.corridor_cameras`).
        categories: the pose categories (:data:`goatlab.synth.sequences.CATEGORIES`).
        fuse: write each frame's fused ``scan.ply`` and its landmarks.
        test_fraction: share of goats held out as the test split (out of shape).
    """

    goats: int = 3
    seed: int = 0
    frames: int = 2
    views: int = 8
    categories: tuple[str, ...] = CATEGORIES
    fuse: bool = True
    test_fraction: float = 0.34


def _json(path: Path, data: object) -> None:
    atomic_write_text(path, json.dumps(data, indent=1) + "\n", keep_previous=False)


def scan_landmarks(names: Sequence[str], truth: np.ndarray, scan: trimesh.Trimesh) -> LandmarkSet:
    """Ground-truth landmarks (L, 3) moved onto the scan surface; occluded where the scan misses them (source
    "imported": a program, not an annotator, placed them)."""
    closest, dist, _ = trimesh.proximity.closest_point(scan, truth)
    lms = [Landmark(str(n), "placed", c, "imported") if d <= LANDMARK_ON_SCAN else
           Landmark(str(n), "occluded", None, "imported") for n, c, d in zip(names, closest, dist)]  # fmt: skip
    return LandmarkSet(lms, "m", "scan.ply")


def _splits(goats: Sequence[SyntheticGoat], cfg: SynthConfig, rng: np.random.Generator) -> dict[str, str]:
    n_test = int(round(cfg.test_fraction * len(goats))) if len(goats) > 1 else 0
    test = set(rng.choice([g.goat_id for g in goats], size=n_test, replace=False).tolist()) if n_test else set()
    return {g.goat_id: "test" if g.goat_id in test else "train" for g in goats}


ViewHook = Callable[[Camera, RenderedView, np.ndarray, Raycaster], None]
"""``hook(camera, clean render, noisy depth (mm), the frame's ray caster)``, called for every view."""


def write_frame_dir(
    out: Path, model: ModelData, goat: SyntheticGoat, rest: np.ndarray, frame: PosedFrame, category: str,
    index: int, cams: Sequence[Camera], cfg: SynthConfig, rng: np.random.Generator, on_view: ViewHook | None = None,
) -> dict[str, float]:
    """Write one frame folder; returns its timings (s). ``on_view`` sees each view as it is made."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    verts, joints = pose_goat(model, rest, frame)
    goat_mesh = trimesh.Trimesh(verts, model.f, process=False)
    scene = corridor_scene(goat_mesh)
    caster = Raycaster(scene)
    depth_views, masks = [], []
    for cam in cams:
        view = caster.render(cam)
        depth = simulate_depth(view, rng)
        mask = goat_mask(view)
        write_frame(out / "views" / cam.name, depth, view.color, cam.intrinsics, mask)
        if on_view is not None:
            on_view(cam, view, depth, caster)
        depth_views.append((depth, view.color, cam.intrinsics, cam.camera_to_world))
        masks.append(mask)
    write_cameras(out / "cameras.json", cams, keep_previous=False)
    timings["render_s"] = time.perf_counter() - t0
    gt = out / "gt"
    save_mesh(gt / "mesh.ply", verts, model.f, keep_previous=False)
    save_mesh(gt / "rest.ply", rest, model.f, keep_previous=False)
    truth = model.landmark_positions(verts)
    names = [str(n) for n in model.landmark_names]
    write_landmarks(gt / "landmarks.json", LandmarkSet([Landmark(n, "placed", p, "imported") for n, p in zip(names, truth)], "m", "gt/mesh.ply"), keep_previous=False)
    _json(gt / "measurements.json", measure_model_mesh(model, rest).to_json_dict())
    _json(gt / "params.json", {
        "format": PARAMS_FORMAT, "goat_id": goat.goat_id, "age_months": goat.age_months,
        "anatomy": dataclasses.asdict(goat.anatomy), "category": category, "frame": index,
        "pose": frame.pose.tolist(), "translation": frame.transl.tolist(), "joints": joints.tolist(),
        "detail": {"asymmetry": goat.detail.asymmetry, "coat_m": goat.detail.coat, "udder_scale": goat.detail.udder_scale.tolist(),
                   "udder_tilt": goat.detail.udder_tilt, "bulges": goat.detail.bulges.tolist()},
    })  # fmt: skip
    if cfg.fuse:
        t1 = time.perf_counter()
        scan = fuse_depth_views(depth_views, masks=masks)
        timings["fusion_s"] = time.perf_counter() - t1
        save_mesh(out / "scan.ply", scan.vertices, scan.faces, keep_previous=False)
        write_landmarks(out / "scan.landmarks.json", scan_landmarks(names, truth, scan), keep_previous=False)
    return timings


def write_dataset(
    out: str | os.PathLike, model: ModelData, cfg: SynthConfig = SynthConfig(), cameras: Sequence[Camera] | None = None,
    on_frame: Callable[[str], ViewHook] | None = None,
) -> tuple[dict, list[dict[str, float]]]:
    """Make the whole dataset under ``out``.

    Args:
        cameras: one rig for every goat; default: the rig re-mounted (jittered) for each goat's session.
        on_frame: ``on_frame("<goat>/<frame>")`` gives the view hook of that frame (see :data:`ViewHook`).

    Returns:
        The index (also written as ``index.json``) and the timings of each frame (seconds).
    """
    root = Path(out)
    seeds = np.random.SeedSequence(cfg.seed).spawn(3)
    herd_rng, split_rng = np.random.default_rng(seeds[0]), np.random.default_rng(seeds[1])
    goats = sample_herd(cfg.goats, herd_rng, model)
    split = _splits(goats, cfg, split_rng)
    corr = template_correspondence(model)
    frames, timings = [], []
    for goat, goat_seed in zip(goats, seeds[2].spawn(len(goats))):
        rng = np.random.default_rng(goat_seed)
        rest = rest_mesh(goat, model, corr)
        cams = corridor_cameras(cfg.views, rng)  # the rig as mounted for this goat's session
        cams = cams if cameras is None else list(cameras)
        for category in cfg.categories:
            for i, frame in enumerate(sequence(category, cfg.frames, rng)):
                frame_id = f"{category}_{i:02d}"
                rel = f"{goat.goat_id}/{frame_id}"
                log.info("%s", rel)
                hook = on_frame(rel) if on_frame is not None else None
                timings.append(write_frame_dir(root / rel, model, goat, rest, frame, category, i, cams, cfg, rng, hook))
                frames.append({"goat": goat.goat_id, "frame": frame_id, "category": category, "index": i, "path": rel})
    index = {
        "format": INDEX_FORMAT,
        "seed": cfg.seed,
        "config": {**dataclasses.asdict(cfg), "categories": list(cfg.categories)},
        "goats": [{"id": g.goat_id, "age_months": round(g.age_months, 2), "split": split[g.goat_id],
                   "shape_split": "in_shape" if split[g.goat_id] == "train" else "out_of_shape"} for g in goats],  # fmt: skip
        "frames": frames,
    }
    _json(root / "index.json", index)
    return index, timings
