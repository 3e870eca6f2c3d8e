"""Synchronised captures of a calibrated rig's cameras, from files: one source per camera, matched.

:func:`open_rig_source` takes one path per camera and the rig that took them (a ``goatlab.rig/1``
file, :mod:`goatlab.capture.rig`, or a dataset's ``goatlab.cameras/1`` ``cameras.json``):

- **recordings** (``top.mkv side.mkv``, each named by its camera, as ``goatlab fuse`` takes them):
  their frames matched by timestamp (:func:`goatlab.capture.sync.synchronise`); a capture that a
  camera dropped holds the others' frames, and says so;
- **frame folders** of one capture (``FRAME/views/left FRAME/views/top``: each named by its camera),
  one capture;
- **folders of frame folders** (one per camera, ``left/frame_000`` ...): matched by frame name, a
  name missing from a camera's folder a frame it dropped.

Each capture is a :class:`goatlab.capture.sources.NamedFrame` whose ``frame`` is a
:class:`goatlab.capture.rig_frames.RigFrame`, read when asked for. What would misalign a fit is refused
before any fitting, in one line: a camera the rig does not have, two paths of one camera, a camera
whose frames match no other camera's in time (a sync fault), a frame whose intrinsics are not its
camera's (when read).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path

from goatlab.capture.cameras import CAMERAS_FORMAT, Camera, read_cameras
from goatlab.capture.frames import RGBDFrame
from goatlab.capture.rig import RIG_FORMAT, read_rig
from goatlab.capture.rig_frames import RigFrame
from goatlab.capture.sources import RECORDING_SUFFIX, FolderSource, NamedFrame, RecordingSource, open_source
from goatlab.capture.sync import DEFAULT_TOLERANCE_S, synchronise
from goatlab.closing import Closing
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import read_json


def read_rig_cameras(path: str | os.PathLike) -> list[Camera]:
    """The cameras of a rig file (``goatlab.rig/1``) or a dataset's ``cameras.json`` (``goatlab.cameras/1``).

    Raises:
        GoatlabInputError: missing, not JSON, another format, bad cameras (naming the file).
    """
    doc = read_json(path)
    kind = doc.get("format") if isinstance(doc, dict) else None
    if kind == CAMERAS_FORMAT:
        return read_cameras(path)
    if kind == RIG_FORMAT:
        return read_rig(path).cameras
    raise GoatlabInputError(f"{path}: not a rig file ({RIG_FORMAT}, from goatlab calibrate) or a dataset's "
                            f"cameras.json ({CAMERAS_FORMAT}); its format is {kind!r}")  # fmt: skip


def camera_of_path(path: str | os.PathLike) -> str:
    """The camera a path names: a recording's file name without ``.mkv``, a folder's name."""
    p = Path(path)
    return p.stem if p.suffix.lower() == RECORDING_SUFFIX else p.name


class RigSource(Closing):
    """Captures of several cameras, matched (see the module docstring); ``len()`` and :meth:`frame`
    as the single-camera file sources.

    Args:
        sources: camera name -> its opened file source (closed with this one).
        cameras: camera name -> the rig's camera, every camera of the rig.
        captures: per capture, its name, time (None for folders) and camera -> frame index in that
            camera's source.
        left_out: camera name -> why none of its frames is used (no path given).
        description: what to name in messages.
    """

    def __init__(self, sources: dict[str, FolderSource | RecordingSource], cameras: dict[str, Camera],
                 captures: list[tuple[str, float | None, dict[str, int]]], left_out: dict[str, str],
                 description: str) -> None:  # fmt: skip
        self.sources, self.cameras, self.captures = sources, cameras, captures
        self.left_out, self.description = left_out, description

    def __len__(self) -> int:
        return len(self.captures)

    def __iter__(self) -> Iterator[NamedFrame]:
        return (self.frame(i) for i in range(len(self)))

    def frame(self, index: int) -> NamedFrame:
        """Capture ``index``, its cameras' frames read when its ``frame`` is asked for."""
        name, time_s, indices = self.captures[index]

        def load() -> RigFrame:
            frames: dict[str, RGBDFrame] = {cam: self.sources[cam].frame(i).frame for cam, i in indices.items()}
            missing = dict(self.left_out)
            missing.update({cam: "no frame at this moment (dropped, or out of sync)"
                            for cam in self.sources if cam not in indices})  # fmt: skip
            return RigFrame(frames, self.cameras, missing, name, time_s)

        return NamedFrame(name, timestamp_s=time_s, load=load)  # type: ignore[arg-type]

    def close(self) -> None:
        """Close every camera's source."""
        for s in self.sources.values():
            s.close()


