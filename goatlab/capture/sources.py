"""Where RGBD frames come from: one way to read a frame folder, a folder of them, a synthetic frame's
views, an Azure Kinect recording, or (through a plugin) a live camera.

:func:`open_source` picks the reader from the path:

- a **frame folder** (``intrinsics.json``, ``depth.png``, ...; :mod:`goatlab.capture.frames`): one frame,
  named after the folder;
- a **synthetic dataset frame** (a folder with ``views/<camera>/`` frame folders,
  as :mod:`goatlab.synth.dataset` writes them): one frame per camera, named after it, sorted;
- a **folder of frame folders**: its sub-folders that are frame folders, sorted by name;
- an **Azure Kinect recording** (``.mkv``, :mod:`goatlab.capture.recording`): its captures, named
  by index (``00000``, ``00001``, ...), with timestamps.

Every source is a :class:`FrameSource`: iterating gives :class:`NamedFrame` objects, ``close()``
releases it, and ``with`` closes it. The sources here also have ``len()`` and :meth:`frame`; a
live camera (the ``goatlab.plugins`` source plugins) has neither, its frames never end.
:func:`open_source` also opens a live Azure Kinect and the synthetic walk by name, both through the
plugin registry (:mod:`goatlab.plugins_registry`), so the pipeline imports neither the device SDK nor
the simulator.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Protocol, runtime_checkable

from goatlab.capture.frames import INTRINSICS_FILE, RGBDFrame, read_frame
from goatlab.capture.recording import Recording, open_recording
from goatlab.closing import Closing
from goatlab.io.errors import GoatlabInputError
from goatlab.model.model_file import ModelData
from goatlab.plugins_registry import load_plugin

VIEWS_FOLDER = "views"
RECORDING_SUFFIX = ".mkv"


class NamedFrame:
    """A frame of a source, read (decoded) when its :attr:`frame` is first asked for: a live view
    that drops frames never decodes the dropped ones.

    Args:
        name: unique within its source (a folder or camera name, a capture index), usable as a folder name.
        frame: the RGBD frame, when it is already in memory.
        timestamp_s: capture time in seconds on the source's clock; None when the source has none.
        load: reads the frame (instead of ``frame``); called once, in the thread that asks for it.
        follows: False where the frame does not follow the one before it (a looped source's seam):
            tracking re-places the goat instead of stepping from the last pose.

    Raises:
        ValueError: neither or both of ``frame`` and ``load``.
    """

    __slots__ = ("name", "timestamp_s", "follows", "_frame", "_load")

    def __init__(self, name: str, frame: RGBDFrame | None = None, timestamp_s: float | None = None,
                 load: Callable[[], RGBDFrame] | None = None, follows: bool = True) -> None:  # fmt: skip
        if (frame is None) == (load is None):
            raise ValueError("a named frame takes its frame or a function that reads it, one of the two")
        self.name, self.timestamp_s, self.follows = name, timestamp_s, follows
        self._frame, self._load = frame, load

    @property
    def frame(self) -> RGBDFrame:
        """The RGBD frame (read now if it was not yet: the source's errors are raised here)."""
        if self._frame is None:
            self._frame = self._load()
            self._load = None
        return self._frame

    @property
    def decoded(self) -> bool:
        """Whether the frame has been read."""
        return self._frame is not None


@runtime_checkable
class FrameSource(Protocol):
    """A sequence of RGBD frames: files (:func:`open_source`) or a live camera (a plugin).

    Attributes:
        description: what it reads, for messages (a path, a device).
    """

    description: str

    def __iter__(self) -> Iterator[NamedFrame]:
        """The frames in order (a live camera's never end)."""
        ...

    def close(self) -> None:
        """Release files or the device."""
        ...

    def __enter__(self) -> FrameSource: ...

    def __exit__(self, *exc: object) -> None: ...


class FolderSource(Closing):
    """Frame folders, read one at a time as they are asked for.

    Args:
        folders: the frame folders, in order.
        names: one name per folder.
        description: what to name in messages.
    """

    def __init__(self, folders: Sequence[Path], names: Sequence[str], description: str) -> None:
        if len(folders) != len(names):
            raise ValueError("one name per folder")
        self.folders, self.names, self.description = list(folders), list(names), description

    def __len__(self) -> int:
        return len(self.folders)

    def __iter__(self) -> Iterator[NamedFrame]:
        return (self.frame(i) for i in range(len(self)))

    def frame(self, index: int) -> NamedFrame:
        """Frame ``index``, read when its ``frame`` is asked for (GoatlabInputError then if its folder
        is bad; IndexError outside the source now)."""
        folder = self.folders[index]
        return NamedFrame(self.names[index], load=lambda: read_frame(folder))

    def close(self) -> None:
        """Nothing to release."""


class RecordingSource(Closing):
    """The captures of an Azure Kinect recording, named by index.

    Args:
        recording: the opened recording (closed with the source).
    """

    def __init__(self, recording: Recording) -> None:
        self.recording = recording
        self.description = str(recording.path)

    def __len__(self) -> int:
        return len(self.recording)

    def __iter__(self) -> Iterator[NamedFrame]:
        """The captures in order, each read (demuxed and decoded) only when its ``frame`` is asked for."""
        return (self.frame(i) for i in range(len(self)))

    def frame(self, index: int) -> NamedFrame:
        """Capture ``index``, read when its ``frame`` is asked for (IndexError outside the recording now)."""
        if not 0 <= index < len(self):
            raise IndexError(f"{self.recording.path}: capture {index} of {len(self)}")
        return NamedFrame(f"{index:05d}", None, float(self.recording.timestamps_s[index]),
                          load=lambda: self.recording.frame(index).frame)  # fmt: skip

    def close(self) -> None:
        """Close the recording."""
        self.recording.close()


KINECT, SYNTHETIC = "kinect", "synthetic"


def camera_device(spec: str | os.PathLike) -> int | None:
    """The Azure Kinect device a source names (``kinect`` is 0, ``kinect:N`` is N); None for a path
    or ``synthetic``.

    Raises:
        GoatlabInputError: ``kinect:`` followed by something that is not a device number.
    """
    name, _, device = str(spec).partition(":")
    if name != KINECT or Path(spec).exists():  # a folder named kinect is a folder: ./kinect
        return None
    if device and not device.isdigit():
        raise GoatlabInputError(f"{spec}: a Kinect is named kinect or kinect:DEVICE (a number)")
    return int(device or 0)


def open_source(
    spec: str | os.PathLike, model: ModelData | None = None, frames: int = 12, seed: int = 0
) -> FrameSource:
    """Open frames: every command and app opens its source here.

    Args:
        spec: a path (a frame folder, a synthetic frame, a folder of frame folders, a ``.mkv``
            recording: the module docstring), ``kinect`` / ``kinect:DEVICE`` for a live Azure
            Kinect (the ``source.azure_kinect`` plugin, which needs pyk4a), or ``synthetic`` for a
            doe walking past a side camera, rendered as it is read (the ``source.synthetic`` plugin,
            :class:`goatlab.synth.single_view.SyntheticWalk`).
        model: the model the synthetic doe is drawn from (default: the shipped one).
        frames, seed: the synthetic walk's length and doe.

    Raises:
        GoatlabInputError: a missing path, a file that is not a ``.mkv`` recording, a folder holding
            no frame folders, a bad recording, a bad Kinect name, or a camera that cannot open. Bad
            frame folders are refused when read.
    """
    if str(spec) == SYNTHETIC and not Path(spec).exists():
        return load_plugin("source", SYNTHETIC, model=model, frames=frames, seed=seed)
    device = camera_device(spec)
    if device is not None:
        return load_plugin("source", "azure_kinect", device_id=device)
    p = Path(spec)
    if p.is_file():
        if p.suffix.lower() != RECORDING_SUFFIX:
            raise GoatlabInputError(f"{p}: not a frame folder or an Azure Kinect {RECORDING_SUFFIX} recording")
        return RecordingSource(open_recording(p))
    if not p.is_dir():
        raise GoatlabInputError(f"{p}: no such file or folder")
    if _is_frame_folder(p):
        return FolderSource([p], [p.name], str(p))
    parent = p / VIEWS_FOLDER if (p / VIEWS_FOLDER).is_dir() else p
    folders = sorted(f for f in parent.iterdir() if _is_frame_folder(f))
    if not folders:
        raise GoatlabInputError(f"{p}: holds no frame folders (folders with {INTRINSICS_FILE})")
    return FolderSource(folders, [f.name for f in folders], str(p))


def _is_frame_folder(path: Path) -> bool:
    return (path / INTRINSICS_FILE).is_file()
