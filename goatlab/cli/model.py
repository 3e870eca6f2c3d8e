"""``goatlab template``, ``model export|import``, ``register``, ``fit-rgbd``, ``shape-space``, ``pictures`` and
``demo``: the model built, taken to Blender and back, fitted to scans and RGBD frames, learnt from fits, and
drawn."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from goatlab.cli.shared import (
    add_breed_option, add_goat_prior_option, add_result_options, at_least, check_breed, herd_target, model_data,
    print_measurements, read_stages, record_in_herd, shape_prior_for,
)
from goatlab.io.errors import GoatlabInputError
from goatlab.io.paths import check_output_file, check_output_folder, remove_empty_folders


def cmd_template(args: argparse.Namespace) -> None:
    from goatlab.model import save_model
    from goatlab.synth.shipped import shipped_model
    from goatlab.template.build import TemplateConfig

    check_output_file(args.out, (".npz",))
    model = shipped_model(TemplateConfig(seed=args.seed, herd_plan=args.herd_plan, herd_size=args.herd))
    path = save_model(model, args.out)
    print(f"wrote {path}: {model.num_vertices} vertices, {model.num_joints} joints, {model.num_betas} shape components "
          f"({args.herd_plan} herd), shape priors of {len(model.breeds)} breeds")  # fmt: skip


def cmd_model_export(args: argparse.Namespace) -> None:
    from goatlab.template.gltf_exchange import export_model_glb

    out = check_output_file(args.glb, (".glb",))
    model = model_data(args.model)
    path = export_model_glb(model, out)
    print(f"wrote {path}: {model.num_vertices} vertices, {model.num_joints} joints, {len(model.landmark_names)} "
          f"landmarks (empties), {model.num_betas} shape components (morph targets)")  # fmt: skip


def cmd_model_import(args: argparse.Namespace) -> None:
    from goatlab.model import save_model
    from goatlab.template.gltf_exchange import import_model_glb

    out = check_output_file(args.out, (".npz",))
    back = import_model_glb(args.glb, model_data(args.base))
    path = save_model(back.model, out)
    print(f"wrote {path} from {args.glb}: {back.summary()}")


def cmd_model_add_breeds(args: argparse.Namespace) -> None:
    from goatlab.model import save_model
    from goatlab.synth.breed_priors import with_breed_priors
    from goatlab.synth.wide_herd import POPULATIONS

    out = check_output_file(args.out, (".npz",))
    model = with_breed_priors(model_data(args.model), args.breeds or tuple(POPULATIONS), args.goats, args.seed)
    path = save_model(model, out)
    print(f"wrote {path}: shape priors of {', '.join(model.breeds)} ({args.goats} does each)")


def cmd_register(args: argparse.Namespace) -> None:
    from goatlab.fit.batch import Job, discover_scans, run_batch
    from goatlab.fit.register import register_files, register_job
    from goatlab.fit.stages import REGISTRATION_PARAMETERS, REGISTRATION_STAGES, REGISTRATION_TERMS

    stages = REGISTRATION_STAGES
    if args.stages:  # a bad stage file is refused before any work
        stages = read_stages(args.stages, REGISTRATION_TERMS, REGISTRATION_PARAMETERS, args.model)
    src, out = Path(args.scan), Path(args.out)
    if not src.exists():
        raise GoatlabInputError(f"{src}: no such scan or dataset")
    check_breed(args)
    check_output_folder(out)
    if src.is_file():
        landmarks = Path(args.landmarks) if args.landmarks else src.with_name(f"{src.stem}.landmarks.json")
        if not landmarks.is_file():
            raise GoatlabInputError(f"{landmarks}: landmark file not found (give one with --landmarks)")
        herd = herd_target(args, [str(src)])
        prior = shape_prior_for(args, herd, str(src), args.json)
        import torch

        from goatlab.model import GoatModel

        torch.set_num_threads(1)  # as each worker of a batch registers its scan
        reg = register_files(src, landmarks, out, GoatModel(model_data(args.model), shape_prior=prior), stages=stages)
        if herd is not None:
            record_in_herd(herd, str(src), "register", args.json, fit_dir=str(out))
        if args.json:
            print((out / "fit.json").read_text())
            return
        m, q = reg.metrics, reg.quality
        print(f"registered {src} -> {out} in {reg.timings_s['total']:.1f} s: quality {q['flag']}"
              + (f" ({'; '.join(q['reasons'])})" if q["reasons"] else ""))  # fmt: skip
        print(f"  scan-to-mesh {m['scan_to_mesh']:.2f} mm, mesh-to-scan {m['mesh_to_scan']:.2f} mm, "
              f"chamfer {m['chamfer']:.2f} mm, landmark RMS {m['landmark_rms']:.1f} mm")  # fmt: skip
        if "gt_chamfer" in m:
            print(f"  against the ground truth: chamfer {m['gt_chamfer']:.2f} mm")
        print_measurements(reg.measurements, "the rest mesh", False)
        return
    entries = discover_scans(src)
    if args.split:
        entries = [e for e in entries if e.split == args.split]
    ready = [e for e in entries if e.landmarks is not None]
    if not ready:
        raise GoatlabInputError(f"{src}: no scan with landmarks to register ({len(entries)} scans, none with a "
                                "<stem>.landmarks.json beside it)")  # fmt: skip
    herd = herd_target(args, [str(e.scan) for e in ready], batch=True)
    if herd is not None and not args.no_goat_prior and not args.json:
        print("note: a dataset's scans are registered under the breed's or the population's prior (a goat's own "
              "prior is for one scan)")  # fmt: skip
    unlabelled = [str(e.scan) for e in entries if e.landmarks is None]
    if not args.json:
        for scan in unlabelled:
            print(f"skipping {scan}: no landmark file beside it")
    if not args.verbose:  # the cluster's own log lines (dashboard notes and the like)
        logging.getLogger("distributed").setLevel(logging.ERROR)
    out_existed = out.exists()
    jobs = [Job(e.job_id, out / e.job_id, {"scan": str(e.scan), "landmarks": str(e.landmarks), "model": args.model,
                                           "goat_id": e.goat_id, "frame_id": e.frame_id, "stages": stages,
                                           "breed": args.breed})
            for e in ready]  # fmt: skip
    results = run_batch(jobs, register_job, scheduler=args.scheduler, workers=args.workers, progress=not args.json)
    for entry, result in zip(ready, results):  # this run's fits, and earlier ones the herd file lacks
        if herd is not None and result.status != "failed" and not herd.has_record_of(str(result.out_dir)):
            record_in_herd(herd, str(entry.scan), "register", args.json, fit_dir=str(result.out_dir))
    summary = {"format": "goatlab.register-batch/1", "out": str(out),
               "done": sum(r.status == "done" for r in results), "skipped": sum(r.status == "skipped" for r in results),
               "failed": [{"id": r.id, "error": r.error} for r in results if r.status == "failed"],
               "no_landmarks": unlabelled}  # fmt: skip
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{len(results)} scans: {summary['done']} registered, {summary['skipped']} already done, "
              f"{len(summary['failed'])} failed; fits under {out}")  # fmt: skip
        for f in summary["failed"]:
            print(f"  failed {f['id']}: {f['error']}")
    if summary["failed"]:
        if not out_existed:
            remove_empty_folders(out)  # a batch that wrote no fit leaves no folder behind
        raise GoatlabInputError(f"{src}: {len(summary['failed'])} of {len(results)} registrations failed "
                                f"({'listed in the JSON' if args.json else 'listed above'})")  # fmt: skip


def cmd_fit_rgbd(args: argparse.Namespace) -> None:
    import itertools

    import torch

    from goatlab.capture.rig_sources import open_rig_source
    from goatlab.capture.sources import open_source
    from goatlab.fit.keypoints2d import keypoint_finder
    from goatlab.fit.rgbd import FrameFitter
    from goatlab.fit.sequence import fit_source
    from goatlab.fit.stages import (
        RGBD_STAGES, SINGLE_VIEW_PARAMETERS, SINGLE_VIEW_TERMS, SOLVERS, TRACK_STAGE, single_view_stages,
    )
    from goatlab.model import GoatModel

    cold, track = RGBD_STAGES, TRACK_STAGE
    if args.stages:
        stages = read_stages(args.stages, SINGLE_VIEW_TERMS, SINGLE_VIEW_PARAMETERS, args.model, SOLVERS)
        cold, track = single_view_stages(stages, args.stages)
    torch.set_num_threads(1)
    rig = args.rig is not None
    if len(args.sources) > 1 and not rig:
        raise GoatlabInputError(f"{len(args.sources)} sources ({', '.join(args.sources)}): several cameras need "
                                f"the rig that took them (--rig rig.json, or a dataset's cameras.json)")  # fmt: skip
    if rig and (args.keypoints or args.detector):
        raise GoatlabInputError("--keypoints and --detector are a single camera's; a rig's fit uses every view's depth")
    args.source = args.sources[0] if not rig else " + ".join(args.sources)
    detector = keypoint_finder(args.keypoints, args.detector, args.source)  # refuses both at once
    check_breed(args)
    check_output_folder(args.out)
    herd = herd_target(args, [str(args.source)])
    prior = shape_prior_for(args, herd, str(args.source), args.json)
    fitter = FrameFitter(GoatModel(model_data(args.model), shape_prior=prior), cold, track)
    opened = open_rig_source(args.sources, args.rig) if rig else open_source(args.source, fitter.model.data)
    with opened as source:
        frames = ((f.name, f.frame) for f in source)
        if args.max_frames:
            frames = itertools.islice(frames, args.max_frames)

        def progress(o) -> None:  # on stdout: stderr holds nothing but a refusal
            if not args.json:
                what = f"{o.fit.quality['flag']}, chamfer {o.fit.metrics['chamfer']:.1f} mm" if o.fit else o.error
                if o.fit is not None and o.fit.rig is not None and o.fit.rig["missing"]:
                    what += f" (without {', '.join(o.fit.rig['missing'])})"
                print(f"  frame {o.name}: {what}", flush=True)

        result = fit_source(frames, fitter, args.out, str(args.source), detector, progress, args.keep_failed)
    if herd is not None:
        record_in_herd(herd, str(args.source), "fit-rgbd", args.json, fit_dir=args.out)
    if args.json:
        print((Path(args.out) / "measurements.json").read_text())
        return
    fit = result.best.fit
    if result.shape is not None:  # a sequence: one shape fitted to its keyframes
        m, std = fit.measurements.as_dict(), fit.std
        how = (f"{len(result.outcomes)} frames, one shape fitted to {len(result.shape.names)} of them, "
               f"chamfer {fit.metrics['chamfer']:.1f} mm")  # fmt: skip
    elif result.aggregate is not None:
        m, std = result.aggregate.values, result.aggregate.std
        how = f"{result.aggregate.frames_used} frames (robust median: too few good frames for one shape)"
    else:
        m, std = fit.measurements.as_dict(), fit.std
        how = f"one frame, quality {fit.quality['flag']}, chamfer {fit.metrics['chamfer']:.1f} mm"
    print(f"fitted {args.source} -> {args.out}: {how}")
    for k in std:
        print(f"  {k.replace('_', ' '):<14} {m[k]:7.1f} +- {std[k]:4.1f} mm")
    for line in fit.extra_quality()["warnings"]:  # the camera's placement (goatlab.fit.placement)
        print(f"note: {line}")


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


def cmd_demo(args: argparse.Namespace) -> None:
    import torch

    from goatlab.capture.frames import read_frame
    from goatlab.fit.fit_dir import FitSource
    from goatlab.fit.observation import observe
    from goatlab.fit.rgbd import FrameFitter
    from goatlab.measure.measurements import Measurements
    from goatlab.model import GoatModel
    from goatlab.pictures import fit_on_frame_picture, measurement_picture
    from goatlab.samples import DEMO_FRAME, DEMO_SOURCE

    out = check_output_folder(args.out)
    torch.set_num_threads(1)
    model = GoatModel.load(args.model)
    frame = read_frame(DEMO_FRAME)
    frame.mask = None  # find the goat in the depth, as on a farm
    print(f"fitting the goat model to one synthetic Azure Kinect frame ({DEMO_SOURCE} of sample_data/synth) ...")
    fit = FrameFitter(model).fit(observe(frame))
    fit.write(out / "fit", FitSource(str(DEMO_FRAME), "goat_000", "standing_00"))
    truth = Measurements.from_json_dict(json.loads((DEMO_FRAME / "truth.json").read_text()), str(DEMO_FRAME))
    print(f"fit: quality {fit.quality['flag']}, chamfer {fit.metrics['chamfer']:.1f} mm, "
          f"{fit.timings_s['total']:.1f} s")  # fmt: skip
    rig_fit = _demo_two_cameras(model, out / "fit_two_cameras")
    print(f"  {'measure (mm)':<22} {'fitted':>8} {'truth':>8} {'error':>7}"
          + ("" if rig_fit is None else f" {'two cameras':>12} {'error':>7}"))  # fmt: skip
    for k in fit.std:
        got, want = getattr(fit.measurements, k), getattr(truth, k)
        line = f"  {k.replace('_', ' '):<22} {got:8.1f} {want:8.1f} {got - want:+7.1f}"
        if rig_fit is not None:
            both = getattr(rig_fit.measurements, k)
            line += f" {both:12.1f} {both - want:+7.1f}"
        print(line)
    pics = [fit_on_frame_picture(frame, fit.posed_vertices, fit.faces, out / "fit_on_frame.png", "goatlab fit"),
            measurement_picture(model.data, out / "measured_goat.png", fit.rest_vertices)]  # fmt: skip
    print(f"fit folder {out / 'fit'}; pictures: " + ", ".join(str(p) for p in pics))
    if rig_fit is not None:
        print(f"two cameras (the left one and the one overhead, fitted at once: goatlab fit-rgbd views/left views/top "
              f"--rig cameras.json): {out / 'fit_two_cameras'}; the far side's widths and the girth come from the "
              f"second camera instead of the shape prior")  # fmt: skip


def _demo_two_cameras(model, out: Path):
    """The demo's capture fitted from its left and overhead cameras at once (``fit-rgbd --rig``), when a
    clone's sample data is at hand (an installed goatlab has only the one frame); the fit, or None."""
    from goatlab.capture.rig_sources import open_rig_source
    from goatlab.fit.fit_dir import FitSource
    from goatlab.fit.rgbd import FrameFitter
    from goatlab.fit.rig_observation import observe_rig
    from goatlab.samples import DEMO_SOURCE, sample_data_dir

    root = sample_data_dir()
    capture = None if root is None else root / "synth" / Path(DEMO_SOURCE).parents[1]
    if capture is None or not (capture / "cameras.json").is_file() or not (capture / "views" / "top").is_dir():
        return None
    views = [capture / "views" / "left", capture / "views" / "top"]
    print("... and the same moment from two cameras, the left one and the one overhead ...")
    with open_rig_source(views, capture / "cameras.json") as source:
        frame = source.frame(0).frame
    fit = FrameFitter(model).fit(observe_rig(frame))
    fit.write(out, FitSource(" + ".join(map(str, views)), "goat_000", "standing_00"))
    return fit


