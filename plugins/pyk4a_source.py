"""Frame source plugin ``source.azure_kinect``: a live Azure Kinect DK through pyk4a.

``load_plugin("source", "azure_kinect", device_id=0)`` gives a :class:`goatlab.capture.sources.FrameSource`
whose frames never end; ``load_plugin("source", "azure_kinect_rig", device_ids=[0, 1], cameras=..., serials=...)``
(:func:`open_kinect_rig`) opens several, each as a rig camera, after reading each device's sync jacks
(wired master, subordinate, or standalone) and serial: unsynchronised devices, or serials that are not
the rig's, are refused in one line; subordinates start before the master. Each capture is turned into an RGBD frame exactly as a recording's
(:class:`goatlab.capture.recording.DepthRegistration` on the device's own calibration): depth
undistorted to the pinhole intrinsics, colour registered to it.

pyk4a needs the Azure Kinect Sensor SDK (libk4a), which goatlab cannot install; this module imports
without either, and opening a source without them says so.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from goatlab.capture.frames import RGBDFrame
from goatlab.capture.recording import DepthRegistration, read_calibration_json
from goatlab.capture.sources import NamedFrame
from goatlab.closing import Closing
from goatlab.io.errors import GoatlabInputError

SYNC_MODES = {"master": "MASTER", "subordinate": "SUBORDINATE", "standalone": "STANDALONE"}  # pyk4a WiredSyncMode
SUBORDINATE_DELAY_USEC = 160  # each subordinate's depth exposure after the one before (the SDK's advice: no laser interference)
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
        sync_mode: ``master``, ``subordinate`` or ``standalone`` (:data:`SYNC_MODES`), as its jacks are wired.
        subordinate_delay_usec: a subordinate's depth capture after the master's, microseconds.

    Attributes:
        serial: the device's serial number.
        sync_mode: as given.

    Raises:
        GoatlabInputError: pyk4a or the SDK missing, an unknown mode, or the device cannot be started.
    """

    def __init__(self, device_id: int = 0, *, depth_mode: str = "NFOV_UNBINNED", color_resolution: str = "720P",
                 fps: int = 30, sync_mode: str = "standalone", subordinate_delay_usec: int = 0) -> None:  # fmt: skip
        pyk4a = _pyk4a()
        self.description, self.sync_mode = f"Azure Kinect {device_id}", sync_mode
        try:
            config = pyk4a.Config(
                color_resolution=getattr(pyk4a.ColorResolution, f"RES_{color_resolution}"),
                depth_mode=getattr(pyk4a.DepthMode, depth_mode),
                camera_fps=getattr(pyk4a.FPS, f"FPS_{fps}"),
                color_format=pyk4a.ImageFormat.COLOR_BGRA32,
                synchronized_images_only=True,
                wired_sync_mode=getattr(pyk4a.WiredSyncMode, SYNC_MODES[sync_mode]),
                subordinate_delay_off_master_usec=subordinate_delay_usec,
            )
        except AttributeError as e:
            raise GoatlabInputError(f"{self.description}: unknown mode ({e})") from None
        self._device: Any = pyk4a.PyK4A(config, device_id=device_id)
        try:
            self._device.start()
        except pyk4a.K4AException as e:
            raise GoatlabInputError(f"{self.description}: cannot start the device ({e})") from None
        self.serial = str(self._device.serial)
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


def _pyk4a() -> Any:
    """The pyk4a module (GoatlabInputError :data:`NOT_INSTALLED` without it or the SDK)."""
    try:
        import pyk4a
    except (ImportError, OSError):  # OSError: pyk4a present, libk4a not
        raise GoatlabInputError(NOT_INSTALLED) from None
    return pyk4a


@dataclasses.dataclass(frozen=True)
class DeviceInfo:
    """A connected device as its jacks and firmware say.

    Attributes:
        device_id: the SDK's index; serial: its serial number; sync_mode: ``master`` (SYNC OUT wired,
        SYNC IN not), ``subordinate`` (SYNC IN wired) or ``standalone`` (neither).
    """

    device_id: int
    serial: str
    sync_mode: str


