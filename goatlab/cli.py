"""The ``goatlab`` command: parses arguments, calls the library, prints. No algorithms live here.

A user mistake (missing file, wrong units, unknown landmark ...) ends with one line on stderr and
exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import logging
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from goatlab.io.errors import GoatlabInputError, naming
from goatlab.io.paths import check_output_file, check_output_folder, remove_empty_folders

if TYPE_CHECKING:  # the herd package is imported by the commands that use it
    from goatlab.herd import GoatIdRule, GoatInfo


def _model_data(path: str | None):
    from goatlab.model import DEFAULT_MODEL_PATH, load_model

    return load_model(path or DEFAULT_MODEL_PATH)


def _at_least(lowest: int) -> Callable[[str], int]:
    """An argparse type: an integer of at least ``lowest``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < lowest:
            raise argparse.ArgumentTypeError(f"must be at least {lowest}, got {value}")
        return value

    return parse


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage is one ``--help`` away)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def _print_measurements(m, how: str, as_json: bool) -> None:
    if as_json:
        print(json.dumps(m.to_json_dict(), indent=2))
        return
    names = {
        "body_length": "body length (BL)", "body_height": "withers height (BH)", "hip_height": "hip height (HH)",
        "chest_width": "chest width (CW)", "hip_width": "hip width (HW)", "chest_girth": "chest girth (CG, tape)",
    }  # fmt: skip
    print(f"measurements from {how} (mm):")
    for k, value in m.as_dict().items():
        print(f"  {names[k]:<24} {value:7.1f}")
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
    from goatlab.fit.fit_dir import read_fit_dir
    from goatlab.io.atomic import atomic_write_text
    from goatlab.measure.goat import measure_path

    if args.out:
        out = check_output_file(args.out)
        if out.resolve() in {Path(args.mesh).resolve(), Path(args.landmarks or args.mesh).resolve()}:
            raise GoatlabInputError(f"{out}: refusing to overwrite an input file")
    herd = _herd_target(args, [args.mesh])
    m, how = measure_path(args.mesh, _model_data(args.model), args.landmarks, args.units)
    if args.out:
        atomic_write_text(out, json.dumps(m.to_json_dict(), indent=2) + "\n")
    _print_measurements(m, how, args.json)
    if herd is not None:  # a fit folder's quality flag; a bare mesh is "unchecked"
        quality = read_fit_dir(args.mesh).quality if Path(args.mesh).is_dir() else None
        _record(herd, args.mesh, "measure", args.json, measurements=m, quality=quality)


def cmd_template(args: argparse.Namespace) -> None:
    from goatlab.model import save_model
    from goatlab.template.build import TemplateConfig, build_template

    check_output_file(args.out, (".npz",))
    cfg = TemplateConfig(seed=args.seed, herd_size=args.herd)
    model = build_template(cfg)
    path = save_model(model, args.out)
    print(f"wrote {path}: {model.num_vertices} vertices, {model.num_joints} joints, {model.num_betas} shape components")


def _read_stages(
    path: str, terms: Sequence[str], parameters: Sequence[str], model: str | None, solvers: Sequence[str] = ("adam",),
) -> tuple:  # fmt: skip
    """The stages of a ``--stages`` file, checked before any work (part names against the model's)."""
    from goatlab.fit.stages import check_part_names, read_stage_file

    stages = read_stage_file(path, terms, parameters, solvers)
    if any(s.part_stiffness for s in stages):
        check_part_names(stages, _model_data(model).part_names, path)
    return stages


