"""The camera hub: a slow sink loses frames (counted) and delays no one; a camera that cannot
be opened says so once and the others run. Synchronised on events, never on sleeps."""

from __future__ import annotations

import logging
import threading

import pytest
from video_sources import Collect, GivenSource, MissingSource

from app.video.frames import Frame
from app.video.hub import CameraHub


class Stuck(Collect):
    """A sink that blocks in its first push until released."""

    def __init__(self) -> None:
        super().__init__()
        self.entered = threading.Event()
        self.release = threading.Event()

    def push(self, frame: Frame) -> None:
        self.entered.set()
        self.release.wait(20)
        super().push(frame)


def test_a_slow_sink_loses_frames_counted_and_delays_neither_capture_nor_others() -> None:
    cam = GivenSource("cam")
    hub = CameraHub([cam])
    slow, fast = Stuck(), Collect()
    hub.add_sink(slow)
    hub.add_sink(fast)
    hub.start()
    try:
        cam.give(0.0)
        fast.wait_for(lambda fs: len(fs) == 1)
        assert slow.entered.wait(20)  # the slow sink holds frame 0 from here on
        n = 10
        for k in range(1, n):
            cam.give(float(k))
            fast.wait_for(lambda fs, k=k: len(fs) == k + 1)  # each frame, while slow is stuck
        assert [f.index for f in fast.frames] == list(range(n))
        assert hub.latest("cam") is not None and hub.latest("cam").index == n - 1  # type: ignore[union-attr]
        slow.release.set()
        slow.wait_for(lambda fs: len(fs) == 2)
        assert [f.index for f in slow.frames] == [0, n - 1]  # the newest, not a queue
        assert hub.lost(slow) == n - 2 and hub.lost(fast) == 0
    finally:
        slow.release.set()
        hub.stop()
    assert cam.closed.is_set()


def test_a_camera_that_cannot_be_opened_says_so_once_and_the_others_run(
    caplog: pytest.LogCaptureFixture,
) -> None:
    good = GivenSource("good")
    hub = CameraHub([MissingSource("broken"), good])
    sink = Collect()
    hub.add_sink(sink)
    with caplog.at_level(logging.ERROR, logger="sgm.video"):
        hub.start()
        try:
            good.give(1.0)
            sink.wait_for(lambda fs: len(fs) == 1)
            status = {s.name: s for s in hub.status()}
            deadline = threading.Event()
            while status["broken"].state != "failed" and not deadline.wait(0.01):
                status = {s.name: s for s in hub.status()}
        finally:
            hub.stop()
    assert status["broken"].state == "failed"
    assert "/dev/video-missing does not open" in (status["broken"].error or "")
    assert status["good"].state == "live" and status["good"].frames == 1
    lines = [r.getMessage() for r in caplog.records if "broken" in r.getMessage()]
    assert len(lines) == 1 and "cannot be opened" in lines[0]
    assert hub.oldest_capture() == float("-inf")  # a camera without frames: the video is stale


def test_a_name_given_twice_is_refused() -> None:
    with pytest.raises(ValueError, match="named twice"):
        CameraHub([GivenSource("a"), GivenSource("a")])
