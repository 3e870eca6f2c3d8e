"""``goatlab synth``, ``calibrate``, ``fuse`` and ``synth-view``: synthetic captures, and real (or synthetic)
multi-Kinect recordings to a rig and scans."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

from goatlab.cli.shared import at_least, model_data
from goatlab.io.errors import GoatlabInputError
from goatlab.io.paths import check_output_file, check_output_folder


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

        index, timings = write_synth_recordings(out, model_data(args.model), cfg, RecordingConfig(board_poses=args.board_poses))
    else:
        index, timings = write_dataset(out, model_data(args.model), cfg)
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
    dirs = write_sequence(out, model_data(args.model), args.frames, args.seed, args.category, args.view,
                          meshes=not args.no_meshes, travel_m=args.travel)  # fmt: skip
    print(f"wrote {len(dirs)} frame folders under {out}")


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

    if args.window < 1:
        raise GoatlabInputError(f"--window must be at least 1 (captures fused into one scan), got {args.window}")
    if args.stride < 1:
        raise GoatlabInputError(f"--stride must be at least 1 (every capture fused), got {args.stride}")
    paths = _recording_paths(args.recordings)
    rig = read_rig(args.rig)
    out = check_output_folder(args.out)
    cfg = FuseConfig(background=args.background, every=args.every, tolerance_s=args.sync_tolerance_ms / 1000)
    res = fuse_recordings(paths, rig, out, cfg, rig_path=str(args.rig), progress=not args.json)
    summary = {"format": "goatlab.fuse/1", "out": str(out), "written": res.written, "already_done": res.skipped,
               "empty_captures": res.empty, "left_out": res.left_out, "sync": res.sync.to_json()}  # fmt: skip
    if args.window > 1:
        summary["windows"] = _fuse_windows(out, args)
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    for line in res.sync.problems():
        print(f"  sync: {line}")
    print(f"{len(res.sync.captures)} synchronised captures: {len(res.written)} scans written, "
          f"{len(res.skipped)} already done, {res.empty} without a goat; dataset {out}")  # fmt: skip
    if args.window > 1:
        every = f" (stride {args.stride})" if args.stride > 1 else ""
        print(f"{len(summary['windows'])} windows of {args.window} captures{every} fused through the goat model "
              f"(<pass>/window_<first>-<last>/scan.ply)")  # fmt: skip


def _fuse_windows(out: Path, args: argparse.Namespace) -> list[dict]:
    """The dataset's passes fused ``--window`` captures at a time (:mod:`goatlab.fit.window_dataset`)."""
    from goatlab.fit.rgbd import FrameFitter
    from goatlab.fit.window_dataset import dataset_windows, fuse_dataset_windows
    from goatlab.fit.window_fusion import WindowConfig
    from goatlab.model import GoatModel

    dataset_windows(out, args.window, args.stride)  # refused before the model loads
    say = None if args.json else (lambda line: print(line, flush=True))
    fitter = FrameFitter(GoatModel(model_data(args.model)))
    return fuse_dataset_windows(out, args.window, fitter, WindowConfig(stride=args.stride), say=say)


def add_commands(sub: argparse._SubParsersAction) -> None:
    """``goatlab synth``, ``calibrate``, ``fuse`` and ``synth-view``."""
    p = sub.add_parser("synth", help="synthetic goats captured by a simulated eight-camera Azure Kinect corridor")
    p.add_argument("out", help="output folder (new or empty)")
    p.add_argument("--goats", type=at_least(1), default=3, help="number of goats")
    p.add_argument("--seed", type=at_least(0), default=0, help="random seed: the same seed gives the same data")
    p.add_argument("--frames", type=at_least(1), default=2, help="frames per pose category")
    p.add_argument("--views", type=int, default=8, help="cameras (1-8; camera 0 looks down)")
    p.add_argument("--categories", nargs="+", help="pose categories to make (default: all five)")
    p.add_argument("--no-fusion", action="store_true", help="skip the fused scan (views and ground truth only)")
    p.add_argument("--mkv", action="store_true", help="also write Azure Kinect recordings of the session (one fixed "
                   "rig): OUT/recordings/<camera>.mkv and the ChArUco board sequence OUT/recordings/calibration/<camera>.mkv")
    p.add_argument("--board-poses", type=at_least(2), default=48, help="captures of the board sequence (with --mkv)")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("calibrate", help="calibrate a multi-Kinect rig from recordings of a ChArUco board (one .mkv per camera)")
    p.add_argument("recordings", nargs="+", help="the board recordings, one per camera, named <camera>.mkv")
    p.add_argument("--out", required=True, help="the rig file to write (rig.json)")
    p.add_argument("--board-squares", type=at_least(3), nargs=2, default=[5, 7], metavar=("COLUMNS", "ROWS"),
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
    p.add_argument("--background", type=at_least(1), default=4,
                   help="the first captures show the empty corridor: the static background (default 4)")
    p.add_argument("--every", type=at_least(1), default=1, help="fuse every n-th capture")
    p.add_argument("--window", type=int, default=1, metavar="N",
                   help="also fuse N consecutive captures of a pass into one scan through the fitted goat model "
                        "(<pass>/window_<first>-<last>/; default 1: each capture alone)")
    p.add_argument("--stride", type=int, default=1, metavar="S",
                   help="with --window: fuse every S-th capture of a window spanning (N-1)*S+1, the ones between "
                        "fitted (tracked) but not fused; the goat shows more of herself (default 1)")
    p.add_argument("--model", help="model .npz for --window (default: the shipped one)")
    p.add_argument("--sync-tolerance-ms", type=float, default=5.0, help="frames of one capture lie this close (ms)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_fuse)

    p = sub.add_parser("synth-view", help="a synthetic single-camera sequence: frame folders with ground truth")
    p.add_argument("out", help="output folder (new or empty)")
    p.add_argument("--frames", type=at_least(1), default=10, help="frames (30 per motion cycle, as a 30 fps camera)")
    p.add_argument("--seed", type=at_least(0), default=0, help="random seed: the same seed gives the same frames")
    p.add_argument("--category", default="walking", help="pose category")
    p.add_argument("--view", default="side", help="side or oblique")
    p.add_argument("--no-meshes", action="store_true", help="leave the true meshes out of gt/ (measurements only)")
    p.add_argument("--travel", type=float, default=None, metavar="M",
                   help="walking: cross M metres of the corridor over all the frames, a gait cycle a second "
                        "(default: the first frames of a 0.4 m walk)")
    p.add_argument("--model", help="model .npz (default: the shipped one)")
    p.set_defaults(func=cmd_synth_view)
