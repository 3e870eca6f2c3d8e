"""Capture: the real-recording pipeline, from Azure Kinect recordings or frame folders to frames, rigs and scans.

Modules:

- :mod:`~goatlab.capture.cameras`: pinhole intrinsics (projection, back-projection), cameras, ``cameras.json``;
- :mod:`~goatlab.capture.frames`: RGBD frame folders (read, write);
- :mod:`~goatlab.capture.recording`: Azure Kinect ``.mkv`` recordings, read with PyAV (no SDK);
- :mod:`~goatlab.capture.sources`: every way frames come in (a folder, a recording, a plugin's camera);
- :mod:`~goatlab.capture.pacing`: frames at a live sensor's rate;
- :mod:`~goatlab.capture.ground`, :mod:`~goatlab.capture.segment`: the floor and the goat in a depth frame;
- :mod:`~goatlab.capture.charuco`, :mod:`~goatlab.capture.sync`, :mod:`~goatlab.capture.background`,
  :mod:`~goatlab.capture.calibrate`, :mod:`~goatlab.capture.rig`: calibrating a multi-Kinect rig;
- :mod:`~goatlab.capture.fusion`, :mod:`~goatlab.capture.fuse_recordings`: calibrated views to scans;
- :mod:`~goatlab.capture.depth_stats`: noise, quantisation and edge statistics of any depth image.

The simulator (corridor scene, ray casting, the depth-sensor model, the Kinect ``.mkv`` writer) lives in
:mod:`goatlab.capture.sim`; nothing here imports it.

Typical use (the goat in a recorded frame)::

    with open_source("walk.mkv") as source:
        for named in source:
            goat = segment_goat(named.frame.depth, named.frame.intrinsics)
            points_m = goat.points  # (N, 3) camera frame, metres
"""

from goatlab.capture.cameras import (
    CAMERAS_FORMAT, INTRINSICS_FORMAT, Camera, Intrinsics, azure_nfov_unbinned, read_cameras, read_intrinsics,
    write_cameras, write_intrinsics,
)  # fmt: skip
from goatlab.capture.depth_stats import (
    EdgeCriteria, EdgeStats, PatchNoise, edge_crossings, invalid_fraction_by_bin, patch_noise, quantisation,
)  # fmt: skip
from goatlab.capture.frames import RGBDFrame, read_frame, write_frame

__all__ = [
    "CAMERAS_FORMAT", "INTRINSICS_FORMAT", "Camera", "EdgeCriteria", "EdgeStats", "Intrinsics", "PatchNoise",
    "RGBDFrame", "azure_nfov_unbinned", "edge_crossings", "invalid_fraction_by_bin", "patch_noise", "quantisation",
    "read_cameras", "read_frame", "read_intrinsics", "write_cameras", "write_frame", "write_intrinsics",
]  # fmt: skip
