"""Keypoint detector plugin ``keypoints.onnx``: a user-provided ONNX model run with ONNX Runtime.

No weights are shipped or downloaded: the model file is the user's (a network trained on goat images
with the 32 landmarks). Load it with
``load_plugin("keypoints", "onnx", model_path="goat_keypoints.onnx")``; the detector is a
:class:`goatlab.fit.keypoints2d.KeypointDetector`. Needs ``onnxruntime`` (``pip install goatlab[keypoints]``).

Model input and output:

- **input**: one tensor ``(1, 3, H, W)`` float32, RGB, each channel normalised as
  ``(value / 255 - mean) / std`` with the ImageNet ``mean = (0.485, 0.456, 0.406)`` and
  ``std = (0.229, 0.224, 0.225)`` (options ``mean``, ``std``). ``H, W`` are the model's fixed input
  size; a model with free height and width gets ``input_size`` (option) or else the image's own size.
  The image is resized to ``(W, H)`` (no letterbox); positions are scaled back to the image.
- **output** (the first), either
  - **heatmaps** ``(1, 32, h, w)``: one map per landmark of
    :data:`goatlab.model.skeleton.LANDMARK_NAMES`, in that order. A keypoint is its map's maximum,
    moved a quarter of a heatmap pixel toward the larger neighbour on each axis (the usual HRNet
    decoding); its confidence is the maximum, clipped to [0, 1]. Heatmap pixel centres map onto the
    input image by the size ratio (``u = (x + 0.5) W / w - 0.5``); or
  - **coordinates** ``(1, 32, 3)``: per landmark ``u, v`` in input-image pixels and a confidence
    (clipped to [0, 1]).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort

from goatlab.fit.keypoints2d import Keypoints2D
from goatlab.io.errors import GoatlabInputError
from goatlab.model.skeleton import LANDMARK_NAMES

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class OnnxKeypointDetector:
    """The 32 landmarks found by an ONNX model (I/O: the module docstring).

    Args:
        model_path: the ``.onnx`` file.
        mean, std: per-channel normalisation of the [0, 1] RGB input.
        input_size: ``(height, width)`` to feed a model whose input size is free; default the image's.
        threads: ONNX Runtime intra-op threads.

    Raises:
        GoatlabInputError: missing file, not a model ONNX Runtime can load, or an input that is not
            one ``(1, 3, H, W)`` tensor.
    """

    names: tuple[str, ...] = LANDMARK_NAMES

    def __init__(
        self,
        model_path: str | os.PathLike,
        *,
        mean: Sequence[float] = IMAGENET_MEAN,
        std: Sequence[float] = IMAGENET_STD,
        input_size: tuple[int, int] | None = None,
        threads: int = 1,
    ) -> None:
        self.path = Path(model_path)
        if not self.path.is_file():
            raise GoatlabInputError(f"{self.path}: keypoint model not found")
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        try:
            self._session = ort.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types for unreadable models
            reason = type(e).__name__
            raise GoatlabInputError(f"{self.path}: not an ONNX model ONNX Runtime can load ({reason})") from None
        inputs = self._session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4 or inputs[0].shape[1] != 3:
            shapes = [i.shape for i in inputs]
            raise GoatlabInputError(f"{self.path}: the model must take one (1, 3, H, W) image, it takes {shapes}")
        self._input = inputs[0].name
        fixed = [d if isinstance(d, int) else None for d in inputs[0].shape[2:]]
        self._size = tuple(fixed) if None not in fixed else input_size
        self._mean = np.asarray(mean, dtype=np.float32)
        self._std = np.asarray(std, dtype=np.float32)

    def __call__(self, rgb: np.ndarray) -> Keypoints2D:
        """The 32 landmarks of an (H, W, 3) uint8 RGB image, in its pixels.

        Raises:
            GoatlabInputError: not an RGB image, or the model's output is neither (1, 32, h, w) nor (1, 32, 3).
        """
        image = np.asarray(rgb)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise GoatlabInputError(f"keypoints need an (H, W, 3) uint8 RGB image, got {image.dtype} {image.shape}")
        h, w = image.shape[:2]
        in_h, in_w = self._size or (h, w)
        resized = cv2.resize(image, (in_w, in_h), interpolation=cv2.INTER_AREA) if (in_h, in_w) != (h, w) else image
        x = ((resized.astype(np.float32) / 255.0 - self._mean) / self._std).transpose(2, 0, 1)[None]
        out = np.asarray(self._session.run(None, {self._input: np.ascontiguousarray(x)})[0], dtype=np.float64)
        n = len(self.names)
        if out.shape == (1, n, 3):
            uv_in, confidence = out[0, :, :2], out[0, :, 2]
            uv = (uv_in + 0.5) * np.array([w / in_w, h / in_h]) - 0.5
        elif out.ndim == 4 and out.shape[:2] == (1, n):
            uv, confidence = _decode_heatmaps(out[0], (h, w))
        else:
            raise GoatlabInputError(f"{self.path}: the model's output is {out.shape}, expected (1, {n}, h, w) "
                                    f"heatmaps or (1, {n}, 3) coordinates")  # fmt: skip
        return Keypoints2D(self.names, uv, np.clip(confidence, 0.0, 1.0))


def _decode_heatmaps(heatmaps: np.ndarray, image_shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(P, h, w) heatmaps -> (P, 2) ``(u, v)`` in an image of ``image_shape`` (H, W), and (P,) peak values."""
    p, hh, hw = heatmaps.shape
    flat = heatmaps.reshape(p, -1)
    peak = flat.argmax(axis=1)
    y, x = np.divmod(peak, hw)
    rows = np.arange(p)

    def toward_larger(lo: np.ndarray, hi: np.ndarray, at: np.ndarray, size: int) -> np.ndarray:
        inside = (at > 0) & (at < size - 1)
        return np.where(inside, 0.25 * np.sign(hi - lo), 0.0)

    xm, xp = heatmaps[rows, y, np.clip(x - 1, 0, hw - 1)], heatmaps[rows, y, np.clip(x + 1, 0, hw - 1)]
    ym, yp = heatmaps[rows, np.clip(y - 1, 0, hh - 1), x], heatmaps[rows, np.clip(y + 1, 0, hh - 1), x]
    fx = x + toward_larger(xm, xp, x, hw)
    fy = y + toward_larger(ym, yp, y, hh)
    height, width = image_shape
    uv = np.stack([(fx + 0.5) * width / hw - 0.5, (fy + 0.5) * height / hh - 0.5], axis=1)
    return uv, flat[rows, peak]
