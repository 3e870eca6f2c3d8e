"""RGBD frame folders: read and write.

A frame folder holds::

    depth.png        uint16, millimetres along the optical axis, 0 = no reading
    color.png        8-bit RGB, registered to the depth image, same size
    intrinsics.json  {"format": "goatlab.intrinsics/1", "width", "height", "fx", "fy", "cx", "cy"}
    mask.png         optional, non-zero = goat

Every file is written atomically (:func:`goatlab.io.atomic.atomic_write`); readers refuse, with a
:class:`GoatlabInputError` that names the file, missing files, wrong bit depths or channel counts,
non-finite intrinsics and images whose sizes disagree.
"""

from __future__ import annotations

import dataclasses
import os
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np

from goatlab.capture.cameras import Intrinsics, read_intrinsics, write_intrinsics
from goatlab.io.atomic import atomic_write_bytes
from goatlab.io.errors import GoatlabInputError

DEPTH_FILE = "depth.png"
COLOR_FILE = "color.png"
INTRINSICS_FILE = "intrinsics.json"
MASK_FILE = "mask.png"


@dataclasses.dataclass(eq=False)
class RGBDFrame:
    """One RGBD frame.

    Attributes:
        depth: (H, W) uint16, millimetres along the optical axis, 0 = no reading (as in ``depth.png``).
        color: (H, W, 3) uint8 RGB, registered to the depth image.
        intrinsics: the depth camera's, ``(height, width) == depth.shape``.
        mask: optional (H, W) bool, True = goat.
    """

    depth: np.ndarray
    color: np.ndarray
    intrinsics: Intrinsics
    mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        depth, color = np.asarray(self.depth), np.asarray(self.color)
        if depth.dtype != np.uint16 or depth.ndim != 2:
            raise GoatlabInputError(f"depth must be a 2-D uint16 image in millimetres, got {depth.dtype} {depth.shape}")
        if color.dtype != np.uint8 or color.ndim != 3 or color.shape[2] != 3:
            raise GoatlabInputError(f"colour must be an 8-bit RGB image (H, W, 3), got {color.dtype} {color.shape}")
        if color.shape[:2] != depth.shape:
            raise GoatlabInputError(f"colour is {color.shape[:2]}, depth is {depth.shape}: they must be the same size")
        if self.intrinsics.shape != depth.shape:
            raise GoatlabInputError(f"intrinsics say {self.intrinsics.shape}, depth is {depth.shape}")
        self.depth, self.color = depth, color
        if self.mask is not None:
            mask = np.asarray(self.mask)
            if mask.shape != depth.shape:
                raise GoatlabInputError(f"mask is {mask.shape}, depth is {depth.shape}: they must be the same size")
            self.mask = mask.astype(bool)

    @property
    def depth_m(self) -> np.ndarray:
        """(H, W) float depth in metres, NaN where there is no reading."""
        return np.where(self.depth > 0, self.depth * 1e-3, np.nan)


def write_frame(
    folder: str | os.PathLike,
    depth_mm: np.ndarray,
    color: np.ndarray,
    intrinsics: Intrinsics,
    mask: np.ndarray | None = None,
    keep_previous: bool = True,
) -> Path:
    """Write a frame folder (created if needed), each file atomically.

    Args:
        folder: the frame folder.
        depth_mm: (H, W) uint16, millimetres, 0 = no reading.
        color: (H, W, 3) uint8 RGB, registered to the depth image.
        intrinsics: the depth camera's.
        mask: optional (H, W) bool, True = goat (written as 0 / 255).
        keep_previous: keep files it replaces as ``*.prev.*`` (see :func:`goatlab.io.atomic.atomic_write`).

    Returns:
        The folder.

    Raises:
        GoatlabInputError: the arrays do not make a frame (types, sizes; see :class:`RGBDFrame`).
    """
    frame = RGBDFrame(depth_mm, color, intrinsics, mask)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / DEPTH_FILE, _encode_png(frame.depth), keep_previous)
    atomic_write_bytes(out / COLOR_FILE, _encode_png(frame.color[..., ::-1]), keep_previous)  # cv2 wants BGR
    write_intrinsics(out / INTRINSICS_FILE, frame.intrinsics, keep_previous)
    if frame.mask is not None:
        atomic_write_bytes(out / MASK_FILE, _encode_png(frame.mask.astype(np.uint8) * 255), keep_previous)
    return out