def cmd_register(args: argparse.Namespace) -> None:
    from goatlab.fit.batch import Job, discover_scans, run_batch
    from goatlab.fit.register import register_files, register_job
    from goatlab.fit.stages import PARAMETERS, REGISTRATION_STAGES, REGISTRATION_TERMS

    stages = REGISTRATION_STAGES
    if args.stages:  # a bad stage file is refused before any work
        stages = _read_stages(args.stages, REGISTRATION_TERMS, PARAMETERS, args.model)
    src, out = Path(args.scan), Path(args.out)
    if not src.exists():
        raise GoatlabInputError(f"{src}: no such scan or dataset")
    check_output_folder(out)
    if src.is_file():
        landmarks = Path(args.landmarks) if args.landmarks else src.with_name(f"{src.stem}.landmarks.json")
        if not landmarks.is_file():
            raise GoatlabInputError(f"{landmarks}: landmark file not found (give one with --landmarks)")
        herd = _herd_target(args, [str(src)])
        import torch

        torch.set_num_threads(1)  # as each worker of a batch registers its scan
        reg = register_files(src, landmarks, out, args.model, stages=stages)
        if herd is not None:
            _record(herd, str(src), "register", args.json, fit_dir=str(out))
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
        _print_measurements(reg.measurements, "the rest mesh", False)
        return
    entries = discover_scans(src)
    if args.split:
        entries = [e for e in entries if e.split == args.split]
    ready = [e for e in entries if e.landmarks is not None]
    if not ready:
        raise GoatlabInputError(f"{src}: no scan with landmarks to register ({len(entries)} scans, none with a "
                                "<stem>.landmarks.json beside it)")  # fmt: skip
    herd = _herd_target(args, [str(e.scan) for e in ready], batch=True)
    unlabelled = [str(e.scan) for e in entries if e.landmarks is None]
    if not args.json:
        for scan in unlabelled:
            print(f"skipping {scan}: no landmark file beside it")
    if not args.verbose:  # the cluster's own log lines (dashboard notes and the like)
        logging.getLogger("distributed").setLevel(logging.ERROR)
    out_existed = out.exists()
    jobs = [Job(e.job_id, out / e.job_id, {"scan": str(e.scan), "landmarks": str(e.landmarks), "model": args.model,
                                           "goat_id": e.goat_id, "frame_id": e.frame_id, "stages": stages})
            for e in ready]  # fmt: skip
    results = run_batch(jobs, register_job, scheduler=args.scheduler, workers=args.workers, progress=not args.json)
    for entry, result in zip(ready, results):  # this run's fits, and earlier ones the herd file lacks
        if herd is not None and result.status != "failed" and not _recorded(herd, str(result.out_dir)):
            _record(herd, str(entry.scan), "register", args.json, fit_dir=str(result.out_dir))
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
        stages = _read_stages(args.stages, SINGLE_VIEW_TERMS, SINGLE_VIEW_PARAMETERS, args.model, SOLVERS)
        cold, track = single_view_stages(stages, args.stages)
    torch.set_num_threads(1)
    detector = keypoint_finder(args.keypoints, args.detector, args.source)  # refuses both at once
    check_output_folder(args.out)
    herd = _herd_target(args, [str(args.source)])
    fitter = FrameFitter(GoatModel.load(args.model), cold, track)
    with open_source(args.source, fitter.model.data) as source:
        frames = ((f.name, f.frame) for f in source)
        if args.max_frames:
            frames = itertools.islice(frames, args.max_frames)

        def progress(o) -> None:  # on stdout: stderr holds nothing but a refusal
            if not args.json:
                what = f"{o.fit.quality['flag']}, chamfer {o.fit.metrics['chamfer']:.1f} mm" if o.fit else o.error
                print(f"  frame {o.name}: {what}", flush=True)

        result = fit_source(frames, fitter, args.out, str(args.source), detector, progress, args.keep_failed)
    if herd is not None:
        _record(herd, str(args.source), "fit-rgbd", args.json, fit_dir=args.out)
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
    base = _model_data(args.model)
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
    out = check_output_folder(args.out, empty=True)
    cfg = SynthConfig(goats=args.goats, seed=args.seed, frames=args.frames, views=args.views,
                      categories=categories, fuse=not args.no_fusion)  # fmt: skip
    if args.mkv:  # the dataset with one rig for all goats, and its recordings under OUT/recordings
        from goatlab.synth.recordings import RecordingConfig, write_synth_recordings

        index, timings = write_synth_recordings(out, _model_data(args.model), cfg, RecordingConfig(board_poses=args.board_poses))
    else:
        index, timings = write_dataset(out, _model_data(args.model), cfg)
    summary = {"out": str(out), "goats": len(index["goats"]), "frames": len(index["frames"]),
               "mean_timings_s": {k: sum(t[k] for t in timings) / len(timings) for k in timings[0]}}  # fmt: skip
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {summary['frames']} frames of {summary['goats']} goats to {out} "
              f"({', '.join(f'{k} {v:.2f}' for k, v in summary['mean_timings_s'].items())} per frame)")  # fmt: skip
        if args.mkv:
            print(f"  and their Azure Kinect recordings: {out / 'recordings'}/<camera>.mkv, the board's in "
                  f"{out / 'recordings' / 'calibration'}/")  # fmt: skip


def cmd_synth_view(args: argparse.Namespace) -> None:
    from goatlab.synth.sequences import CATEGORIES
    from goatlab.synth.single_view import VIEWS, write_sequence

    out = check_output_folder(args.out, empty=True)
    if args.category not in CATEGORIES or args.view not in VIEWS:
        raise GoatlabInputError(f"category one of {', '.join(CATEGORIES)}; view one of {', '.join(VIEWS)}")
    dirs = write_sequence(out, _model_data(args.model), args.frames, args.seed, args.category, args.view,
                          meshes=not args.no_meshes)  # fmt: skip
    print(f"wrote {len(dirs)} frame folders under {out}")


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
    print(f"  {'measure (mm)':<22} {'fitted':>8} {'truth':>8} {'error':>7}")
    for k in fit.std:
        got, want = getattr(fit.measurements, k), getattr(truth, k)
        print(f"  {k.replace('_', ' '):<22} {got:8.1f} {want:8.1f} {got - want:+7.1f}")
    pics = [fit_on_frame_picture(frame, fit.posed_vertices, fit.faces, out / "fit_on_frame.png", "goatlab fit"),
            measurement_picture(model.data, out / "measured_goat.png", fit.rest_vertices)]  # fmt: skip
    print(f"fit folder {out / 'fit'}; pictures: " + ", ".join(str(p) for p in pics))


