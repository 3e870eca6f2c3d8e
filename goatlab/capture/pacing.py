"""Frames as a live sensor gives them: at its rate, whether or not the fit keeps up.

A camera does not wait for the fit. :class:`LatestFrames` reads a source in a thread of its own (a
recording or a frame folder played at the sensor's rate, a live camera at its own), keeps only the
newest frame, and hands that one to the consumer when it is ready for the next: frames that arrived
while the consumer was busy are dropped and counted, so a slow fit shows a stale count, never a
growing lag behind the sensor. A frame from a source without a clock (frame folders) is stamped
with its arrival time (``timestamp_s``, :func:`time.monotonic`), so that the consumer knows how much
time the dropped frames spanned (the tracker predicts the goat that far on); a frame that replaces one
that did not follow the frame before it (a looped source's seam) does not follow either.

A frame that is read lazily (a frame folder's PNGs, a recording's packets: :class:`NamedFrame`) is
decoded by the reading thread when the consumer is expected to take it (:func:`will_be_taken`), so
the decoding (12-19 ms for the sample walk's frames; OpenCV releases Python's lock) runs beside the
fit instead of in front of it (the app on the walk: reading a taken frame 13 -> 1 ms, the median);
the other frames are dropped unread, as before.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence

from goatlab.capture.sources import NamedFrame
from goatlab.closing import Closing

SENSOR_FPS = 30.0  # the Azure Kinect's depth rate (NFOV unbinned): a recording is played at this
RATE_WINDOW = 30  # arrivals whose times give the sensor rate shown
PACE_WINDOW = 5  # the consumer's last takes whose intervals predict its next


def will_be_taken(takes: Sequence[float], fps: float | None, arrived: float, waiting: bool) -> bool:
    """Whether a consumer that took frames at ``takes`` (seconds, oldest first) is expected to take a
    frame that arrived at ``arrived`` from a sensor at ``fps``: it is ``waiting``, or at its quickest
    recent pace it comes back before the next frame arrives. The quickest interval, not the median:
    a take that had to decode its frame itself was the longer, and a late guess made the next miss
    too (on the sample walk at the app's pace the median alternated hits and misses)."""
    if waiting:
        return True
    if not fps or len(takes) < 2:
        return False
    expected = takes[-1] + min(b - a for a, b in zip(takes, takes[1:]))
    return arrived + 1.0 / fps >= expected


class LatestFrames(Closing):
    """The newest frame of a source read at ``fps`` in a background thread (iterate to take them).

    Args:
        frames: the source's frames, in order.
        fps: the rate to read them at (a recording replayed as its sensor gave it); None: as fast as
            the source gives them (a live camera paces itself).
        gate: called before each frame is read; False ends the reading (a pause blocks in it; a
            stop or restart returns False). Default: always read.

    Attributes:
        received: frames read from the source.
        taken: frames handed to the consumer.
        dropped: frames replaced by a newer one before the consumer took them.
    """

    def __init__(self, frames: Iterable[NamedFrame], fps: float | None = SENSOR_FPS,
                 gate: Callable[[], bool] | None = None) -> None:  # fmt: skip
        self.fps, self._gate = fps, gate or (lambda: True)
        self.received = self.taken = self.dropped = 0
        self._frames = iter(frames)
        self._newest: NamedFrame | None = None
        self._done = self._closed = False
        self._error: BaseException | None = None
        self._arrivals: collections.deque[float] = collections.deque(maxlen=RATE_WINDOW)
        self._takes: collections.deque[float] = collections.deque(maxlen=PACE_WINDOW + 1)
        self._waiting = self._decoding = False
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._read, name="sensor", daemon=True)
        self._thread.start()

    @property
    def sensor_fps(self) -> float:
        """Frames a second arriving from the source over the last :data:`RATE_WINDOW` (NaN before two)."""
        with self._cond:
            a = list(self._arrivals)
        return (len(a) - 1) / (a[-1] - a[0]) if len(a) > 1 and a[-1] > a[0] else float("nan")

    def __iter__(self) -> Iterator[NamedFrame]:
        """The newest frame each time the caller asks (waiting for one to arrive); ends with the source.

        Raises:
            Whatever reading the source raised (after the frames read before it).
        """
        while True:
            with self._cond:
                self._waiting = True
                self._cond.wait_for(lambda: (self._newest is not None and not self._decoding) or self._done)
                self._waiting = False
                frame, self._newest = self._newest, None
                if frame is None:
                    if self._error is not None:
                        raise self._error
                    return
                self.taken += 1
                self._takes.append(time.monotonic())
            yield frame

    def close(self) -> None:
        """Stop reading (after the frame being read) and wait for the reading thread."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join()

    def _read(self) -> None:
        due = time.monotonic()
        try:
            while not self._closed and self._gate():
                frame = next(self._frames, None)
                if frame is None:
                    break
                if self.fps:  # the sensor's clock: one frame every 1 / fps s, none saved up over a pause
                    due = max(due + 1.0 / self.fps, time.monotonic())
                    with self._cond:
                        self._cond.wait_for(lambda: self._closed, timeout=max(due - time.monotonic(), 0.0))
                arrived = time.monotonic()
                if frame.timestamp_s is None:  # a source without a clock (frame folders): the sensor's
                    frame.timestamp_s = arrived
                with self._cond:
                    self._decoding = will_be_taken(list(self._takes), self.fps, arrived, self._waiting)
                if self._decoding:
                    self._decode(frame)
                with self._cond:
                    self._decoding = False
                    self.received += 1
                    if self._newest is not None:
                        self.dropped += 1
                        # a seam dropped: the newer frame does not follow the one taken last either
                        frame.follows = frame.follows and self._newest.follows
                    self._newest = frame
                    self._arrivals.append(arrived)
                    self._cond.notify_all()
        except Exception as e:  # handed to the consumer, who raises it: the source's own message
            self._error = e
        finally:
            with self._cond:
                self._done = True
                self._cond.notify_all()

    @staticmethod
    def _decode(frame: NamedFrame) -> None:
        """Read ``frame`` ahead of the consumer; a frame that fails to read is left to the consumer,
        whose reading raises the error in its own thread."""
        try:
            _ = frame.frame
        except Exception:  # noqa: BLE001 - raised again where the consumer reads it
            return
