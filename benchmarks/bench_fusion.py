"""Speed and accuracy of multi-view depth fusion on a synthetic goat (CPU).

Ray-casts the shipped model's template goat standing on a floor from an eight-camera rig like the
paper's (seven around at about 1.5 m, one overhead; Azure Kinect NFOV depth, 640x576), masks the
goat as video segmentation would, fuses the views, and prints the time (median of repeats) and the
fused scan's accuracy against the template: completeness (share of the goat's surface within 10 mm
of the scan), mean and 95th-percentile distance of the scan to the goat's surface. Rows for clean
depth and for Kinect-like noise (Gaussian, sigma growing with the square of the range). Run:
    .venv/bin/python benchmarks/bench_fusion.py
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import trimesh

from goatlab.capture import Camera
from goatlab.capture.fusion import fuse_depth_views, fuse_to_points
from goatlab.capture.sim import FLOOR_ID, GOAT_ID, Raycaster, Scene, SceneObject
from goatlab.eval.metrics import accuracy_stats
from goatlab.model import DEFAULT_MODEL_PATH, load_model

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_line, median_time  # noqa: E402


def _rig(centre: np.ndarray, distance: float = 1.5) -> list[Camera]:
    """Seven cameras around ``centre`` at heights of 0.3-1.2 m, and one 1.5 m above it looking down.

    All have :meth:`Camera.look_at`'s default intrinsics, the Azure Kinect's NFOV unbinned depth mode.
    """
    cameras = []
    for i in range(7):
        a = 2 * np.pi * (i + 0.5) / 7
        eye = [centre[0] + distance * np.cos(a), centre[1] + distance * np.sin(a), 0.3 + 0.15 * i]
        cameras.append(Camera.look_at(f"side{i}", eye, centre))
    cameras.append(Camera.look_at("top", centre + [0.0, 0.0, distance], centre, up=(1.0, 0.0, 0.0)))
    return cameras


def _to_mm(depth_m: np.ndarray, noise_mm_at_1m: float, rng: np.random.Generator) -> np.ndarray:
    """Ray-cast depth, metres (inf = no hit), to uint16 mm (0 = none) with noise of ``noise_mm_at_1m * range^2`` mm."""
    hit = np.isfinite(depth_m)
    depth_m = np.where(hit, depth_m, 0.0)
    noisy = depth_m * 1000.0 + rng.normal(size=depth_m.shape) * noise_mm_at_1m * depth_m**2
    return np.where(hit, np.clip(np.round(noisy), 1, 65535), 0).astype(np.uint16)


def main(repeats: int = 3, noise_mm_at_1m: float = 2.0) -> None:
    model = load_model(DEFAULT_MODEL_PATH)
    goat = trimesh.Trimesh(model.v_template, model.f, process=False)
    floor = trimesh.creation.box((4.0, 4.0, 0.02)).apply_translation([0.0, 0.0, -0.01])
    raycaster = Raycaster(Scene([SceneObject("goat", goat, GOAT_ID, (0.8, 0.75, 0.7)),
                                 SceneObject("floor", floor, FLOOR_ID, (0.5, 0.5, 0.5))]))  # fmt: skip
    cameras = _rig(goat.bounds.mean(axis=0))
    renders = [raycaster.render(camera) for camera in cameras]
    masks = [view.object_id == GOAT_ID for view in renders]
    intr = cameras[0].intrinsics
    print(machine_line())
    print(f"object: template goat, {len(goat.faces)} faces, on a floor; {len(cameras)} views of "
          f"{intr.width}x{intr.height}, goat masked")  # fmt: skip
    print(f"{'method':<28} {'depth':<14} {'time s':>7} {'complete %':>10} {'mean mm':>8} {'p95 mm':>7} {'points':>8}")
    for noise in (0.0, noise_mm_at_1m):
        rng = np.random.default_rng(0)
        views = [(_to_mm(view.depth, noise, rng), None, view.camera.intrinsics, view.camera.camera_to_world)
                 for view in renders]  # fmt: skip
        label = "clean" if noise == 0 else f"noise {noise:g} mm@1m"
        methods = (("TSDF mesh (fuse_depth_views)", fuse_depth_views), ("points (fuse_to_points)", fuse_to_points))
        for name, fuse in methods:
            seconds, scan = median_time(lambda: fuse(views, masks=masks), repeats)
            stats = accuracy_stats(scan, goat)
            print(f"{name:<28} {label:<14} {seconds:7.2f} {100 * stats['completeness']:10.1f} "
                  f"{stats['mean_mm']:8.2f} {stats['p95_mm']:7.2f} {len(scan.vertices):8d}")  # fmt: skip


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--noise", type=float, default=2.0, help="depth noise sigma at 1 m range, mm")
    args = parser.parse_args()
    main(args.repeats, args.noise)
