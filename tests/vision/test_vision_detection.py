"""Colour segmentation details: wrapped red hue, minimum area, convex fill."""

from __future__ import annotations

import cv2
import numpy as np

from app.vision.camera_file import ObjectSpec
from app.vision.detection import find_blob, to_hsv


def _image_with_square(bgr: tuple[int, int, int], *, size: int = 40) -> np.ndarray:
    img = np.full((200, 300, 3), 150, dtype=np.uint8)
    img[80 : 80 + size, 100 : 100 + size] = bgr
    return img


def test_wrapped_red_range_catches_both_ends_of_the_hue_circle() -> None:
    spec = ObjectSpec(hsv_low=(170, 100, 40), hsv_high=(8, 255, 255), height_m=0.03)
    for bgr in ((30, 30, 220), (60, 20, 220), (20, 60, 220)):  # hue ~0, ~175, ~5
        blob = find_blob(to_hsv(_image_with_square(bgr)), spec)
        assert blob is not None, bgr
        assert np.allclose(blob.centroid, (119.5, 99.5), atol=0.01)
    green = find_blob(to_hsv(_image_with_square((40, 200, 40))), spec)
    assert green is None


def test_small_speckles_are_ignored() -> None:
    spec = ObjectSpec(hsv_low=(50, 100, 40), hsv_high=(70, 255, 255), height_m=0.0, min_area_px=60)
    assert find_blob(to_hsv(_image_with_square((40, 200, 40), size=6)), spec) is None
    blob = find_blob(to_hsv(_image_with_square((40, 200, 40), size=12)), spec)
    assert blob is not None and abs(blob.area_px - 144) < 3


def test_hull_fills_a_notch_from_an_occluder() -> None:
    spec = ObjectSpec(hsv_low=(50, 100, 40), hsv_high=(70, 255, 255), height_m=0.0)
    img = _image_with_square((40, 200, 40))
    cv2.line(img, (100, 100), (139, 100), (150, 150, 150), 3)  # a wire across the square
    blob = find_blob(to_hsv(img), spec)
    assert blob is not None
    assert abs(blob.area_px - 1600) < 20
    assert np.allclose(blob.centroid, (119.5, 99.5), atol=0.3)