def open_rig_source(
    paths: Sequence[str | os.PathLike], rig_path: str | os.PathLike, tolerance_s: float = DEFAULT_TOLERANCE_S,
) -> RigSource:  # fmt: skip
    """Open one path per camera of the rig at ``rig_path`` as matched captures (the module docstring).

    Raises:
        GoatlabInputError: a bad rig file; a path that is missing or of another kind than the others
            (all recordings, or all folders); a camera not in the rig; two paths of one camera; a
            recording none of whose frames is within ``tolerance_s`` of another camera's (a clock
            or sync fault); folders of frames that share no frame name.
    """
    cameras = {c.name: c for c in read_rig_cameras(rig_path)}
    names = [camera_of_path(p) for p in paths]
    for p, n in zip(paths, names):
        if n not in cameras:
            raise GoatlabInputError(f"{p}: camera {n!r} is not in {rig_path} (cameras: {', '.join(cameras)}); "
                                    f"a camera is named by its file or folder name")  # fmt: skip
    twice = next((n for n in names if names.count(n) > 1), None)
    if twice is not None:
        raise GoatlabInputError(f"{paths[names.index(twice)]}: two paths of camera {twice!r}")
    recordings = [Path(p).suffix.lower() == RECORDING_SUFFIX for p in paths]
    if any(recordings) and not all(recordings):
        raise GoatlabInputError(f"{paths[recordings.index(False)]}: mixed with recordings; give every camera's "
                                f"recording, or every camera's frame folder")  # fmt: skip
    sources: dict[str, FolderSource | RecordingSource] = {}
    try:
        for p, n in zip(paths, names):
            src = open_source(p)
            if not isinstance(src, (FolderSource, RecordingSource)):
                raise GoatlabInputError(f"{p}: a rig's camera is a recording or frame folders, not a live source")
            sources[n] = src
        captures = (_by_time(sources, tolerance_s) if all(recordings) else _by_name(sources, paths))
    except BaseException:
        for s in sources.values():
            s.close()
        raise
    left_out = {n: "no recording or folder given" for n in cameras if n not in sources}
    desc = " + ".join(str(p) for p in paths) + f" (rig {rig_path})"
    return RigSource(sources, cameras, captures, left_out, desc)


def _by_time(sources: dict[str, RecordingSource], tolerance_s: float) -> list[tuple[str, float | None, dict[str, int]]]:
    """Recordings' captures matched by timestamp; a camera matching no other in time is refused."""
    stamps = {n: s.recording.timestamps_s for n, s in sources.items()}
    if len(sources) > 1:
        report = synchronise(stamps, tolerance_s, min_cameras=2)
        faulty = [n for n in sources if report.matched[n] == 0 and report.frames[n] > 0]
        if len(faulty) == len(sources):
            gap = min(report.nearest_ms.values())
            raise GoatlabInputError(f"{', '.join(s.description for s in sources.values())}: no two recordings have a "
                                    f"frame within {1e3 * tolerance_s:g} ms of each other (the nearest are {gap:.1f} "
                                    f"ms apart): a clock or sync fault; fix the sync")  # fmt: skip
        if faulty:
            raise GoatlabInputError(f"{sources[faulty[0]].description}: none of its frames is within "
                                    f"{1e3 * tolerance_s:g} ms of another camera's (its nearest are "
                                    f"{report.nearest_ms[faulty[0]]:.1f} ms away): a clock or sync fault; fix the "
                                    f"sync, or leave this recording out")  # fmt: skip
    report = synchronise(stamps, tolerance_s, min_cameras=1)
    return [(f"{i:05d}", c.time_s, dict(c.frames)) for i, c in enumerate(report.captures)]


def _by_name(sources: dict[str, FolderSource], paths: Sequence[str | os.PathLike]
             ) -> list[tuple[str, float | None, dict[str, int]]]:  # fmt: skip
    """Frame folders matched by name: one capture of frame folders, or folders of them by frame name."""
    single = [len(s) == 1 and s.folders[0] == Path(p) for s, p in zip(sources.values(), paths)]
    if all(single):
        return [("capture", None, {n: 0 for n in sources})]
    if any(single):
        raise GoatlabInputError(f"{paths[single.index(True)]}: one frame, where the others are folders of frames")
    index = {n: {name: i for i, name in enumerate(s.names)} for n, s in sources.items()}
    order = sorted({name for names in index.values() for name in names})
    captures = [(name, None, {n: idx[name] for n, idx in index.items() if name in idx}) for name in order]
    shared = [c for c in captures if len(c[2]) > 1]
    if not shared:
        raise GoatlabInputError(f"{paths[0]}: its frames' names match no other camera's folder "
                                f"(frames of one moment share a name)")  # fmt: skip
    return captures
