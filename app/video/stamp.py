"""The capture time drawn into the picture, so glass-to-glass age is read off the screen.

Why in the pixels (the VisionProTeleop method): the browser's video element gives no way to tie
a shown picture to the RTP packet it came from, but it can always read the picture. The stamp
is a strip of square cells along the top edge: a white and a black marker cell (which set the
threshold, whatever the encoder did to the contrast), then 32 bits of the capture time in
milliseconds (``time.monotonic``, modulo 2**32: 49 days before it wraps) and an 8-bit check,
most significant bit first. Cells are a 42nd of the width (15 px at 640), far larger than the
4x4 to 16x16 blocks H.264 and VP8 quantise, so they survive a low bit rate; only the centre
half of each cell is read, away from the ringing at its edges.

``app/static/video.js`` decodes the same layout from a canvas; keep the two in step.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

DATA_BITS = 32
CHECK_BITS = 8
MARKERS = 2  # a white cell, then a black one
CELLS = MARKERS + DATA_BITS + CHECK_BITS
WHITE, BLACK = 235, 16  # video range: what an encoder keeps untouched
WRAP = 1 << DATA_BITS


def cell_px(width: int) -> int:
    """The side of one cell for a picture ``width`` pixels wide."""
    return max(2, width // CELLS)


def check_byte(ms: int) -> int:
    """A weighted sum of the four bytes: a misread bit, or two bytes swapped, changes it."""
    b = [(ms >> s) & 0xFF for s in (24, 16, 8, 0)]
    return ((b[0] + 3 * b[1] + 5 * b[2] + 7 * b[3]) & 0xFF) ^ 0x5A


def stamp_ms(capture_s: float) -> int:
    """The 32 bits a capture time is written as."""
    return round(capture_s * 1000.0) % WRAP


def _bits(ms: int) -> list[int]:
    word = (ms << CHECK_BITS) | check_byte(ms)
    n = DATA_BITS + CHECK_BITS
    return [1, 0] + [(word >> (n - 1 - i)) & 1 for i in range(n)]


def draw(image: NDArray[np.uint8], capture_s: float) -> None:
    """Write the stamp of ``capture_s`` into the top strip of ``image`` (H x W x 3), in place."""
    h, w = image.shape[:2]
    c = cell_px(w)
    if c > h:
        raise ValueError(f"a {w}x{h} picture is too small for the stamp")
    for i, bit in enumerate(_bits(stamp_ms(capture_s))):
        image[:c, i * c : (i + 1) * c] = WHITE if bit else BLACK


def read(image: NDArray[np.uint8]) -> int | None:
    """The stamp's milliseconds, or None when there is none (or it does not check)."""
    h, w = image.shape[:2]
    c = cell_px(w)
    if c > h:
        return None
    q = max(1, c // 4)
    strip = image[q : c - q].astype(np.float32)
    luma = strip.mean(axis=-1) if strip.ndim == 3 else strip
    means = [float(luma[:, i * c + q : (i + 1) * c - q].mean()) for i in range(CELLS)]
    white, black = means[0], means[1]
    if white - black < 48:  # no markers: a picture without a stamp
        return None
    cut = 0.5 * (white + black)
    word = 0
    for m in means[MARKERS:]:
        word = (word << 1) | (m > cut)
    ms, check = word >> CHECK_BITS, word & 0xFF
    return ms if check == check_byte(ms) else None


def age_ms(stamp: int, now_s: float) -> float:
    """How long before ``now_s`` (time.monotonic) the stamped picture was taken, across the wrap."""
    d = (stamp_ms(now_s) - stamp) % WRAP
    return float(d if d < WRAP // 2 else d - WRAP)
