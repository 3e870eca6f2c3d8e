"""Model-guided fusion of a walking goat against today's per-capture TSDF (CPU).

Synthetic goats walk past a rig (the eight-camera corridor by default; ``--setup two_sides`` for two
side cameras) at 0.8 m/s, a gait cycle a second, captured ``--fps`` times a second (each frame with the
true goat mask, as ``goatlab fuse`` segments it). For the window's middle capture, rows for its own
TSDF scan (:func:`goatlab.capture.fusion.fuse_depth_views`, as ``goatlab fuse`` writes it) and for
windows of 1, 3 and 5 captures fused through the fitted model (:func:`goatlab.fit.window_fusion.fuse_window`;
N = 1 is the point field of the one capture; tracked fits refined, each capture aligned to the
reference in the canonical pose), and, on a longer walk of the same goat (its own random stream, so
the other rows' data are as before), a window spread in time: 5 captures, every ``--stride``-th of
(5 - 1) * stride + 1, beside that walk's middle capture's TSDF scan; each against that capture's true surface:
completeness within 10 mm, mean and 95th-percentile error of the scan's vertices, the share of the
belly's (trunk vertices facing down), the inner legs' (leg vertices facing the midline) and the udder's
true vertices within 10 mm, and seconds (fits included). Run:
    .venv/bin/python benchmarks/bench_model_fusion.py [--goats 2] [--fps 30] [--setup corridor] [--stride 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

from goatlab.capture.fusion import fuse_depth_views
from goatlab.eval.metrics import accuracy_stats, nearest_distances
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.window_fusion import WindowConfig, fuse_window
from goatlab.model import GoatModel
from goatlab.synth.herd import sample_herd
from goatlab.synth.rig_views import RigCase, walk_cases

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_line  # noqa: E402

WINDOWS = (1, 3, 5)


def regions(model: GoatModel, case: RigCase) -> dict[str, np.ndarray]:
    """Vertex indices of what one capture misses: the belly, the inner legs, the udder (rest normals)."""
    data = model.data
    names = list(data.part_names)
    labels = data.part_labels
    rest = trimesh.Trimesh(case.gt_rest, data.f, process=False)
    n = rest.vertex_normals
    midline = np.median(case.gt_rest[:, 1])
    legs = np.isin(labels, [names.index("fore_legs"), names.index("hind_legs")])
    inward = n[:, 1] * np.sign(case.gt_rest[:, 1] - midline) < -0.5
    return {"belly": np.flatnonzero((labels == names.index("body")) & (n[:, 2] < -0.5)),
            "inner_legs": np.flatnonzero(legs & inward),
            "udder": np.flatnonzero(labels == names.index("udder"))}  # fmt: skip


def row(name: str, scan: trimesh.Trimesh, case: RigCase, parts: dict[str, np.ndarray], seconds: float) -> list[float]:
    stats = accuracy_stats(scan, case.gt_mesh)
    covered = {k: float(np.mean(nearest_distances(case.gt_mesh.vertices[v], scan) <= 0.01)) for k, v in parts.items()}
    vals = [100 * stats["completeness"], stats["mean_mm"], stats["p95_mm"], *(100 * covered[k] for k in parts), seconds]
    print(f"  {name:<22} {vals[0]:8.1f} {vals[1]:8.2f} {vals[2]:7.2f} {vals[3]:7.1f} {vals[4]:10.1f} {vals[5]:7.1f} "
          f"{vals[6]:7.1f}")  # fmt: skip
    return vals


def tsdf_row(name: str, case: RigCase, parts: dict[str, np.ndarray]) -> list[float]:
    """The capture's own depth TSDF scan, as ``goatlab fuse`` writes it."""
    t = time.perf_counter()
    views = [(f.depth, None, f.intrinsics, case.frame.cameras[n].camera_to_world) for n, f in case.frame.frames.items()]
    scan = fuse_depth_views(views, masks=[case.masks[n] for n in case.frame.frames])
    return row(name, scan, case, parts, time.perf_counter() - t)


def fused_row(name: str, cases: list[RigCase], case: RigCase, parts: dict[str, np.ndarray], fitter: FrameFitter,
              cfg: WindowConfig) -> list[float]:  # fmt: skip
    """``cases`` fused (:func:`fuse_window`), posed as ``case``; its fits printed."""
    fused = fuse_window([c.frame for c in cases], fitter, cfg)
    vals = row(name, fused.posed, case, parts, fused.seconds["total"])
    fits = ", ".join(f"{c.start}{'+refined' if c.refined else ''} {c.fit.metrics['chamfer']:.2f} mm"
                     + (f" (aligned {c.moved_mm:.1f} mm)" if c.moved_mm is not None else "")
                     for c in fused.captures if c.fused)  # fmt: skip
    print(f"    fused fits: {fits}")
    return vals


def main(goats: int, fps: float, setup: str, seed: int, stride: int) -> None:
    print(machine_line())
    model = GoatModel.load()
    rng = np.random.default_rng(seed)
    herd = sample_herd(goats, rng, model.data)
    fitter = FrameFitter(model)
    table: dict[str, list[list[float]]] = {}
    print(f"walking goats past the {setup} rig at {fps:g} captures/s; per goat, the 5-capture walk's middle capture")
    for k, goat in enumerate(herd):
        cases = walk_cases(model.data, goat, max(WINDOWS), fps, setup, rng)
        mid = len(cases) // 2
        case = cases[mid]
        parts = regions(model, case)
        print(f"{goat.goat_id}: {len(case.frame.frames)} cameras; vertices belly {len(parts['belly'])}, "
              f"inner legs {len(parts['inner_legs'])}, udder {len(parts['udder'])}")  # fmt: skip
        print(f"  {'scan':<22} {'compl %':>8} {'mean mm':>8} {'p95 mm':>7} {'belly %':>7} {'inner leg %':>10} "
              f"{'udder %':>7} {'s':>7}")  # fmt: skip
        table.setdefault("per-capture TSDF", []).append(tsdf_row("per-capture TSDF", case, parts))
        for n in WINDOWS:
            name = f"model fusion N={n}"
            window = cases[mid - (n - 1) // 2 : mid + n // 2 + 1]
            table.setdefault(name, []).append(fused_row(name, window, case, parts, fitter, WindowConfig()))
        if stride > 1:
            span = (max(WINDOWS) - 1) * stride + 1
            long = walk_cases(model.data, goat, span, fps, setup, np.random.default_rng([seed, k]))
            case = long[span // 2]
            parts = regions(model, case)
            print(f"  a walk of {span} captures ({span / fps:.2f} s), its middle capture:")
            table.setdefault("  its per-capture TSDF", []).append(tsdf_row("  its per-capture TSDF", case, parts))
            name = f"fusion N={max(WINDOWS)} stride {stride}"
            table.setdefault(name, []).append(fused_row(name, long, case, parts, fitter, WindowConfig(stride=stride)))
    print(f"mean over {goats} goats")
    for name, rows in table.items():
        v = np.mean(rows, axis=0)
        print(f"  {name:<22} {v[0]:8.1f} {v[1]:8.2f} {v[2]:7.2f} {v[3]:7.1f} {v[4]:10.1f} {v[5]:7.1f} {v[6]:7.1f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--goats", type=int, default=2)
    parser.add_argument("--fps", type=float, default=30.0, help="captures a second")
    parser.add_argument("--setup", default="corridor", help="rig set-up of goatlab.synth.rig_views.RIG_SETUPS")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--stride", type=int, default=3, help="the spread window's stride (1: no such row)")
    args = parser.parse_args()
    main(args.goats, args.fps, args.setup, args.seed, args.stride)
