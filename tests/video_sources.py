"""Video sources a test controls: frames only when the test gives them, or none at all.

A module of its own (``tests/`` is on the path), shared by the hub's, the watch's and the
browser's tests.
"""

from __future__ import annotations

import queue
import threading
import time

import numpy as np

from app.video.frames import Frame


class GivenSource:
    """A camera that shows what the test hands it (:meth:`give`), when it hands it."""

    def __init__(self, name: str, *, width: int = 320, height: int = 180) -> None:
        self.name = name
        self.width, self.height = width, height
        self._frames: queue.Queue[Frame] = queue.Queue()
        self.index = 0
        self.opened = threading.Event()
        self.closed = threading.Event()

    def give(self, capture_s: float, shade: int = 128) -> Frame:
        image = np.full((self.height, self.width, 3), shade, dtype=np.uint8)
        frame = Frame(camera=self.name, image=image, capture_s=capture_s, index=self.index)
        self.index += 1
        self._frames.put(frame)
        return frame

    def open(self) -> None:
        self.opened.set()

    def read(self) -> Frame | None:
        try:
            return self._frames.get(timeout=0.05)
        except queue.Empty:
            return None

    def close(self) -> None:
        self.closed.set()


class Feeder:
    """Gives a :class:`GivenSource` a frame every ``period_s`` while on: a camera's own pace,
    switched on and off by the test (what it then waits for are events, not this pace)."""

    def __init__(self, source: GivenSource, period_s: float = 0.05) -> None:
        self.source = source
        self.period_s = period_s
        self.on = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="test-feeder", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.on.wait(0.1) and not self._stop.is_set():
                self.source.give(time.monotonic())
                self._stop.wait(self.period_s)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)


class MissingSource:
    """A camera that cannot be opened (a device that is not there)."""

    def __init__(self, name: str) -> None:
        self.name = name

    def open(self) -> None:
        raise OSError("/dev/video-missing does not open: check that it exists")

    def read(self) -> Frame | None:  # pragma: no cover - never opened
        raise AssertionError("read before open")

    def close(self) -> None:  # pragma: no cover - never opened
        pass


class Collect:
    """A sink that keeps what it got and signals each frame (threading.Condition)."""

    def __init__(self) -> None:
        self.frames: list[Frame] = []
        self.cond = threading.Condition()

    def push(self, frame: Frame) -> None:
        with self.cond:
            self.frames.append(frame)
            self.cond.notify_all()

    def wait_for(self, pred: object, timeout: float = 20.0) -> None:
        with self.cond:
            if not self.cond.wait_for(lambda: pred(self.frames), timeout):  # type: ignore[operator]
                raise AssertionError("the sink did not get the frames it waited for")
