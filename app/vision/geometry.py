"""Small pure helpers for rigid transforms, projection and rays (shared by vision and sim)."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.vision.camera_file import Intrinsics

Array = NDArray[np.float64]

# OpenCV's default is a fixed 5 iterations, visibly short of convergence in image corners.
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 1e-10)


def invert_rigid(t: ArrayLike) -> Array:
    """Inverse of a 4x4 rigid transform, without a general matrix inverse."""
    m = np.asarray(t, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = m[:3, :3].T
    out[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return out


def transform_points(t: ArrayLike, points: ArrayLike) -> Array:
    """Apply a 4x4 transform to (N, 3) points."""
    m = np.asarray(t, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out: Array = p @ m[:3, :3].T + m[:3, 3]
    return out


def rigid_from_rvec(rvec: ArrayLike, tvec: ArrayLike) -> Array:
    """4x4 transform from an OpenCV rotation vector and translation."""
    rot, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return out


def project(cam_t_frame: ArrayLike, points: ArrayLike, intrinsics: Intrinsics) -> Array:
    """Pixel coordinates (N, 2) of points given in some frame, with lens distortion."""
    m = np.asarray(cam_t_frame, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 1, 3)
    rvec, _ = cv2.Rodrigues(m[:3, :3])
    px, _ = cv2.projectPoints(p, rvec, m[:3, 3], intrinsics.matrix(), intrinsics.dist_array())
    out: Array = px.reshape(-1, 2).astype(np.float64)
    return out


def normalized_rays(pixels: ArrayLike, intrinsics: Intrinsics) -> Array:
    """Camera-frame ray directions (x', y', 1) through pixels, undoing lens distortion."""
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    if not any(intrinsics.dist):
        xy = (px - [intrinsics.cx, intrinsics.cy]) / [intrinsics.fx, intrinsics.fy]
    else:
        und = cv2.undistortPoints(
            px.reshape(-1, 1, 2),
            intrinsics.matrix(),
            intrinsics.dist_array(),
            criteria=UNDISTORT_CRITERIA,
        )
        xy = np.asarray(und, dtype=np.float64).reshape(-1, 2)
    return np.hstack([xy, np.ones((len(xy), 1))])


def intersect_z_plane(origin: ArrayLike, directions: ArrayLike, z: float) -> Array:
    """Where rays ``origin + t * d`` meet the plane ``z = const`` (NaN if parallel/behind)."""
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (z - o[2]) / d[:, 2]
    t = np.where(t > 0, t, np.nan)
    out: Array = o + t[:, None] * d
    return out


def polygon_centroid_area(poly: ArrayLike) -> tuple[Array, float]:
    """Area centroid and area of a simple polygon (N, 2), from its moments."""
    p = np.asarray(poly, dtype=np.float32).reshape(-1, 1, 2)
    m = cv2.moments(p)
    area = float(m["m00"])
    if area <= 1e-9:
        return np.asarray(p.reshape(-1, 2).mean(axis=0), dtype=np.float64), 0.0
    return np.array([m["m10"] / area, m["m01"] / area]), area


def rotation_angle_deg(r_a: ArrayLike, r_b: ArrayLike) -> float:
    """Angle of the rotation taking ``r_a`` to ``r_b`` (3x3), in degrees."""
    r = np.asarray(r_a, dtype=np.float64).T @ np.asarray(r_b, dtype=np.float64)
    c = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))
