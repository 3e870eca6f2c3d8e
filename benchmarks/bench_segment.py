"""Depth-only goat segmentation and ground-plane estimation on the shipped synthetic views.

For every view of sample_data/synth (3 goats x 2 frames x 8 cameras): the segmentation's IoU against
the ground-truth mask.png (which also holds the goat pixels the sensor gave no depth for, so the
share of goat pixels with depth is printed beside it), the ground plane's angle and height error
against cameras.json, and the seconds per frame, one thread: the median wall-clock time of repeats, and
the mean CPU time of this process (which other work on a shared machine does not inflate). Then the
same goats moved toward a fence (6-8 cm sideways, turned up to 20 degrees; 96 views simulated from
re-mounted cameras), where rails touch the goat. Run:
    .venv/bin/python benchmarks/bench_segment.py
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import trimesh
from threadpoolctl import threadpool_limits

from goatlab.capture import read_cameras, read_frame
from goatlab.capture.ground import fit_ground_plane
from goatlab.capture.segment import segment_goat
from goatlab.capture.sim import Raycaster, corridor_cameras, corridor_scene, goat_mask, simulate_depth
from goatlab.io.errors import GoatlabInputError

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_line, median_time  # noqa: E402

SYNTH = Path(__file__).resolve().parents[1] / "sample_data" / "synth"


def main(repeats: int = 3) -> None:
    print(machine_line())
    rows: dict[str, list[tuple[float, ...]]] = defaultdict(list)
    with threadpool_limits(1):
        for frame_dir in sorted(SYNTH.glob("goat_*/*/")):
            cameras = {c.name: c for c in read_cameras(frame_dir / "cameras.json")}
            for view in sorted((frame_dir / "views").iterdir()):
                frame, camera = read_frame(view), cameras[view.name]
                cpu = time.process_time()
                seg_s, seg = median_time(lambda f=frame: segment_goat(f.depth, f.intrinsics), repeats)
                seg_cpu = (time.process_time() - cpu) / (repeats + 1)  # median_time calls it repeats + 1 times
                points = frame.intrinsics.unproject(frame.depth_m)[frame.depth > 0]
                ground_s, _ = median_time(lambda p=points: fit_ground_plane(p), repeats)
                truth = frame.mask
                iou = (seg.mask & truth).sum() / (seg.mask | truth).sum()
                with_depth = (truth & (frame.depth > 0)).sum() / truth.sum()
                up = camera.camera_to_world[:3, :3].T @ np.array([0.0, 0.0, 1.0])
                angle = np.degrees(np.arccos(np.clip(seg.ground.normal @ up, -1.0, 1.0)))
                height = abs(seg.ground.offset - camera.camera_to_world[2, 3])
                rows[view.name].append((iou, with_depth, angle, height, seg_s, ground_s, seg_cpu))
    print("\ncamera        IoU mean   IoU min   goat px with depth   plane deg   plane mm   segment ms   ground ms")
    print("                                                        (max)      (max)     (median)    (median)")
    for name, r in sorted(rows.items()):
        a = np.array(r)
        print(f"{name:12s} {a[:, 0].mean():9.3f} {a[:, 0].min():9.3f} {a[:, 1].mean():20.3f} {a[:, 2].max():11.4f} "
              f"{1e3 * a[:, 3].max():10.2f} {1e3 * np.median(a[:, 4]):12.1f} "
              f"{1e3 * np.median(a[:, 5]):11.1f}")  # fmt: skip
    a = np.concatenate([np.array(r) for r in rows.values()])
    print(f"\nall {len(a)} views: IoU mean {a[:, 0].mean():.3f}, min {a[:, 0].min():.3f} (goat pixels with depth: "
          f"mean {a[:, 1].mean():.3f}, min {a[:, 1].min():.3f})")  # fmt: skip
    print(f"ground plane: angle error mean {a[:, 2].mean():.4f} deg, max {a[:, 2].max():.4f} deg; camera height "
          f"error mean {1e3 * a[:, 3].mean():.2f} mm, max {1e3 * a[:, 3].max():.2f} mm")  # fmt: skip
    print(f"seconds per 640x576 frame, one thread: segmentation median {np.median(a[:, 4]):.4f}, "
          f"max {a[:, 4].max():.4f} "
          f"(CPU time median {np.median(a[:, 6]):.4f}, max {a[:, 6].max():.4f}); ground plane alone (from the points "
          f"with depth) median {np.median(a[:, 5]):.4f}")  # fmt: skip

    moved_goats()


def moved_goats() -> None:
    """IoU of the sample frames' goats moved toward a fence: two placements each, eight re-mounted cameras."""
    ious = []
    meshes = sorted(SYNTH.glob("goat_*/*/gt/mesh.ply"))
    with threadpool_limits(1):
        for i, path in enumerate(meshes):
            placements = ((8.0 * (i - 2.5), 0.06 * (i % 3 - 1)), (6.0 * i - 15.0, 0.08 * (1 - 2 * (i % 2))))
            for turn_deg, shift_m in placements:
                goat = trimesh.load(path, process=False)
                move = trimesh.transformations.rotation_matrix(np.radians(turn_deg), [0, 0, 1])
                move[1, 3] = shift_m
                raycaster = Raycaster(corridor_scene(goat.apply_transform(move)))
                for camera in corridor_cameras(rng=np.random.default_rng(100 + i + int(10 * abs(shift_m)))):
                    view = raycaster.render(camera)
                    truth = goat_mask(view)
                    try:
                        seg = segment_goat(simulate_depth(view, np.random.default_rng(i)), camera.intrinsics)
                        ious.append((seg.mask & truth).sum() / (seg.mask | truth).sum())
                    except GoatlabInputError:
                        ious.append(0.0)
    a = np.array(ious)
    print(f"\ngoats moved toward a fence ({len(a)} views): IoU mean {a.mean():.3f}, min {a.min():.3f}, "
          f"10th percentile {np.percentile(a, 10):.3f}, refused {int((a == 0).sum())}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    main(ap.parse_args().repeats)
