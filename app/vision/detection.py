"""Colour segmentation: find each configured object's blob in an image.

HSV thresholds carry the robustness to lighting: hue and saturation hardly change with the
gain or a gradient across the image, so the value floor can stay low (dim side faces of a
cube must still count, see :mod:`app.vision.positioning`). Then opening removes speckle,
closing bridges thin gaps (e.g. an occluding wire), the largest connected component is kept
and replaced by its convex hull: the objects are convex, so the hull restores notches left
by small occlusions or specular spots.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from app.vision.camera_file import ObjectSpec
from app.vision.geometry import polygon_centroid_area

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]

_OPEN = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))
_CLOSE = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
_MERGE_GAP_PX = 6  # pieces of one object split by a thin occluder are at most this far apart


@dataclass(frozen=True)
class Blob:
    """One object's image region."""

    hull: F64  # (M, 2) convex hull through the outermost pixel centres
    centroid: F64  # (2,) area centroid of the hull polygon
    area_px: float  # area of the region the hull's pixels cover
    mask: U8  # the filled hull inside the blob's bounding box, for sampling depth
    origin: tuple[int, int]  # image column, row of the mask's top-left pixel
    touches_border: bool  # cut off by the image edge: position unreliable

    def pixels(self, *, erode: int = 0) -> NDArray[np.int64]:
        """(N, 2) column, row of the region's pixels, optionally ``erode`` px inside its edge."""
        m = self.mask
        if erode > 0:
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * erode + 1, 2 * erode + 1))
            m = np.asarray(
                cv2.erode(m, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0), dtype=np.uint8
            )
        rows, cols = np.nonzero(m)
        return np.stack([cols + self.origin[0], rows + self.origin[1]], axis=1).astype(np.int64)


def to_hsv(image_bgr: U8) -> U8:
    hsv: U8 = np.asarray(cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV), dtype=np.uint8)
    return hsv


def color_mask(hsv: U8, spec: ObjectSpec, *, value_floor: int | None = None) -> U8:
    """Pixels inside the object's HSV range; a hue range with low > high wraps through 0.

    ``value_floor`` replaces the range's lower value bound (for growing into shadow).
    """
    lo = list(spec.hsv_low)
    hi = list(spec.hsv_high)
    if value_floor is not None:
        lo[2] = value_floor
    if lo[0] <= hi[0]:
        return np.asarray(
            cv2.inRange(hsv, np.array(lo, np.uint8), np.array(hi, np.uint8)), np.uint8
        )
    a = cv2.inRange(hsv, np.array(lo, np.uint8), np.array((179, hi[1], hi[2]), np.uint8))
    b = cv2.inRange(hsv, np.array((0, lo[1], lo[2]), np.uint8), np.array(hi, np.uint8))
    return np.asarray(cv2.bitwise_or(a, b), dtype=np.uint8)


def _clean(mask: U8) -> U8:
    mask = np.asarray(cv2.morphologyEx(mask, cv2.MORPH_OPEN, _OPEN), dtype=np.uint8)
    return np.asarray(cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _CLOSE), dtype=np.uint8)


