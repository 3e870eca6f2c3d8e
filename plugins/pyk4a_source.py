"""Frame source plugin ``source.azure_kinect``: a live Azure Kinect DK through pyk4a.

``load_plugin("source", "azure_kinect", device_id=0)`` gives a :class:`goatlab.capture.sources.FrameSource`
whose frames never end. Each capture is turned into an RGBD frame exactly as a recording's
(:class:`goatlab.capture.recording.DepthRegistration` on the device's own calibration): depth
undistorted to the pinhole intrinsics, colour registered to it.

pyk4a needs the Azure Kinect Sensor SDK (libk4a), which goatlab cannot install; this module imports
without either, and opening a source without them says so.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from goatlab.capture.frames import RGBDFrame
from goatlab.capture.recording import DepthRegistration, read_calibration_json
from goatlab.capture.sources import NamedFrame
from goatlab.closing import Closing
from goatlab.io.errors import GoatlabInputError

NOT_INSTALLED = (
    "pyk4a and the Azure Kinect SDK are not installed: a live Azure Kinect needs the Azure Kinect Sensor "
    "SDK (libk4a) and `pip install pyk4a`; recordings (.mkv) read without them"
)


class AzureKinectSource(Closing):
    """Live frames of an Azure Kinect DK.

    Args:
        device_id: which connected device.
        depth_mode: a pyk4a ``DepthMode`` name (``NFOV_UNBINNED``, ``NFOV_2X2BINNED``, ``WFOV_2X2BINNED``, ...).
        color_resolution: a pyk4a ``ColorResolution`` without its ``RES_`` (``720P``, ``1080P``, ...).
        fps: 5, 15 or 30.

    Raises:
        GoatlabInputError: pyk4a or the SDK missing, an unknown mode, or the device cannot be started.
    """

    def __init__(self, device_id: int = 0, *, depth_mode: str = "NFOV_UNBINNED", color_resolution: str = "720P",
                 fps: int = 30) -> None:  # fmt: skip
        try:
            import pyk4a
        except (ImportError, OSError):  # OSError: pyk4a present, libk4a not
            raise GoatlabInputError(NOT_INSTALLED) from None
        self.description = f"Azure Kinect {device_id}"
        try:
            config = pyk4a.Config(
                color_resolution=getattr(pyk4a.ColorResolution, f"RES_{color_resolution}"),
                depth_mode=getattr(pyk4a.DepthMode, depth_mode),
                camera_fps=getattr(pyk4a.FPS, f"FPS_{fps}"),
                color_format=pyk4a.ImageFormat.COLOR_BGRA32,
                synchronized_images_only=True,
            )
        except AttributeError as e:
            raise GoatlabInputError(f"{self.description}: unknown mode ({e})") from None
        self._device: Any = pyk4a.PyK4A(config, device_id=device_id)
        try:
            self._device.start()
        except pyk4a.K4AException as e:
            raise GoatlabInputError(f"{self.description}: cannot start the device ({e})") from None
        self._registration: DepthRegistration | None = None

    def __iter__(self) -> Iterator[NamedFrame]:
        index = 0
        while True:
            capture = self._device.get_capture()
            if capture.depth is None:
                continue
            color = None if capture.color is None else np.ascontiguousarray(capture.color[..., 2::-1])  # BGRA -> RGB
            registration = self._registration_for(capture.depth.shape, None if color is None else color.shape)
            depth = registration.undistort(capture.depth)
            rgb = np.zeros(depth.shape + (3,), np.uint8) if color is None else registration.register_color(depth, color)
            frame = RGBDFrame(depth, rgb, registration.intrinsics)
            yield NamedFrame(f"{index:06d}", frame, capture.depth_timestamp_usec * 1e-6)
            index += 1

    def _registration_for(self, depth_shape: tuple[int, ...], color_shape: tuple[int, ...] | None) -> DepthRegistration:
        """The registration of this device's modes, made from its calibration on the first capture."""
        if self._registration is None:
            color_size = None if color_shape is None else (color_shape[1], color_shape[0])
            calibration = read_calibration_json(self._device.calibration_raw, (depth_shape[1], depth_shape[0]),
                                                color_size, self.description)  # fmt: skip
            self._registration = DepthRegistration(calibration)
        return self._registration

    def close(self) -> None:
        """Stop the device."""
        self._device.stop()
