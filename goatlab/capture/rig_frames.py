"""One moment seen by several calibrated cameras (:class:`RigFrame`), checked against the rig that
took it: a frame whose intrinsics are not its camera's is refused (:class:`RigMismatch`), for a fit
would be misaligned without a word. Fitted by :mod:`goatlab.fit.rig_observation`; read from
recordings or view folders by :mod:`goatlab.capture.rig_sources`.
"""

from __future__ import annotations

import dataclasses

from goatlab.capture.cameras import Camera, Intrinsics
from goatlab.capture.frames import RGBDFrame
from goatlab.capture.segment import SourceFault

# A frame's intrinsics may differ from its camera's in the rig by this much (pixels, focal lengths and
# principal point) before the rig is refused: a recording's factory calibration and the rig's copy of it
# agree to rounding; another device's differ by several pixels.
INTRINSICS_TOLERANCE_PX = 0.5
class RigMismatch(SourceFault):
    """The rig file does not describe the cameras that took the frames (one line, naming the camera): a
    fault of the source, which every later capture repeats."""


@dataclasses.dataclass(eq=False)
class RigFrame:
    """One moment seen by several calibrated cameras.

    Attributes:
        frames: camera name -> its RGBD frame (the cameras that have one).
        cameras: camera name -> the rig's camera (every camera of the rig, also those without a frame).
        missing: camera name -> why it has no frame (dropped, out of sync, no recording given).
        name: the capture's name (a frame folder's, or a synchronised capture's index).
        time_s: when, seconds from the recordings' start (None for frame folders).
    """

    frames: dict[str, RGBDFrame]
    cameras: dict[str, Camera]
    missing: dict[str, str] = dataclasses.field(default_factory=dict)
    name: str = ""
    time_s: float | None = None

    def __post_init__(self) -> None:
        unknown = [n for n in self.frames if n not in self.cameras]
        if unknown:
            raise RigMismatch(f"camera {unknown[0]!r} has a frame but is not in the rig "
                              f"(cameras: {', '.join(self.cameras)})")  # fmt: skip
        for n, f in self.frames.items():
            check_intrinsics(n, f.intrinsics, self.cameras[n].intrinsics)


def check_intrinsics(name: str, frame: Intrinsics, rig: Intrinsics) -> None:
    """Refuse a frame whose intrinsics are not its rig camera's (:data:`INTRINSICS_TOLERANCE_PX`).

    Raises:
        RigMismatch: naming the camera and the values that differ.
    """
    if (frame.width, frame.height) != (rig.width, rig.height):
        raise RigMismatch(f"camera {name!r}: its frames are {frame.width}x{frame.height} but the rig's camera is "
                          f"{rig.width}x{rig.height} (another depth mode, or another rig's file)")  # fmt: skip
    diffs = {k: abs(getattr(frame, k) - getattr(rig, k)) for k in ("fx", "fy", "cx", "cy")}
    worst = max(diffs, key=diffs.get)
    if diffs[worst] > INTRINSICS_TOLERANCE_PX:
        raise RigMismatch(f"camera {name!r}: its frames' {worst} is {getattr(frame, worst):.1f} px, the rig's "
                          f"{getattr(rig, worst):.1f} px (another device, or another rig's file)")  # fmt: skip
