"""Live captures of several cameras: each camera's frames read in a thread of its own and matched by
device timestamp as they arrive, into one :class:`goatlab.capture.rig_frames.RigFrame` a moment.

:class:`RigMatcher` is the matching alone (no threads, no clock but the frames' own timestamps): the
oldest frame not yet used opens a moment; each camera gives it its oldest frame if that is within the
sync tolerance of it, is *missing* from it if its oldest frame is later (it dropped that moment) or
if it has sent nothing for :data:`LAG_S` of the other cameras' time (it lags; its late frames are
discarded when they come), and is waited for otherwise. :class:`LiveRigSource` runs a matcher over
live sources (the ``source.azure_kinect_rig`` plugin's devices), and :func:`open_live_rig` opens one
from ``kinect:N`` names and a rig file. A camera that never shares a moment with another for
:data:`SYNC_FAULT_CAPTURES` captures running is a sync fault, and the stream stops on it (one line).
"""

from __future__ import annotations

import collections
import dataclasses
import os
import threading
from collections.abc import Iterator, Sequence

import numpy as np

from goatlab.capture.cameras import Camera
from goatlab.capture.rig import RIG_FORMAT, read_rig
from goatlab.capture.rig_frames import RigFrame
from goatlab.capture.rig_sources import read_rig_cameras
from goatlab.capture.segment import SourceFault
from goatlab.capture.sources import FrameSource, NamedFrame, camera_device
from goatlab.capture.sync import DEFAULT_TOLERANCE_S
from goatlab.closing import Closing
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import read_json
from goatlab.plugins_registry import load_plugin

LAG_S = 0.1  # seconds of the other cameras' time a camera may send nothing before a moment goes on without it
SYNC_FAULT_CAPTURES = 30  # captures running with no two cameras in one: the clocks disagree (about 1 s at 30 fps)
QUEUE_CAPTURES = 8  # matched captures kept for a consumer that has not taken them (older ones dropped)


@dataclasses.dataclass(frozen=True)
class MatchedCapture:
    """One moment of a live rig.

    Attributes:
        time_s: the mean of its frames' device timestamps, seconds.
        frames: camera name -> its frame at this moment (at least one camera).
        missing: camera name -> why it has no frame at this moment (dropped, lagging, ended).
    """

    time_s: float
    frames: dict[str, NamedFrame]
    missing: dict[str, str]


class RigMatcher:
    """Frames of several cameras matched by device timestamp as they arrive (the module docstring).

    Args:
        cameras: the cameras whose frames are pushed.
        tolerance_s: the most two frames of one moment may differ, seconds (under half a frame interval).
        lag_s: how long, on the other cameras' timestamps, a camera is waited for.

    Attributes:
        late: camera -> frames discarded as they came after their moment had gone on without them.
        alone: captures running (to the last) in which a single camera had a frame.
    """

    def __init__(self, cameras: Sequence[str], tolerance_s: float = DEFAULT_TOLERANCE_S, lag_s: float = LAG_S) -> None:
        if not 0 < tolerance_s < lag_s:
            raise ValueError("the tolerance must be positive and under the lag")
        self.cameras, self.tolerance_s, self.lag_s = list(cameras), tolerance_s, lag_s
        self._pending: dict[str, collections.deque[NamedFrame]] = {c: collections.deque() for c in self.cameras}
        self._newest = -np.inf  # the newest timestamp pushed, any camera
        self._ended: set[str] = set()
        self._last = -np.inf  # the last moment's opening time
        self.late: collections.Counter[str] = collections.Counter()
        self.alone = 0

    def push(self, camera: str, frame: NamedFrame) -> list[MatchedCapture]:
        """Add a camera's frame (its ``timestamp_s`` set, increasing per camera); returns the moments
        that are complete now, oldest first."""
        t = frame.timestamp_s
        if t is None:
            raise ValueError(f"camera {camera!r}: a live rig's frames need their device timestamps")
        if t <= self._last + self.tolerance_s:  # its moment went on without it
            self.late[camera] += 1
            return []
        self._pending[camera].append(frame)
        self._newest = max(self._newest, t)
        return self._complete(flush=False)

    def end(self, camera: str) -> list[MatchedCapture]:
        """A camera's stream ended: it is no longer waited for; returns the moments complete now."""
        self._ended.add(camera)
        return self._complete(flush=len(self._ended) == len(self.cameras))

    def _complete(self, flush: bool) -> list[MatchedCapture]:
        out = []
        while any(self._pending.values()):
            t0 = min(q[0].timestamp_s for q in self._pending.values() if q)
            frames, missing = {}, {}
            for cam, q in self._pending.items():
                if q and q[0].timestamp_s <= t0 + self.tolerance_s:
                    frames[cam] = q[0]
                elif q:
                    missing[cam] = (f"dropped this moment (its next frame is "
                                    f"{1e3 * (q[0].timestamp_s - t0):.0f} ms later)")  # fmt: skip
                elif cam in self._ended:
                    missing[cam] = "its stream ended"
                elif flush or self._newest - t0 > self.lag_s:
                    missing[cam] = f"lagging: no frame within {1e3 * self.lag_s:.0f} ms of this moment"
                else:
                    return out  # wait for it
            for cam in frames:
                self._pending[cam].popleft()
            self._last = t0
            self.alone = self.alone + 1 if len(frames) == 1 and len(self.cameras) > 1 else 0
            out.append(MatchedCapture(float(np.mean([f.timestamp_s for f in frames.values()])), frames, missing))
        return out


