"""Tracking a goat across dropped frames: the frames' times say how far she walked since the last fit
(:func:`goatlab.fit.start.lead`), the tracking window is drawn that far on (:func:`goatlab.fit.start.ahead`),
a live sensor stamps the frames of a source without a clock, carries a dropped seam to the next
frame and reads ahead the frame the fit will take (:class:`goatlab.capture.pacing.LatestFrames`)."""

from __future__ import annotations

import numpy as np
import pytest
from browser import wait_for

from goatlab.capture.pacing import LatestFrames, will_be_taken
from goatlab.capture.sources import NamedFrame, open_source
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.sequence import fit_frames
from goatlab.fit.start import MAX_LEAD, ahead, lead
from goatlab.io.errors import GoatlabInputError
from goatlab.model import GoatModel
from goatlab.ui.live_source import SAMPLE_SEQUENCE


@pytest.fixture(scope="module")
def walk(model_data) -> tuple[FrameFitter, list]:
    """The fitter and the sample sequence's frames (name, frame)."""
    if SAMPLE_SEQUENCE is None or not SAMPLE_SEQUENCE.is_dir():
        pytest.skip("no sample sequence in this install")
    with open_source(str(SAMPLE_SEQUENCE)) as source:
        frames = [(n.name, n.frame) for n in source]
    return FrameFitter(GoatModel(model_data)), frames


@pytest.fixture(scope="module")
def two_fits(walk) -> tuple:
    """The first two frames fitted (cold, then tracked), a 30th of a second apart."""
    fitter, frames = walk
    first, second = fit_frames([(n, f, True, i / 30) for i, (n, f) in enumerate(frames[:2])], fitter)
    return first.fit, second.fit


def test_lead_counts_the_intervals_since_the_last_fit(two_fits) -> None:
    before, last = two_fits
    assert (before.time_s, last.time_s) == pytest.approx((0.0, 1 / 30))
    assert lead(last, before, 4 / 30) == pytest.approx(3.0)  # two frames dropped: three intervals on
    assert lead(last, before, 10.0) == MAX_LEAD  # a long stall: no farther than the cap
    assert lead(last, None, 4 / 30) == 0.0  # no motion known
    assert lead(last, before, None) == 1.0  # no time: a frame each
    assert lead(last, before, 0.0) == 1.0  # a time before the last fit's (another clock)


def test_the_window_moves_on_across_the_line_of_sight(two_fits) -> None:
    before, last = two_fits
    assert ahead(last, before, 1.0) is last  # a frame that follows: the margin covers its move
    moved = ahead(last, before, 3.0)
    shift = moved.posed_vertices - last.posed_vertices
    assert np.allclose(shift, shift[0])  # the whole surface moved as one
    step = (last.params.transl[0] - before.params.transl[0]).double().numpy()
    ray = last.centroid / np.linalg.norm(last.centroid)
    across = step - (step @ ray) * ray
    assert np.allclose(shift[0], 2 * across) and abs(shift[0] @ ray) < 1e-9  # two intervals more, none in depth


def test_a_frame_after_dropped_ones_is_tracked_where_the_times_say(walk) -> None:
    """Nine frames dropped after the second: with the frames' times the goat is looked for where she
    walked to and tracked; without them, one frame's move on, the window misses her and she is
    re-placed from the whole frame."""
    fitter, frames = walk
    picked = [0, 1, 11]
    timed = [o.start for o in fit_frames([(*frames[i], True, i / 30) for i in picked], fitter)]
    untimed = [o.start for o in fit_frames([(*frames[i], True, None) for i in picked], fitter)]
    assert timed == ["cold", "tracked", "tracked"]
    assert untimed == ["cold", "tracked", "recovered"]


