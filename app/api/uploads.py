"""Upload limits, checked before anything is decoded: bytes, files, and the pixel count an image
header declares (a 62 kB PNG can declare 8000x8000, 3.9 GB once decoded).

Documented in docs/studies-api.md ("Endpoints"); past a limit the answer is 413 (too many
bytes or files) or 422 (an image that declares too many pixels, or that is no PNG or JPEG),
each naming the limit.
"""

from __future__ import annotations

import struct

MAX_CAMERAS = 8
MAX_IMAGE_BYTES = 16 << 20  # one colour or depth image
MAX_CAMERA_FILE_BYTES = 64 << 10  # one camera file (JSON intrinsics and pose)
MAX_FILES = 3 * MAX_CAMERAS  # a camera file, an image and a depth image per camera
# the whole multipart body (FastAPI's max_body_size on the route: 413 past it)
MAX_UPLOAD_BYTES = MAX_CAMERAS * (2 * MAX_IMAGE_BYTES + MAX_CAMERA_FILE_BYTES) + (1 << 20)
MAX_PIXELS = 4096 * 4096  # 16.8 MP per image; a 4K camera frame is 8.3 MP

_PNG = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers (baseline, progressive, ...): not DHT (C4), JPG (C8), DAC (CC)
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


class UploadRejected(ValueError):
    """An upload past a limit; ``status`` is 413 or 422."""

    def __init__(self, message: str, *, status: int) -> None:
        super().__init__(message)
        self.status = status


def image_size(data: bytes) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR or a JPEG's start-of-frame; ValueError otherwise."""
    if data.startswith(_PNG):
        if len(data) < 24 or data[12:16] != b"IHDR":
            raise ValueError("a PNG without its IHDR header")
        width, height = struct.unpack(">II", data[16:24])
        return int(width), int(height)
    if data.startswith(b"\xff\xd8"):
        i = 2
        while i + 4 <= len(data):
            if data[i] != 0xFF:
                raise ValueError("a JPEG with a broken marker")
            marker = data[i + 1]
            if marker == 0xFF:  # fill byte
                i += 1
                continue
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                i += 2
                continue
            (length,) = struct.unpack(">H", data[i + 2 : i + 4])
            if marker in _SOF:
                if i + 9 > len(data):
                    break
                height, width = struct.unpack(">HH", data[i + 5 : i + 9])
                return int(width), int(height)
            i += 2 + length
        raise ValueError("a JPEG without a frame header")
    raise ValueError("not a PNG or JPEG image")


def check_image(data: bytes, *, name: str) -> None:
    """Refuse ``data`` (:class:`UploadRejected`) past the byte or pixel limits, from its header."""
    if len(data) > MAX_IMAGE_BYTES:
        raise UploadRejected(f"{name}: {len(data)} bytes, over {MAX_IMAGE_BYTES}", status=413)
    try:
        width, height = image_size(data)
    except ValueError as exc:
        raise UploadRejected(f"{name}: {exc}", status=422) from None
    if width <= 0 or height <= 0 or width * height > MAX_PIXELS:
        raise UploadRejected(
            f"{name}: declares {width}x{height} pixels; the limit is {MAX_PIXELS} pixels",
            status=422,
        )
