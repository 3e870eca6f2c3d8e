"""``goatlab info``, ``template``, ``shape-space`` and ``pictures``: the model, built, learnt and drawn."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from goatlab.cli.shared import at_least, model_data, print_measurements
from goatlab.io.errors import GoatlabInputError
from goatlab.io.paths import check_output_file, check_output_folder


def cmd_info(args: argparse.Namespace) -> None:
    from goatlab.measure.goat import measure_model_mesh

    model = model_data(args.model)
    mean = measure_model_mesh(model, model.v_template.astype("float64"))
    info = {
        "format": "goatlab.info/1",
        "model": str(Path(args.model) if args.model else "shipped"),
        "vertices": model.num_vertices,
        "faces": int(len(model.f)),
        "joints": model.num_joints,
        "landmarks": int(len(model.landmark_names)),
        "keypoints": int(len(model.keypoint_names)),
        "shape_components": model.num_betas,
        "pose_blend_shapes": model.posedirs is not None,
        "joint_names": [str(n) for n in model.joint_names],
        "landmark_names": [str(n) for n in model.landmark_names],
        "part_names": [str(n) for n in model.part_names],
        "mean_measurements": mean.to_json_dict(),
    }
    if args.json:
        print(json.dumps(info, indent=2))
        return
    print(f"goat model: {info['model']}")
    print(f"  {info['vertices']} vertices, {info['faces']} faces, {info['joints']} joints, "
          f"{info['landmarks']} landmarks, {info['shape_components']} shape components")  # fmt: skip
    print_measurements(mean, "the mean shape", as_json=False)


def cmd_template(args: argparse.Namespace) -> None:
    from goatlab.model import save_model
    from goatlab.template.build import TemplateConfig, build_template

    check_output_file(args.out, (".npz",))
    cfg = TemplateConfig(seed=args.seed, herd_size=args.herd)
    model = build_template(cfg)
    path = save_model(model, args.out)
    print(f"wrote {path}: {model.num_vertices} vertices, {model.num_joints} joints, {model.num_betas} shape components")


def cmd_shape_space(args: argparse.Namespace) -> None:
    import time

    from goatlab.fit.shape_space import evaluate_space, learn_shape_space, rest_shapes_from_fits, space_report
    from goatlab.io.atomic import atomic_write_text
    from goatlab.model import DEFAULT_MODEL_PATH, save_model
    from goatlab.model.model_file import model_output_path

    out = model_output_path(args.out, args.model or DEFAULT_MODEL_PATH)
    check_output_file(out.with_name(f"{out.stem}.report.json"))
    base = model_data(args.model)
    rest, goat_ids, fit_dirs = rest_shapes_from_fits(args.fit_dirs, base)
    t0 = time.perf_counter()
    space = learn_shape_space(rest, goat_ids, base, args.components)
    t1 = time.perf_counter()
    evaluation = evaluate_space(space)
    t2 = time.perf_counter()
    save_model(space.model, out)
    report_path = out.with_name(f"{out.stem}.report.json")
    report = {"model": str(out), "base_model": str(args.model or "shipped"), **space_report(space, evaluation),
              "fit_dirs": [str(d) for d in fit_dirs], "timings_s": {"learn": t1 - t0, "evaluate": t2 - t1}}  # fmt: skip
    atomic_write_text(report_path, json.dumps(report, indent=1) + "\n")
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"shape space of {report['goats']} goats ({report['scans']} fits): {space.num_components} components; "
          f"wrote {out} and {report_path}")  # fmt: skip
    print(f"  {'K':>3} {'explained':>10} {'cumulative':>11} {'generalisation':>15} {'specificity':>12}")
    for row, var in zip(report["by_components"], report["explained_variance"]):
        gen = "-" if row["generalisation_mm"] is None else f"{row['generalisation_mm']:.2f} mm"
        print(f"  {row['components']:>3} {100 * var:>9.2f}% {100 * row['compactness']:>10.2f}% {gen:>15} "
              f"{row['specificity_mm']:>9.2f} mm")  # fmt: skip


def cmd_pictures(args: argparse.Namespace) -> None:
    from goatlab.pictures import frame_pictures, template_pictures

    check_output_folder(args.out)
    paths = []
    if not args.frame:
        paths += template_pictures(model_data(args.model), Path(args.out))
    for frame in args.frame or ():
        f = Path(frame)
        if not (f / "cameras.json").is_file():
            raise GoatlabInputError(f"{f}: not a synthetic frame folder (no cameras.json)")
        paths += frame_pictures(f, Path(args.out) / f"{f.parent.name}_{f.name}")
    for p in paths:
        print(p)


def add_info(sub: argparse._SubParsersAction) -> None:
    """``goatlab info``."""
    p = sub.add_parser("info", help="what a model holds, and its mean shape's measurements")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_info)


def add_template(sub: argparse._SubParsersAction) -> None:
    """``goatlab template``."""
    p = sub.add_parser("template", help="rebuild the rigged template model from code (bit-for-bit per seed)")
    p.add_argument("--out", required=True, help="model .npz to write (the previous one is kept as .prev.npz)")
    p.add_argument("--seed", type=at_least(0), default=0, help="seed of the herd behind the shape space")
    p.add_argument("--herd", type=at_least(2), default=120, help="does sampled for the shape space")
    p.set_defaults(func=cmd_template)


def add_shape_space(sub: argparse._SubParsersAction) -> None:
    """``goatlab shape-space``."""
    p = sub.add_parser("shape-space", help="learn a shape space (PCA) from fits' rest meshes into a new model file")
    p.add_argument("fit_dirs", nargs="+", help="fit folders, or folders searched for them")
    p.add_argument("--out", required=True, help="model .npz to write (also <stem>.report.json beside it)")
    p.add_argument("--components", type=at_least(1), default=48, help="at most this many components (and goats - 1)")
    p.add_argument("--model", help="the model the fits were made with (default: the shipped one)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_shape_space)


def add_pictures(sub: argparse._SubParsersAction) -> None:
    """``goatlab pictures``."""
    p = sub.add_parser("pictures", help="render the template (side, front, top, posed with skeleton), or synthetic frames, to PNGs")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--frame", action="append", help="a synthetic frame folder to draw instead (views, depth, scan beside truth)")
    p.add_argument("--out", default="docs/img", help="folder for the PNGs")
    p.set_defaults(func=cmd_pictures)