def _board(args: argparse.Namespace):
    from goatlab.capture.charuco import BoardSpec

    import cv2

    if not hasattr(cv2.aruco, args.board_dictionary):
        raise GoatlabInputError(f"--board-dictionary: OpenCV has no ArUco dictionary {args.board_dictionary!r}")
    if not 0 < args.marker_mm < args.square_mm:
        raise GoatlabInputError(f"--marker-mm must be positive and under --square-mm ({args.square_mm:g}), got {args.marker_mm:g}")
    return BoardSpec((args.board_squares[0], args.board_squares[1]), args.square_mm / 1000, args.marker_mm / 1000,
                     args.board_dictionary)  # fmt: skip


def _recording_paths(paths: Sequence[str]) -> list[Path]:
    """The recordings named on the command line, each an existing .mkv file (refused before any work)."""
    out = []
    for p in map(Path, paths):
        if not p.is_file():
            raise GoatlabInputError(f"{p}: no such recording")
        if p.suffix.lower() != ".mkv":
            raise GoatlabInputError(f"{p}: not an Azure Kinect recording (.mkv)")
        out.append(p)
    return out


def cmd_calibrate(args: argparse.Namespace) -> None:
    from goatlab.capture.calibrate import calibrate
    from goatlab.capture.rig import write_rig

    board = _board(args)
    paths = _recording_paths(args.recordings)
    out = check_output_file(args.out, (".json",))
    say = None if args.json else (lambda line: print(line, flush=True))
    if say:
        print(f"calibrating {len(paths)} cameras from their board recordings ...", flush=True)
    cal = calibrate(paths, board, args.sync_tolerance_ms / 1000, icp=not args.no_icp, progress=say)
    write_rig(out, cal.rig)
    if args.json:
        print(json.dumps(cal.rig.to_json(), indent=2))
        return
    for line in cal.sync.problems():
        print(f"  sync: {line}")
    print(f"wrote {out}: {len(cal.rig.cameras)} cameras; board views shared: "
          + ", ".join(f"{a}-{b} {v}" for (a, b), v in cal.shared_views.items()))  # fmt: skip
    print(f"  {'camera':<14} {'board views':>11} {'reprojection':>13} {'ICP moved':>18}")
    for c in cal.rig.cameras:
        deg, mm = cal.icp_moved[c.name]
        print(f"  {c.name:<14} {cal.board_views[c.name]:>11} {cal.reprojection_px[c.name]:>10.3f} px "
              f"{deg:>7.3f} deg {mm:>5.2f} mm")  # fmt: skip
    print("  pairwise point-to-plane residual of the static scenes (within 1 cm):")
    for r in cal.icp:
        print(f"    {r.cameras[0]}-{r.cameras[1]}: {r.rms_mm:.2f} mm over {r.points} points")


def cmd_fuse(args: argparse.Namespace) -> None:
    from goatlab.capture.fuse_recordings import FuseConfig, fuse_recordings
    from goatlab.capture.rig import read_rig

    paths = _recording_paths(args.recordings)
    rig = read_rig(args.rig)
    out = check_output_folder(args.out)
    cfg = FuseConfig(background=args.background, every=args.every, tolerance_s=args.sync_tolerance_ms / 1000)
    res = fuse_recordings(paths, rig, out, cfg, rig_path=str(args.rig), progress=not args.json)
    summary = {"format": "goatlab.fuse/1", "out": str(out), "written": res.written, "already_done": res.skipped,
               "empty_captures": res.empty, "left_out": res.left_out, "sync": res.sync.to_json()}  # fmt: skip
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    for line in res.sync.problems():
        print(f"  sync: {line}")
    print(f"{len(res.sync.captures)} synchronised captures: {len(res.written)} scans written, "
          f"{len(res.skipped)} already done, {res.empty} without a goat; dataset {out}")  # fmt: skip


def cmd_ui(args: argparse.Namespace) -> None:
    from importlib.metadata import entry_points

    # Apps are found through entry points (pyproject's "goatlab.apps"): the library never imports
    # goatlab.ui. Each entry point is a function with typed arguments, run through tyro.
    apps = {ep.name: ep for ep in entry_points(group="goatlab.apps")}
    if args.app is None:
        print("goatlab ui APP [--help] ...; apps: " + ", ".join(sorted(apps)))
        return
    if args.app not in apps:
        raise GoatlabInputError(f"unknown app {args.app!r} (apps: {', '.join(sorted(apps))})")
    try:
        app_main = apps[args.app].load()
    except ModuleNotFoundError as e:
        raise GoatlabInputError(f"app {args.app!r} is not part of this installation ({e.name} is missing)") from None
    import tyro

    tyro.cli(app_main, args=args.args, prog=f"goatlab ui {args.app}")