def find_blob(hsv: U8, spec: ObjectSpec) -> Blob | None:
    """The object's region, or None when nothing of at least ``min_area_px`` matches.

    Two thresholds, as in hysteresis edge detection: the configured range finds the object
    (the largest component, plus pieces split off it by a thin occluder), then the region
    grows into connected pixels of the same hue and saturation but only a third of the
    value floor. So a cube's side face in deep shadow still belongs to its silhouette,
    while dark noise elsewhere, whose hue is random, never seeds a blob.
    """
    mask = _clean(color_mask(hsv, spec))
    n, labels_raw, stats_raw, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    labels = np.asarray(labels_raw, dtype=np.int32)
    stats = np.asarray(stats_raw, dtype=np.int32)
    if n <= 1:
        return None
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[best, cv2.CC_STAT_AREA] < spec.min_area_px:
        return None
    parts = _nearby_parts(labels, stats, best)
    region, (ox, oy) = _grow_into_shadow(hsv, spec, labels, stats, parts)
    ys, xs = np.nonzero(region)
    pts = np.stack([xs + ox, ys + oy], axis=1).astype(np.int32)
    hull = cv2.convexHull(pts.reshape(-1, 1, 2)).reshape(-1, 2)
    x, y = (int(v) for v in pts.min(axis=0))
    x1, y1 = (int(v) + 1 for v in pts.max(axis=0))
    filled = np.zeros((y1 - y, x1 - x), dtype=np.uint8)
    cv2.fillConvexPoly(filled, hull - np.array([x, y], dtype=np.int32), 255)
    # The hull runs through boundary pixel centres, half a pixel inside the region's edge:
    # add that rim (Steiner's formula) so the area compares with a model silhouette.
    centroid, area = polygon_centroid_area(hull)
    area += 0.5 * cv2.arcLength(hull.reshape(-1, 1, 2), True) + np.pi / 4
    hh, ww = mask.shape
    border = x <= 0 or y <= 0 or x1 >= ww or y1 >= hh
    return Blob(
        hull=hull.astype(np.float64),
        centroid=centroid,
        area_px=area,
        mask=filled,
        origin=(x, y),
        touches_border=border,
    )


def _grow_into_shadow(
    hsv: U8, spec: ObjectSpec, labels: NDArray[np.int32], stats: NDArray[np.int32], parts: list[int]
) -> tuple[NDArray[np.bool_], tuple[int, int]]:
    """The core components plus connected same-colour pixels down to a third of the value
    floor, inside a window around the core; returns the region and the window's origin."""
    x0 = int(stats[parts, cv2.CC_STAT_LEFT].min())
    y0 = int(stats[parts, cv2.CC_STAT_TOP].min())
    x1 = int((stats[parts, cv2.CC_STAT_LEFT] + stats[parts, cv2.CC_STAT_WIDTH]).max())
    y1 = int((stats[parts, cv2.CC_STAT_TOP] + stats[parts, cv2.CC_STAT_HEIGHT]).max())
    m = max(x1 - x0, y1 - y0) // 2 + 2
    rows = slice(max(y0 - m, 0), y1 + m)
    cols = slice(max(x0 - m, 0), x1 + m)
    core = np.isin(labels[rows, cols], parts)
    floor = max(8, spec.hsv_low[2] // 3)
    loose = np.asarray(
        cv2.morphologyEx(
            color_mask(hsv[rows, cols], spec, value_floor=floor), cv2.MORPH_OPEN, _OPEN
        ),
        dtype=np.uint8,
    )
    loose[core] = 255
    _, grown_raw = cv2.connectedComponents(loose, connectivity=8)
    grown = np.asarray(grown_raw, dtype=np.int32)
    keep = np.unique(grown[core])
    return np.isin(grown, keep[keep > 0]), (cols.start, rows.start)


def _nearby_parts(labels: NDArray[np.int32], stats: NDArray[np.int32], best: int) -> list[int]:
    """The largest component plus sizeable ones within a few pixels of it (a wire or a
    finger across a cube splits its blob; the pieces belong together)."""
    g = _MERGE_GAP_PX
    x, y, w, h = (int(stats[best, k]) for k in range(4))
    r0, c0 = max(y - g, 0), max(x - g, 0)
    region = labels[r0 : y + h + g, c0 : x + w + g]
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * g + 1, 2 * g + 1))
    grown = cv2.dilate((region == best).astype(np.uint8), kernel) > 0
    near = {int(v) for v in np.unique(region[grown])} - {0, best}
    big = 0.05 * stats[best, cv2.CC_STAT_AREA]
    return [best, *sorted(n for n in near if stats[n, cv2.CC_STAT_AREA] >= big)]
