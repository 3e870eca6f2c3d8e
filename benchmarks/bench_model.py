"""Speed of the goat model: forward and forward + backward passes, batch 1 and 64 (CPU).

Prints milliseconds per call (median of repeats) and vertices per second. Run:
    .venv/bin/python benchmarks/bench_model.py
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from goatlab.model import GoatModel

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_line, median_time  # noqa: E402


def main(repeats: int = 10, dtype: str = "float32") -> None:
    dt = getattr(torch, dtype)
    gm = GoatModel.load(dtype=dt)
    print(f"{machine_line()}; {torch.get_num_threads()} torch threads, torch {torch.__version__}, {dtype}")
    print(f"model: {gm.v_template.shape[0]} vertices, {gm.num_joints} joints, {gm.num_betas} shape components")
    for batch in (1, 64):
        betas = torch.zeros(batch, gm.num_betas, dtype=dt, requires_grad=True)
        pose = (0.1 * torch.randn(batch, gm.num_joints, 3, dtype=dt)).requires_grad_(True)
        transl = torch.zeros(batch, 3, dtype=dt, requires_grad=True)

        def forward() -> None:
            with torch.no_grad():
                gm(betas=betas, pose=pose, transl=transl)

        def forward_backward() -> None:
            out = gm(betas=betas, pose=pose, transl=transl)
            (out.vertices.square().sum() + out.landmarks.sum()).backward()

        f, _ = median_time(forward, repeats)
        fb, _ = median_time(forward_backward, repeats)
        print(f"batch {batch:3d}: forward {1e3 * f:8.2f} ms, forward+backward {1e3 * fb:8.2f} ms "
              f"({batch / fb:7.1f} goats/s with gradients)")  # fmt: skip


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    a = ap.parse_args()
    main(a.repeats, a.dtype)