# ---- herd records -----------------------------------------------------------------------------------


def _add_herd_options(p: argparse.ArgumentParser) -> None:
    """``--herd DB`` and the goat's ID (typed, a file-name pattern, an ear-tag list) on a measuring command."""
    g = p.add_argument_group("herd records (each measurement also goes into the herd's SQLite file)")
    g.add_argument("--herd", metavar="DB", help="the herd file (.sqlite, .sqlite3 or .db; made when new)")
    g.add_argument("--goat", metavar="ID", help="the goat's ID")
    g.add_argument("--goat-pattern", metavar="REGEX",
                   help="find the goat's ID (its group 'goat', else its first group, else the match) in the source's path")
    g.add_argument("--ear-tags", metavar="CSV", help="ear_tag,goat_id[,birth_date] list: the goat whose ear tag is "
                   "in the source's path (or the tag --goat-pattern finds)")  # fmt: skip
    g.add_argument("--date", help="when the goat was measured (YYYY-MM-DD or ISO 8601; default: now)")


@dataclasses.dataclass
class _HerdTarget:
    """Where and how a measuring command records: the herd file, the goat rule, the date, the goats found."""

    path: Path
    rule: GoatIdRule
    when: str | None
    goats: dict[str, GoatInfo]  # source -> its goat


def _herd_target(args: argparse.Namespace, sources: Sequence[str] = (), batch: bool = False) -> _HerdTarget | None:
    """The herd options checked before any work: None without ``--herd``; else the file, the goat rule
    and the date, with the goat of each of ``sources`` resolved (a source naming no goat is refused now)."""
    from goatlab.herd import GoatIdRule, HerdDB, parse_when, read_ear_tags
    from goatlab.herd.records import HERD_SUFFIXES

    named = [o for o, v in (("--goat", args.goat), ("--goat-pattern", args.goat_pattern),
                            ("--ear-tags", args.ear_tags), ("--date", args.date)) if v is not None]  # fmt: skip
    if args.herd is None:
        if named:
            raise GoatlabInputError(f"{named[0]} is for the herd file: give --herd DB too")
        return None
    path = check_output_file(args.herd, HERD_SUFFIXES)
    if path.exists() and path.stat().st_size:
        HerdDB(path, create=False).close()  # a file that is not a herd is refused before any work
    tags = read_ear_tags(args.ear_tags) if args.ear_tags else None
    with naming(path):
        rule = GoatIdRule(args.goat, args.goat_pattern, tags)
    if batch and not rule.per_source:
        raise GoatlabInputError(f"{path}: a dataset holds many goats: name each by --goat-pattern or --ear-tags, "
                                "not one --goat")  # fmt: skip
    goats = {str(s): rule.info_for(s) for s in sources}
    return _HerdTarget(path, rule, parse_when(args.date) if args.date else None, goats)


def _recorded(target: _HerdTarget, result: str) -> bool:
    """Whether the herd file holds a record of the fit folder ``result`` already."""
    from goatlab.herd import HerdDB

    if not target.path.exists() or not target.path.stat().st_size:
        return False
    with HerdDB(target.path, create=False) as db:
        return db.has_result(result)


def _record(target: _HerdTarget, source: str, command: str, quiet: bool, fit_dir: str | None = None,
            measurements=None, quality=None) -> None:  # fmt: skip
    """Add one measurement to the herd file (its own transaction): a fit folder's, or ``measurements``
    of a mesh (with the fit's ``quality`` when the mesh is a fit's)."""
    from goatlab.herd import HerdDB, HerdRecord
    from goatlab.herd.fits import record_from_fit_dir

    info = target.goats.get(str(source)) or target.rule.info_for(source)
    if fit_dir is not None:
        record = record_from_fit_dir(fit_dir, info.goat_id, str(source), command, target.when)
    else:
        record = HerdRecord.from_fit(info.goat_id, str(source), command, measurements, None, quality, target.when)
    with HerdDB(target.path) as db:
        if info.ear_tag is not None:
            db.set_goat(info)
        number = db.add(record)
    if not quiet:
        print(f"recorded in {target.path}: goat {record.goat_id}, {record.measured_at[:10]}, "
              f"quality {record.quality} (record {number})")  # fmt: skip