def probe_device(device_id: int) -> DeviceInfo:
    """Open a device (not its cameras) and read its serial and sync jacks.

    Raises:
        GoatlabInputError: pyk4a missing, or the device cannot be opened (not connected, in use).
    """
    pyk4a = _pyk4a()
    device = pyk4a.PyK4A(device_id=device_id)
    try:
        device.open()
    except pyk4a.K4AException as e:
        raise GoatlabInputError(f"kinect:{device_id}: cannot open the device ({e}; is it connected and free?)") from None
    try:
        sync_in, sync_out = device.sync_jack_status
        serial = str(device.serial)
    finally:
        device.close()  # opened again with its sync mode when started
    return DeviceInfo(device_id, serial, "subordinate" if sync_in else "master" if sync_out else "standalone")


def rig_of_devices(devices: Sequence[DeviceInfo], cameras: Sequence[str], serials: dict[str, str]) -> dict[str, DeviceInfo]:
    """Which rig camera each device is: by the rig's serials when it gives them, else in the rig's order.

    Raises:
        GoatlabInputError: several devices not wired in sync (standalone, or no one master); a serial
            the rig does not have; more devices than the rig has cameras.
    """
    def named(d: DeviceInfo) -> str:
        return f"kinect:{d.device_id} (serial {d.serial})"

    if len(devices) > 1:
        alone = [d for d in devices if d.sync_mode == "standalone"]
        if alone:
            raise GoatlabInputError(f"{' and '.join(named(d) for d in alone)}: standalone, so the cameras' frames are "
                                    "not synchronised; a rig needs the wired sync cable (the master's SYNC OUT to "
                                    "each subordinate's SYNC IN)")  # fmt: skip
        masters = [d for d in devices if d.sync_mode == "master"]
        if len(masters) != 1:
            raise GoatlabInputError(f"{', '.join(named(d) for d in devices)}: {len(masters)} wired masters; a rig "
                                    "needs one (SYNC OUT only), the others subordinates (SYNC IN wired)")  # fmt: skip
    if serials:
        by_serial = {s: cam for cam, s in serials.items()}
        for d in devices:
            if d.serial not in by_serial:
                raise GoatlabInputError(f"{named(d)}: not a camera of the rig (its serials: "
                                        f"{', '.join(f'{c} {s}' for c, s in serials.items())}); another device, "
                                        "or another rig's file")  # fmt: skip
        return {by_serial[d.serial]: d for d in devices}
    if len(devices) > len(cameras):
        raise GoatlabInputError(f"{len(devices)} devices, but the rig has {len(cameras)} cameras")
    return dict(zip(cameras, devices))


def open_kinect_rig(device_ids: Sequence[int], cameras: Sequence[str], serials: dict[str, str],
                    **modes: Any) -> dict[str, AzureKinectSource]:  # fmt: skip
    """Open several Azure Kinects as a rig's cameras (the ``source.azure_kinect_rig`` plugin).

    Args:
        device_ids: the SDK's device indices (``kinect:N``).
        cameras: the rig's camera names, in its file's order.
        serials: camera -> device serial, as the rig file gives them (empty: the devices are the rig's
            cameras in its order).
        modes: :class:`AzureKinectSource`'s depth_mode, color_resolution, fps.

    Returns:
        camera name -> its started source (subordinates started before the master, as the SDK needs).

    Raises:
        GoatlabInputError: :func:`probe_device`'s and :func:`rig_of_devices`' refusals; a device that
            does not start (those started are stopped).
    """
    rig = rig_of_devices([probe_device(i) for i in device_ids], cameras, serials)
    order = sorted(rig, key=lambda cam: rig[cam].sync_mode == "master")  # the master last
    started: dict[str, AzureKinectSource] = {}
    try:
        for k, cam in enumerate(order):
            d = rig[cam]
            delay = SUBORDINATE_DELAY_USEC * (k + 1) if d.sync_mode == "subordinate" else 0
            started[cam] = AzureKinectSource(d.device_id, sync_mode=d.sync_mode, subordinate_delay_usec=delay, **modes)
    except BaseException:
        for s in started.values():
            s.close()
        raise
    return {cam: started[cam] for cam in rig}
