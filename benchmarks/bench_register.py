"""Scan registration and the learned shape space on synthetic fused scans, like the paper's tables.

Makes (or reuses) a synthetic dataset: goats of the train split give their ``standing`` and
``walking`` scans to learn a shape space, and their ``head_lowering`` scan is the in-shape test; the
test split's goats are the out-of-shape test (all their scans). Every test scan is registered with
three models, and the script prints chamfer and mesh-to-scan against the scan (mean and std, mm),
the same against the ground-truth surface, and seconds per scan:

- ``mean template``: no shape space (betas held at 0; pose, scale and the displacement field free),
  the paper's SMAL row;
- ``initial space``: the shipped model's space (the wide herd's, ``goatlab.synth.wide_space``);
- ``learned space``: PCA of the train registrations returned to the rest pose (``goatlab shape-space``).

Registrations run on a local Dask cluster (one worker per core). Run:
    .venv/bin/python benchmarks/bench_register.py [--goats 12] [--data out/bench_register] [--rows initial\ space ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from goatlab.eval import metrics as M
from goatlab.fit.batch import Job, discover_scans, run_batch
from goatlab.fit.register import register_job
from goatlab.fit.shape_space import learn_shape_space, rest_shapes_from_fits
from goatlab.io.meshes import load_mesh
from goatlab.model import DEFAULT_MODEL_PATH, load_model, save_model
from goatlab.synth.dataset import SynthConfig, write_dataset

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_line  # noqa: E402

LEARN = ("standing", "walking")
ROWS = ("mean template", "initial space", "learned space")
IN_SHAPE_TEST = "head_lowering"


def mean_only_model(path: Path) -> Path:
    """The shipped model with its shape space cut to nothing (betas have no effect)."""
    data = load_model(DEFAULT_MODEL_PATH)
    zero = dataclasses.replace(data, shapedirs=np.zeros_like(data.shapedirs[:, :, :1]), shape_std=np.ones(1))
    return save_model(zero, path, keep_previous=False)


def register_all(entries, out: Path, model: Path | None, workers: int | None) -> list[dict]:
    jobs = [Job(f"{e.goat_id}/{e.frame_id}", out / e.goat_id / e.frame_id,
                {"scan": str(e.scan), "landmarks": str(e.landmarks), "model": None if model is None else str(model),
                 "goat_id": e.goat_id, "frame_id": e.frame_id}) for e in entries]  # fmt: skip
    results = run_batch(jobs, register_job, workers=workers, progress=False)
    rows = []
    for r in results:
        if r.status == "failed":
            print(f"  failed {r.id}: {r.error}")
            continue
        fit = json.loads((r.out_dir / "fit.json").read_text())
        rows.append({"metrics": fit["metrics"], "seconds": fit["timings_s"]["total"], "flag": fit["quality"]["flag"]})
    return rows


def table_row(name: str, rows: list[dict]) -> str:
    def ms(key: str) -> str:
        x = [r["metrics"][key] for r in rows]
        return f"{np.mean(x):6.2f} +- {np.std(x):5.2f}"

    sec = statistics.median(r["seconds"] for r in rows)
    good = sum(r["flag"] == "good" for r in rows)
    return (f"  {name:<16} n={len(rows):<3} scan: chamfer {ms('chamfer')}  mesh-to-scan {ms('mesh_to_scan')} | "
            f"truth: chamfer {ms('gt_chamfer')}  mesh-to-scan {ms('gt_mesh_to_scan')} | {sec:4.1f} s/scan, "
            f"{good} good")  # fmt: skip


def learn_space(learn, args) -> Path:
    """Register the train scans and learn a space from them (``goatlab shape-space``); its model file."""
    t = time.perf_counter()
    register_all(learn, args.data / "fits_learn", None, args.workers)
    rest, goat_ids, _ = rest_shapes_from_fits([args.data / "fits_learn"], load_model(DEFAULT_MODEL_PATH))
    space = learn_shape_space(rest, goat_ids, load_model(DEFAULT_MODEL_PATH), 48)
    learned = save_model(space.model, args.data / "learned.npz", keep_previous=False)
    print(f"learned a {space.num_components}-component space from {len(set(goat_ids))} goats in "
          f"{time.perf_counter() - t:.0f} s")  # fmt: skip
    return learned


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--goats", type=int, default=12)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--data", type=Path, default=Path("out/bench_register"))
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--rows", nargs="+", choices=ROWS, default=list(ROWS), help="the models to register with")
    args = ap.parse_args()
    print(machine_line())
    data = args.data / "dataset"
    if not (data / "index.json").is_file():
        t = time.perf_counter()
        cfg = SynthConfig(goats=args.goats, seed=args.seed, frames=1, categories=(*LEARN, IN_SHAPE_TEST), test_fraction=0.34)
        write_dataset(data, load_model(DEFAULT_MODEL_PATH), cfg)
        print(f"made {data} in {time.perf_counter() - t:.0f} s")
    entries = discover_scans(data)
    learn = [e for e in entries if e.split == "train" and e.category in LEARN]
    in_shape = [e for e in entries if e.split == "train" and e.category == IN_SHAPE_TEST]
    out_shape = [e for e in entries if e.split == "test"]
    print(f"{len(learn)} scans to learn from ({len({e.goat_id for e in learn})} goats), {len(in_shape)} in-shape "
          f"and {len(out_shape)} out-of-shape test scans")  # fmt: skip

    models = {"mean template": lambda: mean_only_model(args.data / "mean_only.npz"), "initial space": lambda: None,
              "learned space": lambda: learn_space(learn, args)}  # fmt: skip
    models = {name: make() for name, make in models.items() if name in args.rows}
    for split, test in (("in-shape", in_shape), ("out-of-shape", out_shape)):
        print(f"{split} ({len(test)} scans):")
        floor = [M.mesh_to_scan(load_mesh(e.scan.parent / "gt" / "mesh.ply", units="m"), load_mesh(e.scan, units="m"))
                 for e in test]  # fmt: skip
        print(f"  {'true surface':<16} mesh-to-scan {np.mean(floor):6.2f} +- {np.std(floor):5.2f} "
              "(the floor of this metric: what the scan's holes cost a perfect fit)")  # fmt: skip
        for name, model in models.items():
            tag = name.replace(" ", "_")
            rows = register_all(test, args.data / f"fits_{split}_{tag}", model, args.workers)
            print(table_row(name, rows))


if __name__ == "__main__":
    main()