def cmd_herd_report(args: argparse.Namespace) -> None:
    from goatlab.herd import HerdDB
    from goatlab.herd.report import growth_chart

    out = check_output_file(args.out, (".png",))
    with HerdDB(args.db, create=False) as db:
        records = db.records(args.goat)
        if not records:
            known = db.goats()
            raise GoatlabInputError(f"{args.db}: no records of goat {args.goat!r} (goats: {', '.join(known[:8]) or 'none'}"
                                    f"{' ...' if len(known) > 8 else ''})")  # fmt: skip
        goat = db.goat(args.goat)
    if args.born:
        import datetime

        try:
            datetime.date.fromisoformat(args.born)
        except ValueError:
            raise GoatlabInputError(f"--born {args.born!r}: expected YYYY-MM-DD") from None
        goat = dataclasses.replace(goat, birth_date=args.born)
    growth_chart(records, goat, out)
    print(f"wrote {out}: {len(records)} measurements of goat {args.goat}")


def cmd_herd_export(args: argparse.Namespace) -> None:
    from goatlab.herd import HerdDB
    from goatlab.herd.export import export_csv

    out = check_output_file(args.csv, (".csv",))
    with HerdDB(args.db, create=False) as db:
        _, n = export_csv(db, out, args.goat)
    print(f"wrote {out}: {n} records")


def _add_herd_commands(sub: argparse._SubParsersAction) -> None:
    """``goatlab herd report|export``."""
    p = sub.add_parser("herd", help="a herd's measurements over time: growth charts and CSV (see --herd on measure, "
                       "register, fit-rgbd)")  # fmt: skip
    herd = p.add_subparsers(dest="herd_command", required=True)
    q = herd.add_parser("report", help="growth charts of one goat, each measure with the breed's reference range")
    q.add_argument("db", help="the herd file")
    q.add_argument("--goat", required=True, help="the goat's ID")
    q.add_argument("--out", required=True, help="the PNG to write")
    q.add_argument("--born", help="the goat's birth date (YYYY-MM-DD), if the herd file has none (from --ear-tags)")
    q.set_defaults(func=cmd_herd_report)
    q = herd.add_parser("export", help="the records as CSV")
    q.add_argument("db", help="the herd file")
    q.add_argument("--csv", required=True, metavar="OUT.csv", help="the CSV file to write")
    q.add_argument("--goat", help="one goat's records only")
    q.set_defaults(func=cmd_herd_export)


# ---- landmark exchange, review and the dataset table ---------------------------------------------


def _landmarks_of(source: str, annotator: str | None):
    """The landmark set named on the command line: a scan's (its own, or ``annotator``'s), or a file."""
    from goatlab.annotate.annotators import load_annotator_set
    from goatlab.io.landmarks import read_landmark_file
    from goatlab.io.meshes import POINT_SUFFIXES

    p = Path(source)
    if p.suffix.lower() in POINT_SUFFIXES:
        if not p.is_file():
            raise GoatlabInputError(f"{p}: no such scan")
        return load_annotator_set(p, annotator)
    if annotator is not None:
        raise GoatlabInputError(f"{p}: --annotator picks a set of a scan; give the scan, not a landmark file")
    return read_landmark_file(p)


def cmd_landmarks_export(args: argparse.Namespace) -> None:
    from goatlab.io.landmark_formats import FORMAT_SUFFIXES, landmark_format_of, write_landmarks_any

    out = check_output_file(args.out)
    fmt = landmark_format_of(out)
    if args.format and args.format != fmt:
        raise GoatlabInputError(f"{out}: a {args.format} file ends in {FORMAT_SUFFIXES[args.format]}")
    if out.resolve() == Path(args.source).resolve():
        raise GoatlabInputError(f"{out}: refusing to overwrite an input file")
    landmarks = _landmarks_of(args.source, args.annotator)
    write_landmarks_any(out, landmarks, fmt, units=args.units, coordinate_system=args.coordinate_system)
    placed = sum(lm.is_placed for lm in landmarks)
    print(f"wrote {out}: {len(landmarks)} landmarks ({placed} with a position) as {fmt}")


def cmd_landmarks_import(args: argparse.Namespace) -> None:
    import dataclasses

    from goatlab.annotate.dataset import check_annotator_name
    from goatlab.annotate.scan import check_on_scan, load_scan
    from goatlab.io.landmarks import read_landmark_file, write_landmarks

    out = check_output_file(args.out, (".json",))
    if out.name.endswith(".mrk.json"):
        raise GoatlabInputError(f"{out}: the import writes goatlab JSON (.landmarks.json), not a Slicer file")
    inputs = [Path(args.file)] + ([Path(args.scan)] if args.scan else [])
    if any(out.resolve() == i.resolve() for i in inputs):
        raise GoatlabInputError(f"{out}: refusing to overwrite an input file")
    if args.annotator is not None:
        check_annotator_name(args.annotator)
    landmarks = read_landmark_file(args.file)
    units = "m"
    if args.scan:
        scan = load_scan(args.scan)
        check_on_scan(scan, landmarks, args.file)
        landmarks, units = dataclasses.replace(landmarks, scan=scan.path.name), scan.units
    if args.annotator is not None:
        landmarks = dataclasses.replace(landmarks, annotator=args.annotator)
    write_landmarks(out, landmarks.in_units(units))
    print(f"wrote {out}: {len(landmarks)} landmarks from {args.file}" + (f", checked on {args.scan}" if args.scan else ""))


