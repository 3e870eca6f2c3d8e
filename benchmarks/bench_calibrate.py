"""Real-capture round trip on the simulated corridor: calibrate a jittered eight-camera rig from its
ChArUco recordings, fuse its goat recordings, and compare with the truth.

Prints, per camera, the rotation (degrees) and translation (mm) errors of the calibrated rig against
the true (jittered) cameras, with the board alone and with the ICP refinement; the world frame's
error (floor tilt and height, the corridor axis); and each fused scan's completeness and mean error
against the true surface (as bench_synth prints them) beside the same recordings fused with the
true cameras, and the dataset's own scan (true cameras and true masks).

Run:  .venv/bin/python benchmarks/bench_calibrate.py [--goats 2] [--board-poses 48] [--seed 5]
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from goatlab.capture.calibrate import calibrate
from goatlab.capture.cameras import read_cameras
from goatlab.capture.fuse_recordings import FuseConfig, fuse_recordings
from goatlab.capture.rig import Rig
from goatlab.eval.metrics import accuracy_stats
from goatlab.eval.rig import rig_errors
from goatlab.io.meshes import load_mesh
from goatlab.model import DEFAULT_MODEL_PATH, load_model
from goatlab.synth.dataset import SynthConfig
from goatlab.synth.recordings import RecordingConfig, write_synth_recordings

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_line, run_with_options  # noqa: E402


def _scans(dataset: Path, session: Path, alignment: np.ndarray) -> list[dict]:
    """Each fused scan of ``dataset`` (moved by ``alignment``) against the true surface of its capture."""
    truth = json.loads((session / "recordings/truth.json").read_text())
    index = json.loads((dataset / "index.json").read_text())
    out = []
    for f in index["frames"]:
        frame = min(truth["captures"], key=lambda c: abs(c["time_s"] - f["time_s"]))["frame"]
        scan = load_mesh(dataset / f["path"] / "scan.ply", units="m")
        scan = trimesh.Trimesh(scan.vertices @ alignment[:3, :3].T + alignment[:3, 3], scan.faces, process=False)
        out.append({"frame": frame, **accuracy_stats(scan, load_mesh(session / frame / "gt/mesh.ply", units="m"))})
    return out


def _summary(stats: list[dict]) -> str:
    comp = 100 * np.mean([s["completeness"] for s in stats])
    return (
        f"completeness {comp:.1f} % (within 10 mm), mean error {np.mean([s['mean_mm'] for s in stats]):.2f} mm, "
        f"p95 {np.mean([s['p95_mm'] for s in stats]):.2f} mm"
    )


def main(goats: int, board_poses: int, seed: int) -> None:
    model = load_model(DEFAULT_MODEL_PATH)
    cfg = SynthConfig(goats=goats, seed=seed, frames=1, views=8, categories=("standing", "walking"))
    with tempfile.TemporaryDirectory() as tmp:
        session = Path(tmp) / "synth"
        t0 = time.perf_counter()
        write_synth_recordings(session, model, cfg, RecordingConfig(board_poses=board_poses))
        t_synth = time.perf_counter() - t0
        truth = read_cameras(session / "recordings/cameras.json")
        board_recs = sorted(map(str, (session / "recordings/calibration").glob("*.mkv")))
        t0 = time.perf_counter()
        board_only = calibrate(board_recs, icp=False)
        t_board = time.perf_counter() - t0
        t0 = time.perf_counter()
        cal = calibrate(board_recs)
        t_cal = time.perf_counter() - t0
        recs = sorted(map(str, (session / "recordings").glob("*.mkv")))
        t0 = time.perf_counter()
        fused = fuse_recordings(recs, cal.rig, Path(tmp) / "fused", FuseConfig(), progress=False)
        t_fuse = (time.perf_counter() - t0) / max(len(fused.written), 1)
        fuse_recordings(recs, Rig(truth, {}, {}), Path(tmp) / "known", FuseConfig(), progress=False)
        errors, errors_board = rig_errors(cal.rig.cameras, truth), rig_errors(board_only.rig.cameras, truth)
        ours = _scans(Path(tmp) / "fused", session, errors.alignment)
        known = _scans(Path(tmp) / "known", session, np.eye(4))
        dataset = [
            {
                "frame": s["frame"],
                **accuracy_stats(
                    load_mesh(session / s["frame"] / "scan.ply", units="m"),
                    load_mesh(session / s["frame"] / "gt/mesh.ply", units="m"),
                ),
            }
            for s in known
        ]

    print(
        f"{machine_line()}; {len(truth)} cameras (jittered rig), {board_poses} board captures, "
        f"{len(known)} goat captures of {goats} goats"
    )
    print(
        f"synth --mkv {t_synth:.0f} s; calibrate {t_cal:.0f} s ({t_board:.0f} s without ICP); "
        f"fuse {t_fuse:.1f} s per capture"
    )
    print(f"  {'camera':<12} {'board views':>11} {'reproj px':>9} | {'board only':^19} | {'board + ICP':^19}")
    for c in cal.rig.cameras:
        n = c.name
        print(
            f"  {n:<12} {cal.board_views[n]:>11} {cal.reprojection_px[n]:>9.3f} | "
            f"{errors_board.rotation_deg[n]:7.3f} deg {errors_board.translation_mm[n]:5.2f} mm | "
            f"{errors.rotation_deg[n]:7.3f} deg {errors.translation_mm[n]:5.2f} mm"
        )
    for label, e in (("board only", errors_board), ("board + ICP", errors)):
        rot = np.array(list(e.rotation_deg.values()))
        tr = np.array(list(e.translation_mm.values()))
        print(
            f"  {label:<12} mean {rot.mean():.3f} deg, max {rot.max():.3f} deg; "
            f"mean {tr.mean():.2f} mm, max {tr.max():.2f} mm"
        )
    up = errors.alignment[:3, :3] @ [0.0, 0.0, 1.0]
    x = errors.alignment[:3, :3] @ [1.0, 0.0, 0.0]
    print(
        f"world frame: floor tilt {np.degrees(np.arccos(min(up[2], 1.0))):.3f} deg, "
        f"floor height {1e3 * errors.alignment[2, 3]:+.2f} mm, corridor axis {np.degrees(np.arctan2(x[1], x[0])):+.3f} deg, "
        f"origin {1e3 * np.linalg.norm(errors.alignment[:2, 3]):.1f} mm "
        "from the truth's (the fused scans below are moved by this alignment)"
    )
    print(
        "pairwise point-to-plane residuals: "
        + ", ".join(f"{r.cameras[0]}-{r.cameras[1]} {r.rms_mm:.2f}" for r in cal.icp)
        + " mm"
    )
    print(f"fused, calibrated cameras:  {_summary(ours)}")
    print(f"fused, true cameras:        {_summary(known)}")
    print(f"synth's scan (true cameras, true masks): {_summary(dataset)}")
    print(
        json.dumps(
            {
                "rotation_deg_max": round(max(errors.rotation_deg.values()), 4),
                "translation_mm_max": round(max(errors.translation_mm.values()), 3),
                "fused_mean_mm": round(float(np.mean([s["mean_mm"] for s in ours])), 3),
                "known_mean_mm": round(float(np.mean([s["mean_mm"] for s in known])), 3),
                "fused_completeness": round(float(np.mean([s["completeness"] for s in ours])), 4),
                "known_completeness": round(float(np.mean([s["completeness"] for s in known])), 4),
            }
        )
    )


if __name__ == "__main__":
    run_with_options(main, __doc__, goats=2, board_poses=48, seed=5)