def read_frame(folder: str | os.PathLike) -> RGBDFrame:
    """Read a frame folder (``mask.png`` optional).

    Raises:
        GoatlabInputError: not a folder, a required file missing or unreadable, a wrong image type,
            bad intrinsics, or sizes that disagree.
    """
    src = Path(folder)
    if not src.is_dir():
        raise GoatlabInputError(f"{src}: frame folder not found")
    intrinsics = read_intrinsics(src / INTRINSICS_FILE)
    depth = _read_png(src / DEPTH_FILE)
    if depth.dtype != np.uint16 or depth.ndim != 2:
        raise GoatlabInputError(
            f"{src / DEPTH_FILE}: must be a 16-bit single-channel PNG (millimetres), got {_describe(depth)}"
        )
    color = _read_png(src / COLOR_FILE)
    if color.dtype != np.uint8 or color.ndim != 3 or color.shape[2] not in (3, 4):
        raise GoatlabInputError(f"{src / COLOR_FILE}: must be an 8-bit RGB PNG, got {_describe(color)}")
    color = np.ascontiguousarray(color[..., 2::-1])  # BGR(A) -> RGB, alpha dropped
    mask = None
    if (src / MASK_FILE).exists():
        raw = _read_png(src / MASK_FILE)
        mask = raw.any(axis=2) if raw.ndim == 3 else raw != 0
    # Sizes that disagree: the message names the file that differs from the depth image.
    for name, size in ((INTRINSICS_FILE, intrinsics.shape), (COLOR_FILE, color.shape[:2]),
                       (MASK_FILE, None if mask is None else mask.shape)):  # fmt: skip
        if size is not None and tuple(size) != depth.shape:
            raise GoatlabInputError(f"{src / name}: is for a {size[1]}x{size[0]} image, but {DEPTH_FILE} is "
                                    f"{depth.shape[1]}x{depth.shape[0]}")  # fmt: skip
    try:
        return RGBDFrame(depth, color, intrinsics, mask)
    except GoatlabInputError as e:
        raise GoatlabInputError(f"{src}: {e}") from None


def _encode_png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_damage(data: bytes) -> str | None:
    """What is wrong with a PNG's chunk structure (None when every chunk is whole and its CRC
    right, up to IEND). Checked before decoding because libpng reports damage on the process's
    stderr, around the refusal."""
    if not data.startswith(_PNG_SIGNATURE):
        return "not a PNG file"
    at = len(_PNG_SIGNATURE)
    while at + 12 <= len(data):
        length = struct.unpack(">I", data[at : at + 4])[0]
        end = at + 12 + length
        if end > len(data):
            return "cut short (truncated)"
        kind = data[at + 4 : at + 8]
        if zlib.crc32(data[at + 4 : end - 4]) != struct.unpack(">I", data[end - 4 : end])[0]:
            return f"damaged (bad checksum in its {kind.decode('latin-1')!r} chunk)"
        if kind == b"IEND":
            return None
        at = end
    return "cut short (truncated)"


def _read_png(path: Path) -> np.ndarray:
    if not path.is_file():
        raise GoatlabInputError(f"{path}: file not found")
    data = path.read_bytes()
    damage = _png_damage(data)
    if damage is not None:
        raise GoatlabInputError(f"{path}: {damage}")
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise GoatlabInputError(f"{path}: not a readable image")
    return image


def _describe(image: np.ndarray) -> str:
    channels = 1 if image.ndim == 2 else image.shape[2]
    return f"{8 * image.dtype.itemsize}-bit, {channels} channel{'s' if channels > 1 else ''}"