def cmd_landmarks_sign_off(args: argparse.Namespace) -> None:
    from goatlab.annotate.review import sign_off

    signed = sign_off(args.landmarks, args.reviewer)
    print(f"{args.landmarks}: signed off by {signed.review.by} at {signed.review.at}")


def cmd_table(args: argparse.Namespace) -> None:
    from goatlab.annotate.table import dataset_rows, write_table

    out = check_output_file(args.out, (".csv",))
    rows, skipped = dataset_rows(args.dataset, args.fits)
    if not rows:
        raise GoatlabInputError(f"{args.dataset}: no scan has a landmark set yet (nothing to tabulate)")
    write_table(out, rows)
    measured = sum(bool(r.measured_from) for r in rows)
    print(f"wrote {out}: {len(rows)} landmark sets of {len({r.scan for r in rows})} scans"
          + (f", {measured} with a fit's measurements" if args.fits else ""))  # fmt: skip
    for s in skipped:
        print(f"  skipped: {s}")


def cmd_agreement(args: argparse.Namespace) -> None:
    from goatlab.annotate.agreement import agreement, dataset_sets, format_report

    if args.outlier_mm <= 0 or args.outlier_factor <= 0:
        raise GoatlabInputError("--outlier-mm and --outlier-factor must be positive")
    sets, skipped = dataset_sets(args.dataset)
    with naming(args.dataset):
        report = agreement(sets, args.outlier_mm, args.outlier_factor, skipped=skipped)
    print(json.dumps(report.to_json_dict(), indent=1) if args.json else format_report(report))


