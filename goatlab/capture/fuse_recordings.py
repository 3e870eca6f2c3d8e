"""Fuse synchronised captures of a calibrated rig's recordings into scans, in the synthetic dataset's layout.

For each synchronised capture (:mod:`goatlab.capture.sync`; every ``every``-th after the background):

1. **Background**: each camera's static scene is the median depth of the first
   :attr:`FuseConfig.background` captures, which show the empty corridor
   (:mod:`goatlab.capture.background`).
2. **Segmentation in 3D**: a reading is kept when it lies clearly in front of the camera's
   background (fences, walls and floor are background) and above the floor plane (world z >
   :attr:`FuseConfig.floor_clearance_m`); the kept readings of all cameras, in the world, are
   voxelised (2 cm) and the largest blob (26-connected after growing by a voxel) is the goat. A
   capture whose blob has fewer than :attr:`FuseConfig.min_points` readings, or is under 0.3 m
   tall, is empty and skipped.
3. **Fusion**: the masked views go through :func:`goatlab.capture.fusion.fuse_depth_views`
   (Open3D's TSDF, as ``goatlab synth`` fuses).

Output, as ``goatlab synth`` writes it (so ``ui annotate``, ``register DATASET`` and the studio open
it): ``OUT/<pass>/<capture>/scan.ply``, ``views/<camera>/`` (depth, registered colour, mask,
intrinsics), ``cameras.json`` (the rig's cameras that saw it) and ``OUT/index.json``
(``goatlab.synth-index/1``, with ``source`` and the sync report). A pass is a run of captures without
a pause of more than :data:`PASS_GAP_S`; a capture is named by its index among the synchronised
captures, so the names do not depend on which captures held a goat. Each capture's folder is
written under a hidden name and renamed when complete: a second run skips the finished captures
and redoes an interrupted one.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
from scipy import ndimage
from tqdm import tqdm

from goatlab import tolerances as tol
from goatlab.capture.background import foreground, median_depth
from goatlab.capture.calibrate import camera_names
from goatlab.capture.cameras import Camera, write_cameras
from goatlab.capture.frames import write_frame
from goatlab.capture.fusion import fuse_depth_views
from goatlab.capture.recording import RecordedFrame, Recording, open_recording
from goatlab.capture.rig import Rig
from goatlab.capture.sync import DEFAULT_TOLERANCE_S, SyncedCapture, SyncReport, synchronise
from goatlab.io.atomic import atomic_write_text
from goatlab.io.errors import GoatlabInputError
from goatlab.io.meshes import save_mesh

INDEX_FORMAT = "goatlab.synth-index/1"
PASS_GAP_S = 0.5
_VOXEL_M = 0.02
_TMP = ".partial-"


class FuseWarning(UserWarning):
    """A camera left out of the fusion (no recording, or out of sync)."""


@dataclasses.dataclass(frozen=True)
class FuseConfig:
    """How recordings become scans (see the module docstring).

    Attributes:
        background: the first captures that show the empty corridor.
        every: fuse every n-th capture after them.
        tolerance_s: timestamp matching tolerance.
        floor_clearance_m: readings this close to the floor are floor.
        min_points: a goat has at least this many readings (all cameras together).
        voxel_m: TSDF voxel.
    """

    background: int = 4
    every: int = 1
    tolerance_s: float = DEFAULT_TOLERANCE_S
    floor_clearance_m: float = 0.02
    min_points: int = 3000
    voxel_m: float = 0.004


@dataclasses.dataclass
class FuseResult:
    """What :func:`fuse_recordings` did: frames written now, already there, captures without a goat,
    cameras left out (with why), and the sync report."""

    written: list[str]
    skipped: list[str]
    empty: int
    left_out: dict[str, str]
    sync: SyncReport


def _frames(rec: Recording, wanted: Sequence[int]) -> Iterator[RecordedFrame]:
    """The recording's frames at the increasing indices ``wanted``, from one pass over the file."""
    it = iter(rec)
    for i in wanted:
        frame = next(it)
        while frame.index < i:
            frame = next(it)
        yield frame