def add_commands(sub: argparse._SubParsersAction) -> None:
    """``goatlab template``, ``register``, ``fit-rgbd``, ``shape-space``, ``pictures`` and ``demo``."""
    p = sub.add_parser("template", help="rebuild the rigged template model from code (bit-for-bit per seed)")
    p.add_argument("--out", required=True, help="model .npz to write (the previous one is kept as .prev.npz)")
    p.add_argument("--seed", type=at_least(0), default=0, help="seed of the herd behind the shape space")
    p.add_argument("--herd-plan", choices=("wide", "saanen"), default="wide",
                   help="the herd behind the shape space: the wide herd of 12 populations (default), or the paper's "
                        "Saanen cohort alone (the space shipped before)")
    p.add_argument("--herd", type=at_least(3), default=None,
                   help="does sampled for the shape space (default: wide 96, saanen 120)")
    p.set_defaults(func=cmd_template)

    p = sub.add_parser("model", help="a model's rig out to a skinned glTF (Blender) and the edited rig back")
    model = p.add_subparsers(dest="model_command", required=True)
    q = model.add_parser("export", help="the rigged template as a skinned .glb: joints as named nodes, weights, the "
                         "landmarks as empties, the shape components as morph targets")  # fmt: skip
    q.add_argument("model", nargs="?", help="model .npz (default: the shipped one)")
    q.add_argument("--glb", required=True, metavar="OUT.glb", help="the glTF binary to write")
    q.set_defaults(func=cmd_model_export)
    q = model.add_parser("import", help="an edited .glb's joints and weights back into a model file (rebound and "
                         "checked; the surface, landmarks and shape space stay the base model's)")  # fmt: skip
    q.add_argument("glb", metavar="EDITED.glb", help="the edited glTF binary")
    q.add_argument("--base", help="the model the file was exported from (default: the shipped one)")
    q.add_argument("--out", required=True, help="model .npz to write (the previous one is kept as .prev.npz)")
    q.set_defaults(func=cmd_model_import)
    q = model.add_parser("add-breeds", help="each breed's shape prior (mean and covariance of the betas of does "
                         "drawn of its body plan) into a model file, for --breed")  # fmt: skip
    q.add_argument("model", nargs="?", help="model .npz (default: the shipped one)")
    q.add_argument("--out", required=True, help="model .npz to write (the previous one is kept as .prev.npz)")
    q.add_argument("--breeds", nargs="+", default=None, metavar="NAME", help="the breeds (default: every body plan "
                   "of goatlab/synth/breeds.py)")  # fmt: skip
    q.add_argument("--goats", type=at_least(2), default=16, help="does drawn per breed (about 1.3 s each)")
    q.add_argument("--seed", type=at_least(0), default=0, help="seed of the does")
    q.set_defaults(func=cmd_model_add_breeds)

    p = sub.add_parser("register", help="fit the model to a fused scan from its landmarks, or to every scan of a dataset")
    p.add_argument("scan", help="a scan file, or a dataset folder (synthetic layout, or scans with <stem>.landmarks.json)")
    p.add_argument("--landmarks", help="the scan's landmarks (.landmarks.json or .pp; default: beside the scan)")
    p.add_argument("--out", required=True, help="fit folder (a scan) or the folder of fit folders (a dataset)")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--split", choices=["train", "test"], help="a dataset's split only")
    p.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786); default: a local cluster")
    p.add_argument("--workers", type=at_least(1), help="local worker processes (default: the machine's cores)")
    add_breed_option(p)
    add_goat_prior_option(p)
    add_result_options(p, "print the fit (or the batch summary) as JSON",
                       "a stage file (JSON {\"format\": \"goatlab.stages/1\", \"stages\": [...]}, each stage as "
                       "in goatlab/fit/stages.py) run in its order instead of the default landmarks, pose, shape, "
                       "detail; fit.json records the stages run with their loss per iteration")  # fmt: skip
    p.set_defaults(func=cmd_register)

    p = sub.add_parser("fit-rgbd", help="fit the model to one RGBD frame, a folder of frames or a .mkv recording; measure")
    p.add_argument("sources", nargs="+", metavar="source",
                   help="a frame folder, a folder of frame folders, a synthetic frame (views/), a .mkv, kinect[:DEVICE] "
                   "(a live Azure Kinect; needs pyk4a) or synthetic (a rendered walk); with --rig, one per camera of "
                   "the rig, each named by its camera (top.mkv side.mkv: matched by timestamp; FRAME/views/left "
                   "FRAME/views/top: one capture; or folders of frame folders, matched by frame name)")
    p.add_argument("--rig", metavar="RIG.json", help="the calibrated rig of several sources (a goatlab.rig/1 file "
                   "from goatlab calibrate, or a dataset's goatlab.cameras/1 cameras.json): one fit of every "
                   "camera's view at once, in the rig's world frame")
    p.add_argument("--out", required=True, help="the fit folder to write")
    p.add_argument("--keypoints", help="2D keypoints (keypoints.json) of a single frame")
    p.add_argument("--detector", help="a keypoint detector plugin, NAME[:MODEL_FILE] (e.g. onnx:goat.onnx)")
    p.add_argument("--max-frames", type=at_least(1), help="fit at most this many frames of a sequence")
    p.add_argument("--keep-failed", action="store_true",
                   help="write a single frame's fit folder even when the fit failed (for inspection)")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    add_breed_option(p)
    add_goat_prior_option(p)
    add_result_options(p, "print the measurements as JSON",
                       "a stage file (goatlab.stages/1, as for register): a stage named \"track\" replaces the "
                       "tracking stage of a sequence's warm-started frames; the others, two at least and in their "
                       "order, replace the cold fit's place, pose, shape (the first places the goat); what the "
                       "file does not give keeps its default")  # fmt: skip
    p.set_defaults(func=cmd_fit_rgbd)

    p = sub.add_parser("shape-space", help="learn a shape space (PCA) from fits' rest meshes into a new model file")
    p.add_argument("fit_dirs", nargs="+", help="fit folders, or folders searched for them")
    p.add_argument("--out", required=True, help="model .npz to write (also <stem>.report.json beside it)")
    p.add_argument("--components", type=at_least(1), default=48, help="at most this many components (and goats - 1)")
    p.add_argument("--model", help="the model the fits were made with (default: the shipped one)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_shape_space)

    p = sub.add_parser("pictures", help="render the template (side, front, top, posed with skeleton), or synthetic frames, to PNGs")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--frame", action="append", help="a synthetic frame folder to draw instead (views, depth, scan beside truth)")
    p.add_argument("--out", default="docs/img", help="folder for the PNGs")
    p.set_defaults(func=cmd_pictures)

    p = sub.add_parser("demo", help="fit and measure the shipped sample frame, and draw the measured goat")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--out", default="out/demo", help="folder for the picture")
    p.set_defaults(func=cmd_demo)
