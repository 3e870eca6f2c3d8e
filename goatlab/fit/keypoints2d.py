"""2D keypoints of a frame: the detector interface and the frame folder's optional ``keypoints.json``.

A keypoint is a named landmark (the 32 names of :data:`goatlab.model.skeleton.LANDMARK_NAMES`, or
others) at a pixel of the frame's image, with a confidence in [0, 1] (0 = not found). Pixels follow
the frame's convention: ``(u, v)`` = (column, row), pixel centres at integer coordinates.

File (optional, in the frame folder)::

    keypoints.json  {"format": "goatlab.keypoints2d/1",
                     "keypoints": [{"name": "nose", "uv": [u, v], "confidence": 0.93}, ...]}

Detectors are plugins (``goatlab.plugins``, e.g. ``keypoints.onnx``, loaded with
:func:`goatlab.plugins_registry.load_plugin`); the library only knows the :class:`KeypointDetector`
protocol.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from goatlab.io.atomic import atomic_write_text
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import check_format, read_json
from goatlab.plugins_registry import load_plugin

if TYPE_CHECKING:
    from goatlab.capture.frames import RGBDFrame

KEYPOINTS_FORMAT = "goatlab.keypoints2d/1"
KEYPOINTS_FILE = "keypoints.json"


@dataclasses.dataclass(eq=False)
class Keypoints2D:
    """Named 2D keypoints of one image.

    Attributes:
        names: (P,) unique keypoint names.
        uv: (P, 2) float, pixels ``(u, v)`` = (column, row).
        confidence: (P,) float in [0, 1]; 0 = not found (its ``uv`` means nothing).
    """

    names: tuple[str, ...]
    uv: np.ndarray
    confidence: np.ndarray

    def __post_init__(self) -> None:
        self.names = tuple(self.names)
        if not all(isinstance(n, str) and n for n in self.names):
            raise GoatlabInputError("keypoint names must be non-empty strings")
        if len(set(self.names)) != len(self.names):
            repeated = sorted(n for n in set(self.names) if self.names.count(n) > 1)
            raise GoatlabInputError(f"keypoint names repeat: {repeated}")
        self.uv = np.asarray(self.uv, dtype=np.float64).reshape(-1, 2) if len(self.names) else np.zeros((0, 2))
        self.confidence = np.asarray(self.confidence, dtype=np.float64).reshape(-1)
        if len(self.uv) != len(self.names) or len(self.confidence) != len(self.names):
            raise GoatlabInputError(f"{len(self.names)} keypoint names, {len(self.uv)} positions, "
                                    f"{len(self.confidence)} confidences")  # fmt: skip
        if not np.isfinite(self.uv).all():
            raise GoatlabInputError("keypoint positions must be finite")
        if not (np.isfinite(self.confidence).all() and (self.confidence >= 0).all() and (self.confidence <= 1).all()):
            raise GoatlabInputError("keypoint confidences must lie in [0, 1]")

    def to_json(self) -> dict[str, Any]:
        """The ``goatlab.keypoints2d/1`` JSON object."""
        return {"format": KEYPOINTS_FORMAT, "keypoints": [
            {"name": n, "uv": [float(u), float(v)], "confidence": float(c)}
            for n, (u, v), c in zip(self.names, self.uv, self.confidence)]}  # fmt: skip

    @classmethod
    def from_json(cls, data: Any, source: str = "keypoints") -> Keypoints2D:
        """Read a ``goatlab.keypoints2d/1`` JSON object (GoatlabInputError naming ``source`` when bad)."""
        data = check_format(data, KEYPOINTS_FORMAT, source)
        entries = data.get("keypoints")
        if not isinstance(entries, list):
            raise GoatlabInputError(f"{source}: 'keypoints' must be a list")
        names, uv, confidence = [], [], []
        for i, e in enumerate(entries):
            if not isinstance(e, dict) or not {"name", "uv", "confidence"} <= e.keys():
                raise GoatlabInputError(f"{source}: keypoint {i} must have a name, uv and confidence")
            if not (isinstance(e["uv"], list) and len(e["uv"]) == 2 and all(_is_number(x) for x in e["uv"])):
                raise GoatlabInputError(f"{source}: keypoint {e['name']!r}: uv must be [u, v] (pixels)")
            if not _is_number(e["confidence"]):
                raise GoatlabInputError(f"{source}: keypoint {e['name']!r}: confidence must be a number")
            names.append(e["name"])
            uv.append(e["uv"])
            confidence.append(e["confidence"])
        try:
            return cls(tuple(names), np.array(uv, dtype=np.float64).reshape(-1, 2), np.array(confidence, np.float64))
        except GoatlabInputError as e:
            raise GoatlabInputError(f"{source}: {e}") from None


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def read_keypoints(path: str | os.PathLike) -> Keypoints2D:
    """Read ``keypoints.json``, given the file or the frame folder holding it.

    Raises:
        GoatlabInputError: missing file, bad JSON, wrong format tag, bad entries.
    """
    p = Path(path)
    if p.is_dir():
        p = p / KEYPOINTS_FILE
    return Keypoints2D.from_json(read_json(p), source=str(p))


def write_keypoints(path: str | os.PathLike, keypoints: Keypoints2D, keep_previous: bool = True) -> Path:
    """Atomically write ``keypoints.json`` (``path`` the file, or a frame folder to write it into)."""
    p = Path(path)
    if p.is_dir():
        p = p / KEYPOINTS_FILE
    return atomic_write_text(p, json.dumps(keypoints.to_json(), indent=1) + "\n", keep_previous)


@runtime_checkable
class KeypointDetector(Protocol):
    """Finds keypoints in an image (implemented by plugins).

    Attributes:
        names: the keypoints it reports, in the order of its output.
    """

    names: Sequence[str]

    def __call__(self, rgb: np.ndarray) -> Keypoints2D:
        """Keypoints of ``rgb``: (H, W, 3) uint8 RGB; positions in its pixels."""
        ...


def keypoint_finder(
    keypoints: str | os.PathLike | None = None, detector: str | None = None, source: str | os.PathLike | None = None
) -> Callable[[RGBDFrame], Keypoints2D] | None:
    """How a fit gets each frame's 2D keypoints, as the CLI and the apps set it up.

    Args:
        keypoints: a ``keypoints.json`` of a single frame (the same keypoints for every frame).
        detector: a keypoint detector plugin, ``NAME[:MODEL_FILE]`` (``onnx:goat.onnx``), run on each
            frame's colour image.
        source: the frame source; a frame folder's own ``keypoints.json`` is used when neither
            ``keypoints`` nor ``detector`` is given.

    Returns:
        ``frame -> Keypoints2D``, or None (no keypoints: the fit uses depth alone).

    Raises:
        GoatlabInputError: both ``keypoints`` and ``detector``, a bad keypoints file, an unknown
            plugin or a model file it cannot load.
    """
    if keypoints is not None and detector is not None:
        raise GoatlabInputError("give keypoints (one frame's file) or a detector, not both")
    own = Path(source) / KEYPOINTS_FILE if source is not None else None
    if keypoints is not None or (detector is None and own is not None and own.is_file()):
        fixed = read_keypoints(keypoints if keypoints is not None else own)
        return lambda frame: fixed
    if detector is None:
        return None
    name, _, model_file = detector.partition(":")
    found = load_plugin("keypoints", name, **({"model_path": model_file} if model_file else {}))
    return lambda frame: found(frame.color)