def segment_goat(
    frames: dict[str, RecordedFrame], cameras: dict[str, Camera], backgrounds: dict[str, np.ndarray], cfg: FuseConfig
) -> dict[str, np.ndarray] | None:
    """Per camera the (H, W) bool mask of the goat's readings, or None when the capture holds no goat."""
    points, owners = [], []
    for n, f in frames.items():
        fg = foreground(f.frame.depth, backgrounds[n])
        rows, cols = np.nonzero(fg)
        pose = cameras[n].camera_to_world
        world = f.frame.intrinsics.unproject(f.frame.depth * 1e-3, fg) @ pose[:3, :3].T + pose[:3, 3]
        above = world[:, 2] > cfg.floor_clearance_m
        points.append(world[above])
        owners.append((n, rows[above], cols[above]))
    allpts = np.concatenate(points) if points else np.empty((0, 3))
    if len(allpts) < cfg.min_points:
        return None
    cell = np.floor(allpts / _VOXEL_M).astype(np.int64)
    lo = cell.min(axis=0)
    cell -= lo
    grid = np.zeros(cell.max(axis=0) + 1, dtype=bool)
    grid[tuple(cell.T)] = True
    # Grown by one voxel first: the parts of the goat seen between the fence rails, by one camera
    # only, join the body across gaps of up to two voxels, wherever the grid's cells fall.
    labels, count = ndimage.label(ndimage.binary_dilation(grid, np.ones((3, 3, 3))), structure=np.ones((3, 3, 3)))
    point_label = labels[tuple(cell.T)]
    sizes = np.bincount(point_label, minlength=count + 1)
    sizes[0] = 0
    best = int(np.argmax(sizes))
    goat = point_label == best
    if sizes[best] < cfg.min_points or np.ptp(allpts[goat, 2]) < 0.3:
        return None
    masks, start = {}, 0
    for (n, rows, cols), pts in zip(owners, points):
        mask = np.zeros(frames[n].frame.depth.shape, dtype=bool)
        sel = goat[start : start + len(pts)]
        mask[rows[sel], cols[sel]] = True
        masks[n] = mask
        start += len(pts)
    return masks


def _check_recordings(paths: Sequence[str | os.PathLike], rig: Rig, rig_path: str) -> tuple[list[str], dict[str, str]]:
    names = camera_names(paths)
    for n, p in zip(names, paths):
        if rig.camera(n) is None:
            raise GoatlabInputError(
                f"{p}: camera {n!r} is not in {rig_path} (cameras: "
                f"{', '.join(c.name for c in rig.cameras)}); a camera is named by its file name"
            )
    left_out = {c.name: "no recording given" for c in rig.cameras if c.name not in names}
    return names, left_out


def fuse_recordings(
    paths: Sequence[str | os.PathLike],
    rig: Rig,
    out: str | os.PathLike,
    cfg: FuseConfig = FuseConfig(),
    rig_path: str = "rig.json",
    progress: bool = True,
) -> FuseResult:
    """Fuse the recordings (one per camera of ``rig``) into a dataset under ``out`` (see the module docstring).

    Raises:
        GoatlabInputError: a recording of a camera not in the rig, intrinsics that differ from the
            rig's, no synchronised capture, no background frame of a camera.
    """
    names, left_out = _check_recordings(paths, rig, rig_path)
    root = Path(out)
    recs = {n: open_recording(p) for n, p in zip(names, paths)}
    try:
        cameras = {n: rig.camera(n) for n in names}
        for n, p in zip(names, paths):
            a, b = recs[n].intrinsics, cameras[n].intrinsics
            if not np.allclose(
                [a.width, a.height, a.fx, a.fy, a.cx, a.cy],
                [b.width, b.height, b.fx, b.fy, b.cx, b.cy],
                rtol=0,
                atol=tol.UNIT,
            ):
                raise GoatlabInputError(
                    f"{p}: its intrinsics differ from camera {n!r} of {rig_path} "
                    "(another device, or another depth mode?)"
                )
        sync = synchronise(
            {n: r.timestamps_s for n, r in recs.items()}, cfg.tolerance_s, min_cameras=min(2, len(names))
        )
        for n in names:
            if sync.matched[n] == 0:
                left_out[n] = next(p for p in sync.problems() if p.startswith(f"{n}:")).removeprefix(f"{n}: ")
        for n, why in left_out.items():
            warnings.warn(f"fusing without camera {n}: {why}", FuseWarning, stacklevel=2)
        captures = sync.captures
        if len(captures) <= cfg.background:
            raise GoatlabInputError(
                f"{paths[0]}: {len(captures)} synchronised captures, not more than the "
                f"{cfg.background} background ones (the empty corridor)"
            )
        backgrounds = {}
        for n in names:
            if n in left_out:
                continue
            idx = [c.frames[n] for c in captures[: cfg.background] if n in c.frames]
            if not idx:
                raise GoatlabInputError(
                    f"{recs[n].path}: no frame in the first {cfg.background} captures, which "
                    "should show the empty corridor (start every recorder before the goats come)"
                )
            backgrounds[n] = median_depth([f.frame.depth for f in _frames(recs[n], idx)])
        todo = list(range(cfg.background, len(captures), cfg.every))
        ids = _capture_ids(captures, todo)
        used = [n for n in names if n not in left_out]
        need = {n: [captures[k].frames[n] for k in todo if n in captures[k].frames] for n in used}
        streams = {n: _frames(recs[n], need[n]) for n in used}
        result = FuseResult([], [], 0, left_out, sync)
        for k in tqdm(todo, desc="fusing captures", unit="capture", file=sys.stdout, disable=not progress):
            frames = {n: next(streams[n]) for n in used if n in captures[k].frames}
            rel = ids[k]
            target = root / rel
            if (target / "scan.ply").is_file() and (target / "cameras.json").is_file():
                result.skipped.append(rel)
                continue
            masks = segment_goat(frames, cameras, backgrounds, cfg)
            scan = None
            if masks is not None:
                views = [
                    (f.frame.depth, f.frame.color, f.frame.intrinsics, cameras[n].camera_to_world)
                    for n, f in frames.items()
                ]
                try:
                    scan = fuse_depth_views(views, voxel=cfg.voxel_m, masks=[masks[n] for n in frames])
                except GoatlabInputError:
                    scan = None
            if scan is None:
                result.empty += 1
                continue
            _write_capture(target, frames, masks, cameras, scan)
            result.written.append(rel)
        _write_index(root, rig_path, paths, sync, left_out, captures)
        return result
    finally:
        for r in recs.values():
            r.close()


