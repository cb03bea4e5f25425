"""The one thing every video part agrees on: a picture and the moment it was captured.

Sources produce :class:`Frame`, the WebRTC track, the per-trial recorder and the MCAP export
consume it. ``capture_s`` is on the control loop's clock (``time.monotonic``), the clock a trial's
samples are taken on, so a recorder maps it to trial time by the same offset as the samples and a
glass-to-glass age is one subtraction on the server.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, slots=True)
class Frame:
    """One RGB picture (H x W x 3, uint8) from the camera named ``camera``."""

    camera: str
    image: NDArray[np.uint8]
    capture_s: float  # time.monotonic() when the picture was taken
    index: int  # 0, 1, 2, ... per camera; a gap means frames were dropped at the source


class VideoSource(Protocol):
    """A camera: opened once, read from one thread, closed once."""

    name: str

    def open(self) -> None:
        """Raise :class:`OSError` with one line that says what to check when it cannot open."""
        ...

    def read(self) -> Frame | None:
        """The next frame, or None when none is ready yet (never blocks for long)."""
        ...

    def close(self) -> None: ...


class FrameSink(Protocol):
    """Anything that takes frames: the WebRTC tracks, the per-trial recorder, a test.

    The hub calls ``push`` from a thread of the sink's own, one frame at a time and only the
    latest of each camera: a sink that takes long loses frames (counted), it never delays the
    capture or another sink.
    """

    def push(self, frame: Frame) -> None: ...
