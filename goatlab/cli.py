"""The ``goatlab`` command: parses arguments, calls the library, prints. No algorithms live here.

A user mistake (missing file, wrong units, unknown landmark ...) ends with one line on stderr and
exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from goatlab.io.errors import GoatlabInputError


def _model_data(path: str | None):
    from goatlab.model import DEFAULT_MODEL_PATH, load_model

    return load_model(path or DEFAULT_MODEL_PATH)


def _print_measurements(m, how: str, as_json: bool) -> None:
    from goatlab.measure import MEASUREMENT_KEYS

    if as_json:
        print(json.dumps(m.to_json_dict(), indent=2))
        return
    names = {
        "body_length": "body length (BL)", "body_height": "withers height (BH)", "hip_height": "hip height (HH)",
        "chest_width": "chest width (CW)", "hip_width": "hip width (HW)", "chest_girth": "chest girth (CG, tape)",
    }  # fmt: skip
    print(f"measurements from {how} (mm):")
    for k in MEASUREMENT_KEYS:
        print(f"  {names[k]:<24} {getattr(m, k):7.1f}")
    print(f"  {'chest girth (ellipse)':<24} {m.chest_girth_ellipse:7.1f}")


def cmd_info(args: argparse.Namespace) -> None:
    from goatlab.measure.goat import measure_model_mesh

    model = _model_data(args.model)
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
    _print_measurements(mean, "the mean shape", as_json=False)


def cmd_measure(args: argparse.Namespace) -> None:
    from goatlab.io.atomic import atomic_write_text
    from goatlab.measure.goat import measure_path

    m, how = measure_path(args.mesh, _model_data(args.model), args.landmarks, args.units)
    if args.out:
        out = Path(args.out)
        if out.resolve() in {Path(args.mesh).resolve(), Path(args.landmarks or args.mesh).resolve()}:
            raise GoatlabInputError(f"{out}: refusing to overwrite an input file")
        atomic_write_text(out, json.dumps(m.to_json_dict(), indent=2) + "\n")
    _print_measurements(m, how, args.json)


def cmd_template(args: argparse.Namespace) -> None:
    from goatlab.model import save_model
    from goatlab.template.build import TemplateConfig, build_template

    cfg = TemplateConfig(seed=args.seed, herd_size=args.herd)
    model = build_template(cfg)
    path = save_model(model, args.out)
    print(f"wrote {path}: {model.num_vertices} vertices, {model.num_joints} joints, {model.num_betas} shape components")


def cmd_pictures(args: argparse.Namespace) -> None:
    from goatlab.pictures import frame_pictures, template_pictures

    paths = []
    if not args.frame:
        paths += template_pictures(_model_data(args.model), Path(args.out))
    for frame in args.frame or ():
        f = Path(frame)
        if not (f / "cameras.json").is_file():
            raise GoatlabInputError(f"{f}: not a synthetic frame folder (no cameras.json)")
        paths += frame_pictures(f, Path(args.out) / f"{f.parent.name}_{f.name}")
    for p in paths:
        print(p)


def cmd_synth(args: argparse.Namespace) -> None:
    from goatlab.synth.dataset import SynthConfig, write_dataset
    from goatlab.synth.sequences import CATEGORIES

    categories = tuple(args.categories or CATEGORIES)
    unknown = [c for c in categories if c not in CATEGORIES]
    if unknown:
        raise GoatlabInputError(f"unknown pose category {unknown[0]!r}; known: {', '.join(CATEGORIES)}")
    if not 1 <= args.views <= 8:
        raise GoatlabInputError(f"--views must be 1-8 (the rig has eight cameras), got {args.views}")
    if args.goats < 1 or args.frames < 1:
        raise GoatlabInputError("--goats and --frames must be at least 1")
    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        raise GoatlabInputError(f"{out}: output folder exists and is not empty (choose a new one)")
    cfg = SynthConfig(goats=args.goats, seed=args.seed, frames=args.frames, views=args.views,
                      categories=categories, fuse=not args.no_fusion)  # fmt: skip
    index, timings = write_dataset(out, _model_data(args.model), cfg)
    summary = {"out": str(out), "goats": len(index["goats"]), "frames": len(index["frames"]),
               "mean_timings_s": {k: sum(t[k] for t in timings) / len(timings) for k in timings[0]}}  # fmt: skip
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {summary['frames']} frames of {summary['goats']} goats to {out} "
              f"({', '.join(f'{k} {v:.2f}' for k, v in summary['mean_timings_s'].items())} per frame)")  # fmt: skip


def cmd_demo(args: argparse.Namespace) -> None:
    from goatlab.pictures import measurement_picture

    model = _model_data(args.model)
    cmd_info(argparse.Namespace(model=args.model, json=False))
    png = measurement_picture(model, Path(args.out) / "measured_goat.png")
    print(f"picture of the measured goat: {png}")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``goatlab`` command."""
    ap = argparse.ArgumentParser(prog="goatlab", description="3D body measurement of dairy goats.")
    ap.add_argument("-v", "--verbose", action="store_true", help="log progress")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="what a model holds, and its mean shape's measurements")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("measure", help="the six body measurements of a rest-pose mesh or a fit folder")
    p.add_argument("mesh", help="mesh file, or a fit folder with rest.ply")
    p.add_argument("--landmarks", help="landmarks (.landmarks.json or .pp) for a mesh of another topology")
    p.add_argument("--units", choices=["m", "mm"], help="the mesh's units (default: detected)")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--out", help="also write measurements.json here")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_measure)

    p = sub.add_parser("synth", help="synthetic goats captured by a simulated eight-camera Azure Kinect corridor")
    p.add_argument("out", help="output folder (new or empty)")
    p.add_argument("--goats", type=int, default=3, help="number of goats")
    p.add_argument("--seed", type=int, default=0, help="random seed: the same seed gives the same data")
    p.add_argument("--frames", type=int, default=2, help="frames per pose category")
    p.add_argument("--views", type=int, default=8, help="cameras (1-8; camera 0 looks down)")
    p.add_argument("--categories", nargs="+", help="pose categories to make (default: all five)")
    p.add_argument("--no-fusion", action="store_true", help="skip the fused scan (views and ground truth only)")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("template", help="rebuild the rigged template model from code (bit-for-bit per seed)")
    p.add_argument("--out", required=True, help="model .npz to write (the previous one is kept as .prev.npz)")
    p.add_argument("--seed", type=int, default=0, help="seed of the herd behind the shape space")
    p.add_argument("--herd", type=int, default=120, help="does sampled for the shape space")
    p.set_defaults(func=cmd_template)

    p = sub.add_parser("pictures", help="render the template (side, front, top, posed with skeleton), or synthetic frames, to PNGs")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--frame", action="append", help="a synthetic frame folder to draw instead (views, depth, scan beside truth)")
    p.add_argument("--out", default="docs/img", help="folder for the PNGs")
    p.set_defaults(func=cmd_pictures)

    p = sub.add_parser("demo", help="measure the shipped goat and draw the measurements")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--out", default="out/demo", help="folder for the picture")
    p.set_defaults(func=cmd_demo)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    try:
        args.func(args)
    except GoatlabInputError as e:
        print(f"goatlab: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