def _capture_ids(captures: list[SyncedCapture], todo: list[int]) -> dict[int, str]:
    """``pass_NNN/capture_NNNNN`` of each capture to fuse (a pass ends at a pause over PASS_GAP_S)."""
    ids, pass_no = {}, 0
    for k, cap in enumerate(captures):
        if k and cap.time_s - captures[k - 1].time_s > PASS_GAP_S:
            pass_no += 1
        ids[k] = f"pass_{pass_no:03d}/capture_{k:05d}"
    return {k: ids[k] for k in todo}


def _write_capture(
    target: Path, frames: dict[str, RecordedFrame], masks: dict[str, np.ndarray], cameras: dict[str, Camera], scan
) -> None:
    tmp = target.with_name(f"{_TMP}{target.name}")
    if tmp.exists():
        shutil.rmtree(tmp)
    for n, f in frames.items():
        write_frame(tmp / "views" / n, f.frame.depth, f.frame.color, f.frame.intrinsics, masks[n], keep_previous=False)
    write_cameras(tmp / "cameras.json", [cameras[n] for n in frames], keep_previous=False)
    atomic_write_text(
        tmp / "capture.json",
        json.dumps(
            {
                "format": "goatlab.capture/1",
                "time_s": {n: f.timestamp_s for n, f in frames.items()},
                "frames": {n: f.index for n, f in frames.items()},
            },
            indent=1,
        )
        + "\n",
        keep_previous=False,
    )
    save_mesh(tmp / "scan.ply", scan.vertices, scan.faces, keep_previous=False)
    if target.exists():
        shutil.rmtree(target)
    tmp.rename(target)


def _write_index(
    root: Path,
    rig_path: str,
    paths: Sequence[str | os.PathLike],
    sync: SyncReport,
    left_out: dict[str, str],
    captures: list[SyncedCapture],
) -> None:
    frames = []
    for scan in sorted(root.glob("pass_*/capture_*/scan.ply")):
        goat, frame = scan.parent.parent.name, scan.parent.name
        k = int(frame.split("_")[1])
        frames.append(
            {
                "goat": goat,
                "frame": frame,
                "category": None,
                "index": k,
                "path": f"{goat}/{frame}",
                "time_s": round(captures[k].time_s, 6) if k < len(captures) else None,
            }
        )
    goats = sorted({f["goat"] for f in frames})
    index = {
        "format": INDEX_FORMAT,
        "source": "goatlab fuse",
        "rig": rig_path,
        "recordings": [str(p) for p in paths],
        "goats": [{"id": g} for g in goats],
        "frames": frames,
        "sync": sync.to_json(),
        "left_out": left_out,
    }
    atomic_write_text(root / "index.json", json.dumps(index, indent=1) + "\n")