def _add_landmark_commands(sub: argparse._SubParsersAction) -> None:
    """``goatlab landmarks export|import|sign-off`` and ``goatlab table``."""
    from goatlab.io.landmark_formats import LANDMARK_FORMATS

    p = sub.add_parser("landmarks", help="export, import and sign off landmark sets (Slicer .mrk.json, CSV, .pp, JSON)")
    lm = p.add_subparsers(dest="landmarks_command", required=True)
    q = lm.add_parser("export", help="write a scan's landmarks (or a landmark file) as .mrk.json, .csv, .pp or JSON")
    q.add_argument("source", help="a scan (its <stem>.landmarks.json, or --annotator's set) or a landmark file")
    q.add_argument("--out", required=True, help="the file to write: .mrk.json (3D Slicer), .csv, .pp or .landmarks.json")
    q.add_argument("--format", choices=LANDMARK_FORMATS, help="check that --out is of this format (default: by its name)")
    q.add_argument("--annotator", help="export this annotator's own set of the scan")
    q.add_argument("--units", choices=["mm", "m"], default="mm", help="units of CSV, .pp and JSON (.mrk.json is mm)")
    q.add_argument("--coordinate-system", choices=["LPS", "RAS"], default="LPS",
                   help="Slicer's frame for .mrk.json: LPS (default) puts the points on the scan as Slicer reads a "
                   "mesh file; RAS negates x and y")  # fmt: skip
    q.set_defaults(func=cmd_landmarks_export)
    q = lm.add_parser("import", help="read a .mrk.json, .csv, .pp or JSON landmark file into goatlab JSON")
    q.add_argument("file", help="the landmark file (.mrk.json, .csv, .pp in metres, .landmarks.json)")
    q.add_argument("--out", required=True, help="the .landmarks.json to write (an existing one is kept as .prev.json)")
    q.add_argument("--scan", help="check that the points lie on this scan, name it in the file and write its units")
    q.add_argument("--annotator", help="record this annotator as the set's owner")
    q.set_defaults(func=cmd_landmarks_import)
    q = lm.add_parser("sign-off", help="record a reviewer's sign-off (who, now) of a finished landmark set")
    q.add_argument("landmarks", help="the .landmarks.json (a scan's own, or <stem>.annotators/<name>.landmarks.json)")
    q.add_argument("--reviewer", required=True, help="the reviewer's name")
    q.set_defaults(func=cmd_landmarks_sign_off)

    p = sub.add_parser("table", help="one CSV of a dataset's landmark sets (every annotator's) and measurements")
    p.add_argument("dataset", help="a dataset or folder of scans")
    p.add_argument("--out", required=True, help="the CSV to write")
    p.add_argument("--fits", help="the scans' registrations (register DATASET --out FITS): their six measurements")
    p.set_defaults(func=cmd_table)

    from goatlab.annotate.agreement import DEFAULT_OUTLIER_FACTOR, DEFAULT_OUTLIER_MM

    p = sub.add_parser("agreement", help="inter-annotator distance per landmark (mean, 95th percentile, mm) and outliers")
    p.add_argument("dataset", help="a dataset or folder of scans (each annotator's set in <scan stem>.annotators/)")
    p.add_argument("--outlier-mm", type=float, default=DEFAULT_OUTLIER_MM,
                   help="a position is an outlier farther than this from its scan's median position ...")
    p.add_argument("--outlier-factor", type=float, default=DEFAULT_OUTLIER_FACTOR,
                   help="... and farther than this times the landmark's median deviation over the dataset")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_agreement)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``goatlab`` command."""
    ap = _Parser(prog="goatlab", description="3D body measurement of dairy goats.")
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
    _add_herd_options(p)
    p.set_defaults(func=cmd_measure)

    p = sub.add_parser("synth", help="synthetic goats captured by a simulated eight-camera Azure Kinect corridor")
    p.add_argument("out", help="output folder (new or empty)")
    p.add_argument("--goats", type=_at_least(1), default=3, help="number of goats")
    p.add_argument("--seed", type=_at_least(0), default=0, help="random seed: the same seed gives the same data")
    p.add_argument("--frames", type=_at_least(1), default=2, help="frames per pose category")
    p.add_argument("--views", type=int, default=8, help="cameras (1-8; camera 0 looks down)")
    p.add_argument("--categories", nargs="+", help="pose categories to make (default: all five)")
    p.add_argument("--no-fusion", action="store_true", help="skip the fused scan (views and ground truth only)")
    p.add_argument("--mkv", action="store_true", help="also write Azure Kinect recordings of the session (one fixed "
                   "rig): OUT/recordings/<camera>.mkv and the ChArUco board sequence OUT/recordings/calibration/<camera>.mkv")
    p.add_argument("--board-poses", type=_at_least(2), default=48, help="captures of the board sequence (with --mkv)")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_synth)

    _add_capture_commands(sub)

    p = sub.add_parser("synth-view", help="a synthetic single-camera sequence: frame folders with ground truth")
    p.add_argument("out", help="output folder (new or empty)")
    p.add_argument("--frames", type=_at_least(1), default=10, help="frames (30 per motion cycle, as a 30 fps camera)")
    p.add_argument("--seed", type=_at_least(0), default=0, help="random seed: the same seed gives the same frames")
    p.add_argument("--category", default="walking", help="pose category")
    p.add_argument("--view", default="side", help="side or oblique")
    p.add_argument("--no-meshes", action="store_true", help="leave the true meshes out of gt/ (measurements only)")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.set_defaults(func=cmd_synth_view)

    p = sub.add_parser("template", help="rebuild the rigged template model from code (bit-for-bit per seed)")
    p.add_argument("--out", required=True, help="model .npz to write (the previous one is kept as .prev.npz)")
    p.add_argument("--seed", type=_at_least(0), default=0, help="seed of the herd behind the shape space")
    p.add_argument("--herd", type=_at_least(2), default=120, help="does sampled for the shape space")
    p.set_defaults(func=cmd_template)

    p = sub.add_parser("register", help="fit the model to a fused scan from its landmarks, or to every scan of a dataset")
    p.add_argument("scan", help="a scan file, or a dataset folder (synthetic layout, or scans with <stem>.landmarks.json)")
    p.add_argument("--landmarks", help="the scan's landmarks (.landmarks.json or .pp; default: beside the scan)")
    p.add_argument("--out", required=True, help="fit folder (a scan) or the folder of fit folders (a dataset)")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--split", choices=["train", "test"], help="a dataset's split only")
    p.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786); default: a local cluster")
    p.add_argument("--workers", type=_at_least(1), help="local worker processes (default: the machine's cores)")
    p.add_argument("--stages", metavar="FILE",
                   help="a stage file (JSON {\"format\": \"goatlab.stages/1\", \"stages\": [...]}, each stage as in "
                   "goatlab/fit/stages.py) run in its order instead of the default landmarks, pose, shape, detail; "
                   "fit.json records the stages run with their loss per iteration")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the fit (or the batch summary) as JSON")
    _add_herd_options(p)
    p.set_defaults(func=cmd_register)

    p = sub.add_parser("fit-rgbd", help="fit the model to one RGBD frame, a folder of frames or a .mkv recording; measure")
    p.add_argument("source", help="a frame folder, a folder of frame folders, a synthetic frame (views/), a .mkv, "
                   "kinect[:DEVICE] (a live Azure Kinect; needs pyk4a) or synthetic (a rendered walk)")
    p.add_argument("--out", required=True, help="the fit folder to write")
    p.add_argument("--keypoints", help="2D keypoints (keypoints.json) of a single frame")
    p.add_argument("--detector", help="a keypoint detector plugin, NAME[:MODEL_FILE] (e.g. onnx:goat.onnx)")
    p.add_argument("--max-frames", type=_at_least(1), help="fit at most this many frames of a sequence")
    p.add_argument("--keep-failed", action="store_true",
                   help="write a single frame's fit folder even when the fit failed (for inspection)")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--stages", metavar="FILE",
                   help="a stage file (goatlab.stages/1, as for register): a stage named \"track\" replaces the "
                   "tracking stage of a sequence's warm-started frames; the others, two at least and in their order, "
                   "replace the cold fit's place, pose, shape (the first places the goat); what the "
                   "file does not give keeps its default")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the measurements as JSON")
    _add_herd_options(p)
    p.set_defaults(func=cmd_fit_rgbd)

    p = sub.add_parser("shape-space", help="learn a shape space (PCA) from fits' rest meshes into a new model file")
    p.add_argument("fit_dirs", nargs="+", help="fit folders, or folders searched for them")
    p.add_argument("--out", required=True, help="model .npz to write (also <stem>.report.json beside it)")
    p.add_argument("--components", type=_at_least(1), default=48, help="at most this many components (and goats - 1)")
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

    p = sub.add_parser("ui", help="the browser apps (annotate, rig, ...; `goatlab ui APP --help`), on 127.0.0.1")
    p.add_argument("app", nargs="?", help="the app (annotate, rig, ...)")
    p.add_argument("args", nargs=argparse.REMAINDER, help="the app's own arguments")
    p.set_defaults(func=cmd_ui)
    _add_landmark_commands(sub)
    _add_herd_commands(sub)
    return ap


def _add_capture_commands(sub) -> None:
    """``calibrate`` and ``fuse``: real (or synthetic) multi-Kinect recordings to a rig and scans."""
    p = sub.add_parser("calibrate", help="calibrate a multi-Kinect rig from recordings of a ChArUco board (one .mkv per camera)")
    p.add_argument("recordings", nargs="+", help="the board recordings, one per camera, named <camera>.mkv")
    p.add_argument("--out", required=True, help="the rig file to write (rig.json)")
    p.add_argument("--board-squares", type=_at_least(3), nargs=2, default=[5, 7], metavar=("COLUMNS", "ROWS"),
                   help="the board's squares (default 5 7)")
    p.add_argument("--square-mm", type=float, default=100.0, help="side of a square, mm (default 100)")
    p.add_argument("--marker-mm", type=float, default=75.0, help="side of a marker, mm (default 75)")
    p.add_argument("--board-dictionary", default="DICT_4X4_50", help="OpenCV ArUco dictionary (default DICT_4X4_50)")
    p.add_argument("--sync-tolerance-ms", type=float, default=5.0, help="frames of one capture lie this close (ms)")
    p.add_argument("--no-icp", action="store_true", help="the board alone, no ICP refinement on the static scene")
    p.add_argument("--json", action="store_true", help="print the rig file")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("fuse", help="fuse a calibrated rig's recordings into scans (the synth dataset layout); resumable")
    p.add_argument("recordings", nargs="+", help="the recordings, one per camera, named <camera>.mkv as in the rig")
    p.add_argument("--rig", required=True, help="the rig file of goatlab calibrate")
    p.add_argument("--out", required=True, help="the dataset folder (a second run skips the captures already fused)")
    p.add_argument("--background", type=_at_least(1), default=4,
                   help="the first captures show the empty corridor: the static background (default 4)")
    p.add_argument("--every", type=_at_least(1), default=1, help="fuse every n-th capture")
    p.add_argument("--sync-tolerance-ms", type=float, default=5.0, help="frames of one capture lie this close (ms)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_fuse)


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status.

    A refusal is the only line on stderr. goatlab's own warnings are printed after a command that
    succeeded; third-party warnings and log lines only with ``--verbose``.
    """
    status = _main(argv)
    if argv is None:  # the process's own entry (a test passes its arguments): it exits next
        # The interpreter's last garbage collection walks every object torch and the rest created:
        # about 0.6 s of a 2-core laptop's exit, out of a cold fit-rgbd's 5 s. Frozen objects are
        # skipped; exit handlers still run.
        gc.freeze()
    return status


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    if not args.verbose:  # libraries' log lines (trimesh, dask, ...) stay quiet; goatlab's own do not
        logging.getLogger().setLevel(logging.ERROR)
        logging.getLogger("goatlab").setLevel(logging.WARNING)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            args.func(args)
        except GoatlabInputError as e:
            print(f"goatlab: error: {_one_line(e)}", file=sys.stderr)
            return 2
        except OSError as e:  # the file system refused (permissions, a full disk): the user's to fix
            where = f"{e.filename}: " if e.filename else ""
            print(f"goatlab: error: {where}{_one_line(e.strerror or e)}", file=sys.stderr)
            return 2
    for w in caught:
        if args.verbose or w.category.__module__.startswith("goatlab"):
            print(f"goatlab: warning: {_one_line(w.message)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