def test_the_sensor_stamps_frames_without_a_clock_and_carries_a_dropped_seam(walk) -> None:
    frame = walk[1][0][1]
    named = [NamedFrame("a", frame), NamedFrame("b", frame, follows=False), NamedFrame("c", frame),
             NamedFrame("d", frame, timestamp_s=7.0)]  # fmt: skip
    sensor = LatestFrames(named[:3], fps=None)  # as fast as they come
    try:
        wait_for(lambda: sensor.received == 3, 30, "the three frames to arrive")
        [newest] = list(sensor)  # a and b were dropped
    finally:
        sensor.close()
    assert newest.name == "c" and not newest.follows  # the seam at b, dropped, is carried to c
    assert all(n.timestamp_s is not None for n in named[:3]) and named[0].timestamp_s <= named[2].timestamp_s
    sensor = LatestFrames(named[3:], fps=None)
    try:
        [kept] = list(sensor)
    finally:
        sensor.close()
    assert kept.timestamp_s == 7.0  # a source's own clock is kept


def test_a_frame_is_decoded_ahead_when_the_consumer_will_take_it() -> None:
    """The sensor reads a lazily read frame ahead when the fit is waiting, or is due back (at its
    quickest recent pace, 0.1 s) before the next frame (30 fps) arrives; not otherwise."""
    takes = [0.0, 0.12, 0.22]  # quickest interval 0.1 s: due back at 0.32
    assert will_be_taken(takes, 30.0, 0.30, waiting=False)  # the next frame (0.333) comes after
    assert not will_be_taken(takes, 30.0, 0.25, waiting=False)  # the next frame (0.283) comes first
    assert will_be_taken(takes, 30.0, 0.25, waiting=True)
    assert not will_be_taken(takes[:1], 30.0, 0.30, waiting=False)  # no pace yet
    assert not will_be_taken(takes, None, 0.30, waiting=False)  # a live camera's frames: no clock to go by


def test_a_frame_that_fails_to_read_ahead_raises_in_the_consumer(walk) -> None:
    """Read ahead or not, each frame is read once, and a frame that cannot be read raises where the
    consumer reads it, with the source's message."""
    frame = walk[1][0][1]
    reads: list[str] = []

    def load(name: str):
        reads.append(name)
        if name == "bad":
            raise GoatlabInputError("bad/depth.png: truncated")
        return frame

    named = [NamedFrame("good", load=lambda: load("good")), NamedFrame("bad", load=lambda: load("bad"))]
    sensor = LatestFrames(named[:1], fps=None)
    try:
        [taken] = list(sensor)
    finally:
        sensor.close()
    assert taken.frame is frame and reads == ["good"]
    sensor = LatestFrames(named[1:], fps=None)
    try:
        [taken] = list(sensor)
        with pytest.raises(GoatlabInputError, match="bad/depth.png: truncated"):
            _ = taken.frame
    finally:
        sensor.close()


def test_a_seam_is_tracked_from_where_the_source_started(walk, monkeypatch) -> None:
    """A looped source's seam goes back to the goat of its first frame: the seam is recovered by a
    tracking step from that fit, in the window round it, without looking through the whole frame."""
    import goatlab.fit.rgbd as rgbd

    fitter, frames = walk
    whole = []
    observe_frame = rgbd.observe_frame
    monkeypatch.setattr(rgbd, "observe_frame", lambda *a, **k: whole.append(1) or observe_frame(*a, **k))
    looped = [(n, f, True, i / 30) for i, (n, f) in enumerate(frames[:4])] + [(frames[0][0], frames[0][1], False, 4 / 30)]
    outcomes = list(fit_frames(looped, fitter))
    assert [o.start for o in outcomes] == ["cold", "tracked", "tracked", "tracked", "recovered"]
    assert len(whole) == 1  # the first frame's (cold) only: the seam looked in the window round frame 0's fit
    seam, first = outcomes[-1].fit, outcomes[0].fit
    assert seam.metrics["chamfer"] < first.metrics["chamfer"] + 2.0  # the same frame, fitted as well