class LiveRigSource(Closing):
    """A live rig's captures (:class:`NamedFrame` objects whose ``frame`` is a :class:`RigFrame`, the
    rig's intrinsics checked when read): every camera's source read in a thread of its own, matched by
    :class:`RigMatcher`. Its frames never end while the cameras stream (no ``len()``).

    Args:
        sources: camera name -> its live source (closed with this one); frames carry device timestamps.
        cameras: camera name -> the rig's camera, every camera of the rig.
        tolerance_s, lag_s: the matcher's.
        description: what to name in messages.

    Attributes:
        matcher: the matching, with its counts of late frames.
        dropped: matched captures dropped as the consumer had not taken the :data:`QUEUE_CAPTURES` before them.
    """

    def __init__(self, sources: dict[str, FrameSource], cameras: dict[str, Camera],
                 tolerance_s: float = DEFAULT_TOLERANCE_S, lag_s: float = LAG_S, description: str = "") -> None:  # fmt: skip
        self.sources, self.cameras = sources, cameras
        self.description = description or " + ".join(s.description for s in sources.values())
        self.matcher = RigMatcher(list(sources), tolerance_s, lag_s)
        self.dropped = 0
        self._ready: collections.deque[MatchedCapture] = collections.deque()
        self._cond = threading.Condition()
        self._running = len(sources)
        self._closed = False
        self._error: BaseException | None = None
        self._count = 0
        self._threads = [threading.Thread(target=self._read, args=(cam, src), name=f"rig-{cam}", daemon=True)
                         for cam, src in sources.items()]  # fmt: skip
        for t in self._threads:
            t.start()

    def _read(self, camera: str, source: FrameSource) -> None:
        try:
            for named in source:
                with self._cond:
                    if self._closed or self._error is not None:
                        return
                    self._add(self.matcher.push(camera, named))
        except Exception as e:  # handed to the consumer, who raises it (the source's own message)
            with self._cond:
                self._error = self._error or e
        finally:
            with self._cond:
                self._running -= 1
                self._add(self.matcher.end(camera))
                self._cond.notify_all()

    def _add(self, captures: list[MatchedCapture]) -> None:
        """Queue matched captures (the lock held); a sync fault stops the stream."""
        self._ready.extend(captures)
        while len(self._ready) > QUEUE_CAPTURES:
            self._ready.popleft()
            self.dropped += 1
        if self.matcher.alone >= SYNC_FAULT_CAPTURES and self._error is None:
            tol_ms = 1e3 * self.matcher.tolerance_s
            self._error = SourceFault(f"{self.description}: {self.matcher.alone} captures running with no two cameras' "
                                      f"frames within {tol_ms:g} ms: a clock or sync fault; check the wired sync "
                                      "cable")  # fmt: skip
        if captures or self._error is not None:
            self._cond.notify_all()

    def __iter__(self) -> Iterator[NamedFrame]:
        """Each matched capture, oldest first, as it is complete; ends when every camera's stream has.

        Raises:
            SourceFault: a sync fault; whatever a camera's source raised.
        """
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._ready or self._running == 0 or self._error is not None
                                    or self._closed)  # fmt: skip
                if self._error is not None:
                    raise self._error
                if not self._ready:
                    return
                capture = self._ready.popleft()
            yield self._named(capture)

    def _named(self, capture: MatchedCapture) -> NamedFrame:
        name = f"{self._count:06d}"
        self._count += 1
        missing = {n: "not connected" for n in self.cameras if n not in self.sources}
        missing.update(capture.missing)

        def load() -> RigFrame:
            return RigFrame({c: f.frame for c, f in capture.frames.items()}, self.cameras, missing, name,
                            capture.time_s)  # fmt: skip

        return NamedFrame(name, timestamp_s=capture.time_s, load=load)

    def close(self) -> None:
        """Stop matching and close every camera's source."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        for s in self.sources.values():
            s.close()


def rig_serials(rig_path: str | os.PathLike) -> dict[str, str]:
    """Camera name -> its device serial in a rig file (``goatlab.rig/1``; those given, not empty); a
    dataset's ``cameras.json`` names none."""
    doc = read_json(rig_path)
    if not isinstance(doc, dict) or doc.get("format") != RIG_FORMAT:
        return {}
    return {n: s for n, s in read_rig(rig_path).serials.items() if s}


def open_live_rig(specs: Sequence[str], rig_path: str | os.PathLike,
                  tolerance_s: float = DEFAULT_TOLERANCE_S) -> LiveRigSource:  # fmt: skip
    """Open live Azure Kinects (``kinect:N`` each) as the rig at ``rig_path``: the devices opened,
    their sync modes and serials checked against the rig by the ``source.azure_kinect_rig`` plugin
    (:func:`goatlab.plugins.pyk4a_source.open_kinect_rig`), their frames matched live.

    Raises:
        GoatlabInputError: a spec that is not ``kinect:N``; a device named twice; a bad rig file; the
            plugin's refusals (pyk4a missing, unsynchronised devices, serials not the rig's).
    """
    devices = [camera_device(s) for s in specs]
    if None in devices:
        bad = specs[devices.index(None)]
        raise GoatlabInputError(f"{bad}: mixed with live cameras; a live rig is every camera's kinect:N")
    twice = next((d for d in devices if devices.count(d) > 1), None)
    if twice is not None:
        raise GoatlabInputError(f"kinect:{twice}: named twice")
    cameras = {c.name: c for c in read_rig_cameras(rig_path)}
    sources = load_plugin("source", "azure_kinect_rig", device_ids=devices, cameras=list(cameras),
                          serials=rig_serials(rig_path))  # fmt: skip
    desc = " + ".join(f"{s.description} as {cam}" for cam, s in sources.items()) + f" (rig {rig_path})"
    return LiveRigSource(sources, cameras, tolerance_s, description=desc)
