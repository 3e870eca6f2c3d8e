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
import os
import platform
import statistics
import time

import numpy as np
import trimesh

from goatlab.capture.fusion import fuse_depth_views, fuse_to_points
from goatlab.eval.metrics import accuracy_stats
from goatlab.model import DEFAULT_MODEL_PATH, load_model

# Azure Kinect DK depth, NFOV unbinned: 640x576 pixels, about 504 px focal length.
INTRINSICS = (504.0, 504.0, 319.5, 287.5, 640, 576)


def _look_at(eye: np.ndarray, target: np.ndarray, up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """OpenCV camera_to_world (4, 4) at ``eye`` looking at ``target`` (x right, y down, z forward)."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    pose[:3, 3] = eye
    return pose


def _rig(centre: np.ndarray, distance: float = 1.5) -> list[np.ndarray]:
    """Seven cameras around ``centre`` at heights of 0.3-1.2 m, and one 1.5 m above it looking down."""
    poses = []
    for i in range(7):
        a = 2 * np.pi * (i + 0.5) / 7
        eye = np.array([centre[0] + distance * np.cos(a), centre[1] + distance * np.sin(a), 0.3 + 0.15 * i])
        poses.append(_look_at(eye, centre))
    poses.append(_look_at(centre + [0.0, 0.0, distance], centre, up=(1.0, 0.0, 0.0)))
    return poses


def _render(scene: trimesh.Trimesh, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast depth (H, W) float metres (0 = no hit) and the hit face per pixel (-1 = none)."""
    fx, fy, cx, cy, w, h = INTRINSICS
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones((h, w))], axis=-1).reshape(-1, 3) @ pose[:3, :3].T
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    hits, ray_ids, faces = scene.ray.intersects_location(np.broadcast_to(pose[:3, 3], rays.shape), rays, False)
    depth = np.zeros(h * w)
    depth[ray_ids] = (hits - pose[:3, 3]) @ pose[:3, 2]
    face = np.full(h * w, -1)
    face[ray_ids] = faces
    return depth.reshape(h, w), face.reshape(h, w)


def _to_mm(depth_m: np.ndarray, noise_mm_at_1m: float, rng: np.random.Generator) -> np.ndarray:
    """Depth in metres to uint16 mm, with Gaussian noise of ``noise_mm_at_1m * range^2`` mm."""
    noisy = depth_m * 1000.0 + rng.normal(size=depth_m.shape) * noise_mm_at_1m * depth_m**2
    return np.where(depth_m > 0, np.clip(np.round(noisy), 1, 65535), 0).astype(np.uint16)


def _median_time(fn, repeats: int) -> tuple[float, object]:
    result = fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), result


def main(repeats: int = 3, noise_mm_at_1m: float = 2.0) -> None:
    model = load_model(DEFAULT_MODEL_PATH)
    goat = trimesh.Trimesh(model.v_template, model.f, process=False)
    floor = trimesh.creation.box((4.0, 4.0, 0.02)).apply_translation([0.0, 0.0, -0.01])
    scene = trimesh.util.concatenate([goat, floor])
    poses = _rig(goat.bounds.mean(axis=0))
    renders = [_render(scene, pose) for pose in poses]
    masks = [(face >= 0) & (face < len(goat.faces)) for _, face in renders]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print(f"object: template goat, {len(goat.faces)} faces, on a floor; {len(poses)} views of "
          f"{INTRINSICS[4]}x{INTRINSICS[5]}, goat masked")  # fmt: skip
    print(f"{'method':<28} {'depth':<14} {'time s':>7} {'complete %':>10} {'mean mm':>8} {'p95 mm':>7} {'points':>8}")
    for noise in (0.0, noise_mm_at_1m):
        rng = np.random.default_rng(0)
        views = [(_to_mm(depth, noise, rng), None, INTRINSICS, pose) for (depth, _), pose in zip(renders, poses)]
        label = "clean" if noise == 0 else f"noise {noise:g} mm@1m"
        methods = (("TSDF mesh (fuse_depth_views)", fuse_depth_views), ("points (fuse_to_points)", fuse_to_points))
        for name, fuse in methods:
            seconds, scan = _median_time(lambda: fuse(views, masks=masks), repeats)
            stats = accuracy_stats(scan, goat)
            print(f"{name:<28} {label:<14} {seconds:7.2f} {100 * stats['completeness']:10.1f} "
                  f"{stats['mean_mm']:8.2f} {stats['p95_mm']:7.2f} {len(scan.vertices):8d}")  # fmt: skip


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--noise", type=float, default=2.0, help="depth noise sigma at 1 m range, mm")
    args = parser.parse_args()
    main(args.repeats, args.noise)
