"""``goatlab info`` and ``measure``: what a model holds, and the six body measurements of a mesh."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from goatlab.cli.shared import add_result_options, herd_target, model_data, print_measurements, record_in_herd
from goatlab.io.errors import GoatlabInputError
from goatlab.io.paths import check_output_file


def cmd_info(args: argparse.Namespace) -> None:
    from goatlab.measure.goat import measure_model_mesh
    from goatlab.template.rebind import rest_joints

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
        "rest_joints_m": {str(n): [round(float(x), 6) for x in p] for n, p in zip(model.joint_names, rest_joints(model))},
        "landmark_names": [str(n) for n in model.landmark_names],
        "part_names": [str(n) for n in model.part_names],
        "mean_measurements": mean.to_json_dict(),
        "shape_space": {
            "components": model.num_betas,
            "herd_plan": str(model.extras.get("herd_plan", "saanen")),
            "herd_size": int(model.extras["shape_space_herd_size"]) if "shape_space_herd_size" in model.extras
            else len(model.extras.get("shape_space_goat_ids", ())) or None,
            "populations": [str(p) for p in model.extras.get("shape_space_populations", ())],
        },
        "breeds": list(model.breeds),
        "shape_priors": ["population", *(f"breed:{b}" for b in model.breeds)],
    }
    if args.json:
        print(json.dumps(info, indent=2))
        return
    print(f"goat model: {info['model']}")
    print(f"  {info['vertices']} vertices, {info['faces']} faces, {info['joints']} joints, "
          f"{info['landmarks']} landmarks, {info['shape_components']} shape components")  # fmt: skip
    space = info["shape_space"]
    print(f"  shape space: {space['components']} components, {space['herd_plan']} herd"
          + (f" of {space['herd_size']} does" if space["herd_size"] else "")
          + (f" ({', '.join(space['populations'])})" if space["populations"] else ""))
    print("  shape priors: population" + (f"; breeds (--breed): {', '.join(model.breeds)}" if model.breeds else ""))
    print_measurements(mean, "the mean shape", as_json=False)


def cmd_measure(args: argparse.Namespace) -> None:
    from goatlab.fit.fit_dir import read_fit_dir
    from goatlab.io.atomic import atomic_write_text
    from goatlab.measure.goat import measure_path

    if args.out:
        out = check_output_file(args.out)
        if out.resolve() in {Path(args.mesh).resolve(), Path(args.landmarks or args.mesh).resolve()}:
            raise GoatlabInputError(f"{out}: refusing to overwrite an input file")
    herd = herd_target(args, [args.mesh])
    m, how = measure_path(args.mesh, model_data(args.model), args.landmarks, args.units)
    if args.out:
        atomic_write_text(out, json.dumps(m.to_json_dict(), indent=2) + "\n")
    print_measurements(m, how, args.json)
    if herd is not None:  # a fit folder's quality flag; a bare mesh is "unchecked"
        quality = read_fit_dir(args.mesh).quality if Path(args.mesh).is_dir() else None
        record_in_herd(herd, args.mesh, "measure", args.json, measurements=m, quality=quality)


def add_commands(sub: argparse._SubParsersAction) -> None:
    """``goatlab info`` and ``measure``."""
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
    add_result_options(p, "print JSON")
    p.set_defaults(func=cmd_measure)
