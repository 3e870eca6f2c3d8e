"""The single-view detail stage (goatlab.model.detail_basis, the last stage of RGBD_STAGES): cold fits of
single standing frames, side camera at 1.5-2.5 m, each fitted with the default schedule and with it
less its detail stage; does of the held-out breeds (goatlab/synth/breeds.py, outside the shipped
Saanen space) and of the Saanen herd (in family).

Prints per frame and in total: the true chamfer (mm, the fitted posed mesh against the true one,
both ways), the seen true surface's distance to the fit (mm, the true vertices the camera sees), the
frame chamfer (mm, against the observed points), the mean absolute error of the six measures (mm),
per measure MAE, and the seconds of the detail stage and of the whole fit.

    python benchmarks/bench_detail.py [--does 1] [--family 3] [--seed 300]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
import trimesh

from goatlab.eval import metrics as M
from goatlab.eval.frame_metrics import visible_vertices
from goatlab.fit.observation import observe
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.stages import RGBD_STAGES
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model import GoatModel
from goatlab.synth.breeds import BREEDS, sample_breed_herd
from goatlab.synth.herd import sample_herd
from goatlab.synth.single_view import single_view_cases

HELD_OUT = ("moroccan", "hezhang", "turkish_hair")
SHORT = {"body_length": "BL", "body_height": "BH", "hip_height": "HH", "chest_width": "CW", "hip_width": "HW",
         "chest_girth": "CG"}  # fmt: skip


def seen_error_mm(obs, gt_mesh: trimesh.Trimesh, fitted: trimesh.Trimesh) -> float:
    """Mean distance (mm) from the true surface's vertices the camera sees to the fitted surface."""
    seen = visible_vertices(obs, np.asarray(gt_mesh.vertices), np.asarray(gt_mesh.vertex_normals))
    return M.scan_to_mesh(np.asarray(gt_mesh.vertices)[seen], fitted)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--does", type=int, default=1, help="does of each held-out breed")
    parser.add_argument("--family", type=int, default=3, help="does of the Saanen herd")
    parser.add_argument("--seed", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(1)
    model = GoatModel.load()
    with_detail = FrameFitter(model)
    without = FrameFitter(model, tuple(s for s in RGBD_STAGES if "detail" not in s.free))
    groups = {"held-out": [], "in family": []}
    for i, name in enumerate((*HELD_OUT, "saanen")):
        rng = np.random.default_rng(args.seed + i)
        does = (sample_herd(args.family, rng, model.data) if name == "saanen"
                else sample_breed_herd(BREEDS[name], args.does, rng, model.data))  # fmt: skip
        for case in single_view_cases(model.data, does, ["standing"], 1, rng, views=["side"]):
            obs = observe(case.frame)
            truth = case.gt_measurements.as_dict()
            row = {}
            for label, fitter in (("without", without), ("with", with_detail)):
                fit = fitter.fit(obs)
                mesh = trimesh.Trimesh(fit.posed_vertices, model.data.f, process=False)
                row[label] = {
                    "true": M.chamfer(case.gt_mesh, mesh), "seen": seen_error_mm(obs, case.gt_mesh, mesh),
                    "frame": fit.metrics["chamfer"],
                    "err": {k: v - truth[k] for k, v in fit.measurements.as_dict().items()},
                    "detail_s": fit.timings_s.get("detail", 0.0), "total_s": fit.timings_s["total"],
                }  # fmt: skip
            groups["in family" if name == "saanen" else "held-out"].append(row)
            print(f"{case.goat_id:<18} " + "  ".join(
                f"{lab}: true {r['true']:5.2f} seen {r['seen']:5.2f} frame {r['frame']:5.2f} "
                f"MAE {np.mean([abs(e) for e in r['err'].values()]):5.1f}" for lab, r in row.items()), flush=True)  # fmt: skip
    print(f"\n| frames | stage | fits | true chamfer | seen surface | frame chamfer | "
          f"{' | '.join(SHORT[k] for k in MEASUREMENT_KEYS)} | mean MAE | detail s | fit s |")
    print("|---|---|---|---|---|---|" + "---|" * (len(MEASUREMENT_KEYS) + 3))
    for group, rows in groups.items():
        for label in ("without", "with"):
            rs = [r[label] for r in rows]
            mae = {k: np.mean([abs(r["err"][k]) for r in rs]) for k in MEASUREMENT_KEYS}
            print(f"| {group} | {label} | {len(rs)} | {np.mean([r['true'] for r in rs]):.2f} | "
                  f"{np.mean([r['seen'] for r in rs]):.2f} | {np.mean([r['frame'] for r in rs]):.2f} | "
                  + " | ".join(f"{mae[k]:.1f}" for k in MEASUREMENT_KEYS)
                  + f" | {np.mean(list(mae.values())):.1f} | {np.mean([r['detail_s'] for r in rs]):.2f} | "
                  f"{np.mean([r['total_s'] for r in rs]):.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()
