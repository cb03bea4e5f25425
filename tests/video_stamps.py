"""Frames that say which they are: frame k is one flat grey, ``level(k)``, which survives H.264
(a flat picture decodes within a few levels of what was drawn)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from app.video.frames import Frame

STEP = 24  # grey levels between consecutive frames' stamps: far more than the codec's error


def level(k: int) -> int:
    """The grey of frame k (ten frames, then round again)."""
    return 16 + STEP * (k % 10)


def stamped(k: int, *, width: int = 64, height: int = 48) -> NDArray[np.uint8]:
    return np.full((height, width, 3), level(k), dtype=np.uint8)


def frame(k: int, capture_s: float, *, camera: str = "cam_1") -> Frame:
    return Frame(camera=camera, image=stamped(k), capture_s=capture_s, index=k)


def stamp_of(image: NDArray[np.uint8]) -> int:
    """Which of the ten stamps ``image`` (decoded) shows."""
    grey = float(image.mean())
    return round((grey - 16) / STEP) % 10
