"""Decoding colour and depth images, with errors that name the file and what is wrong.

Depth convention: a single-channel 16-bit PNG, millimetres of z-depth (distance along the
optical axis, not along the ray), pixel-aligned with the colour image (same size, same
intrinsics, as RGB-D cameras output after registration); 0 means no reading.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from app.vision.errors import ImageReadError

U8 = NDArray[np.uint8]
F64 = NDArray[np.float64]


def _decoded(data: bytes | NDArray[np.generic], flags: int, error: str) -> NDArray[np.generic]:
    """An array as it is; encoded bytes through ``cv2.imdecode``, or ``error`` if they fail."""
    if isinstance(data, np.ndarray):
        return data
    buf = np.frombuffer(data, dtype=np.uint8)
    decoded = cv2.imdecode(buf, flags) if buf.size else None
    if decoded is None:
        raise ImageReadError(error)
    return np.asarray(decoded)


def decode_image(data: bytes | U8, *, name: str = "image") -> U8:
    """A BGR uint8 image from encoded bytes (PNG, JPEG, ...) or an already decoded array."""
    img = _decoded(
        data, cv2.IMREAD_COLOR, f"cannot decode image {name}: not a PNG/JPEG image, or corrupt"
    )
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ImageReadError(
            f"image {name}: need an 8-bit colour image, got {img.dtype} {img.shape}"
        )
    if img.ndim == 2:
        img = np.asarray(cv2.cvtColor(np.asarray(img, dtype=np.uint8), cv2.COLOR_GRAY2BGR))
    out: U8 = np.ascontiguousarray(img[:, :, :3], dtype=np.uint8)
    return out


def decode_depth(
    data: bytes | NDArray[np.uint16], *, name: str = "depth", shape: tuple[int, int]
) -> F64:
    """Depth in metres (0 = no reading) from a 16-bit PNG of millimetres, checked to be
    ``shape`` (rows, cols) like its colour image."""
    raw = _decoded(
        data, cv2.IMREAD_UNCHANGED, f"cannot decode depth image {name}: not a PNG, or corrupt"
    )
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise ImageReadError(
            f"depth image {name}: need a single-channel 16-bit PNG of millimetres, "
            f"got {raw.dtype} with shape {raw.shape}"
        )
    if raw.shape != shape:
        raise ImageReadError(
            f"depth image {name} is {raw.shape[1]}x{raw.shape[0]} but its colour image is "
            f"{shape[1]}x{shape[0]}; the depth must be aligned to the colour image"
        )
    out: F64 = raw.astype(np.float64) / 1000.0
    return out
