"""Errors raised by the vision pipeline; every message says what to do about it."""

from __future__ import annotations


class VisionError(Exception):
    """Base class: anything the user can fix (a file, an image, the board placement)."""


class CameraFileError(VisionError):
    """The camera file is not JSON or a field is wrong; ``field`` names it."""

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class ImageReadError(VisionError):
    """An image or depth file cannot be decoded, or its size does not fit the camera."""


class BoardNotFoundError(VisionError):
    """The calibration chessboard was not found in an image."""
