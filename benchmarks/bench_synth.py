"""Synthetic capture: seconds per frame to render and simulate eight Azure Kinect views and to fuse
them, and the fused scan's accuracy against the ground-truth surface.

Run:  .venv/bin/python benchmarks/bench_synth.py [--goats 2] [--frames 1]
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from goatlab.eval.metrics import accuracy_stats
from goatlab.io.meshes import load_mesh
from goatlab.model import DEFAULT_MODEL_PATH, load_model
from goatlab.synth.dataset import SynthConfig, write_dataset

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_line, run_with_options  # noqa: E402


def main(goats: int = 2, frames: int = 1, seed: int = 1) -> None:
    model = load_model(DEFAULT_MODEL_PATH)
    cfg = SynthConfig(goats=goats, seed=seed, frames=frames, views=8, categories=("standing", "walking", "head_lowering"))
    with tempfile.TemporaryDirectory() as tmp:
        index, timings = write_dataset(tmp, model, cfg)
        stats = [accuracy_stats(load_mesh(Path(tmp) / f["path"] / "scan.ply", units="m"),
                                load_mesh(Path(tmp) / f["path"] / "gt/mesh.ply", units="m")) for f in index["frames"]]  # fmt: skip
    print(f"{machine_line()}; {len(timings)} frames of {goats} goats, 8 views each")
    for key in ("render_s", "fusion_s"):
        vals = np.array([t[key] for t in timings])
        print(f"{key[:-2]:>7}: {vals.mean():.2f} s per frame (min {vals.min():.2f}, max {vals.max():.2f})")
    comp = np.array([s["completeness"] for s in stats]) * 100
    mean = np.array([s["mean_mm"] for s in stats])
    p95 = np.array([s["p95_mm"] for s in stats])
    print(f"fused scan vs ground truth: completeness {comp.mean():.1f} % (within 10 mm), "
          f"mean error {mean.mean():.2f} mm, p95 {p95.mean():.2f} mm")  # fmt: skip
    print(json.dumps({"completeness_pct": round(float(comp.mean()), 2), "mean_mm": round(float(mean.mean()), 2),
                      "p95_mm": round(float(p95.mean()), 2)}))  # fmt: skip


if __name__ == "__main__":
    run_with_options(main, __doc__, goats=2, frames=1, seed=1)
