"""From a blob in one calibrated camera to the object's 3D position.

Why not the ray through the blob centroid to the top-face plane: the blob of a cube is
its whole silhouette (top face plus one or two side faces), and its centroid is not the
image of the top-face centre. For the simulated rig (3 cm cubes, cameras at 45° elevation)
that ray lands 9–21 mm from the cube. Detecting only the top face would need the faces told
apart by brightness, which depends on the lighting.

Instead we use a geometric fact: a cube (any box) is symmetric about its centre, and so
is its silhouette under an affine camera, whose area centroid is then exactly the image of
the box centre, whatever the cube's yaw and whichever faces are visible. So the ray goes
through the silhouette centroid to the plane *half-way up the object* (``height_m / 2``
above the table): 0.26–0.37 mm from the truth on the same images. The residual perspective
bias (the near half looks bigger) is removed by projecting a model of the object at the
estimate and subtracting the offset between its silhouette centroid and its projected
centre; two or three fixed-point iterations converge.

With a depth image (uint16 millimetres of z-depth along the optical axis, pixel-aligned with
the colour image, 0 = no reading), the blob's pixels are back-projected, the top face is
taken as the highest cluster of their heights above the table, and that measured height
replaces the configured one for both the reported z and the mid-height plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from app.vision.calibration import Calibration
from app.vision.camera_file import CameraFile, ObjectSpec
from app.vision.detection import Blob
from app.vision.geometry import (
    intersect_z_plane,
    normalized_rays,
    polygon_centroid_area,
    project,
    transform_points,
)

F64 = NDArray[np.float64]

_MIN_DEPTH_PIXELS = 20
_DEPTH_TRUST_M = 0.015
_AREA_RATIO_LIMITS = (0.4, 2.5)  # outside: the blob is not (mostly) this object


@dataclass(frozen=True)
class CameraEstimate:
    """One camera's view of one object.

    ``position`` is in the base frame: the object's vertical axis at the height of its
    detected face (cube: top-face centre; disc: its centre on the table).
    """

    position: F64
    face_height_m: float  # above the table
    z_from_depth: bool
    sigma_m: float  # ground distance of one pixel at the object: relative uncertainty
    area_ratio: float  # blob area / expected silhouette area (1 if no model)
    weight: float
    silhouette_px: F64 | None  # model silhouette at the estimate, for drawing
    rejected: str | None = None
    depth_note: str | None = None  # why a given depth image was not used


def _silhouette(
    xy: F64, spec: ObjectSpec, face_h: float, cal: Calibration, camera: CameraFile
) -> F64 | None:
    """Model outline in the image for the object at board-frame ``xy`` (yaw 0)."""
    size = spec.footprint
    if size is None:
        return None
    if spec.kind == "box":
        half = 0.5 * size
        pts = np.array(
            [
                [xy[0] + sx * half, xy[1] + sy * half, z]
                for sx in (-1, 1)
                for sy in (-1, 1)
                for z in (0.0, -face_h)
            ]
        )
    else:
        a = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
        r = 0.5 * size
        pts = np.stack(
            [xy[0] + r * np.cos(a), xy[1] + r * np.sin(a), np.full_like(a, -face_h)], axis=1
        )
    px = project(cal.cam_T_board, pts, camera.intrinsics)
    hull = cv2.convexHull(px.astype(np.float32).reshape(-1, 1, 2)).reshape(-1, 2)
    return np.asarray(hull, dtype=np.float64)


def _face_height(heights: F64) -> float:
    """Height of the highest flat cluster (the top face) among back-projected pixels."""
    est = float(np.median(heights[heights > np.percentile(heights, 98) - 0.008]))
    for _ in range(3):
        near = heights[np.abs(heights - est) < 0.008]
        spread = 1.4826 * float(np.median(np.abs(near - est))) if len(near) else 0.0
        window = 2.5 * max(spread, 0.0015)
        near = heights[np.abs(heights - est) < window]
        if len(near) == 0:
            break
        est = float(np.median(near))
    return est


def _depth_face_height(
    blob: Blob, depth_m: F64, cal: Calibration, camera: CameraFile
) -> float | None:
    pix = blob.pixels(erode=2)
    if len(pix) < _MIN_DEPTH_PIXELS:
        pix = blob.pixels()
    z = depth_m[pix[:, 1], pix[:, 0]]
    ok = z > 0
    if int(ok.sum()) < _MIN_DEPTH_PIXELS:
        return None
    pts_cam = normalized_rays(pix[ok].astype(np.float64), camera.intrinsics) * z[ok, None]
    heights = -transform_points(cal.board_T_cam, pts_cam)[:, 2]
    return _face_height(heights)


def estimate_position(
    blob: Blob,
    spec: ObjectSpec,
    cal: Calibration,
    camera: CameraFile,
    *,
    depth_m: F64 | None = None,
) -> CameraEstimate:
    """Locate one object from its blob in one camera (see the module docstring for why)."""
    face_h = spec.height_m
    from_depth = False
    depth_note = None
    if depth_m is not None:
        measured = _depth_face_height(blob, depth_m, cal, camera)
        if measured is None:
            depth_note = "depth ignored: too few depth readings on the object"
        elif abs(measured - face_h) > _DEPTH_TRUST_M + 0.5 * face_h:
            # Far from the configured height: a misregistered or wrong depth image is more
            # likely than a different object, so keep the geometric height.
            depth_note = (
                f"depth ignored: face measured {1000 * measured:.0f} mm above the table, "
                f"height_m says {1000 * face_h:.0f} mm; is the depth aligned and in mm?"
            )
        else:
            face_h, from_depth = measured, True
    centre_h = max(0.5 * face_h if spec.kind == "box" else face_h, 0.0)

    eye = cal.board_T_cam[:3, 3]
    rot = cal.board_T_cam[:3, :3]
    offset = np.zeros(2)
    sil: F64 | None = None
    point = np.full(3, np.nan)
    for _ in range(3):
        ray = rot @ normalized_rays(blob.centroid - offset, camera.intrinsics)[0]
        point = intersect_z_plane(eye, ray, -centre_h)[0]
        if not np.all(np.isfinite(point)):
            break
        sil = _silhouette(point[:2], spec, face_h, cal, camera)
        if sil is None:
            break
        c_sil, _ = polygon_centroid_area(sil)
        c_ref = project(cal.cam_T_board, point, camera.intrinsics)[0]
        offset = c_sil - c_ref

    if not np.all(np.isfinite(point)):
        return _rejected("the blob's ray does not meet the table (camera looking away?)")
    area_ratio = 1.0
    if sil is not None:
        _, expected = polygon_centroid_area(sil)
        area_ratio = blob.area_px / max(expected, 1e-9)
    ray_len = float(np.linalg.norm(point - eye))
    cos_inc = abs(float((point - eye)[2])) / max(ray_len, 1e-9)
    sigma = ray_len / camera.intrinsics.fx / max(cos_inc, 0.2)
    # Occlusion shrinks the blob and drags its centroid; trust such views less.
    # (The yaw-0 model is up to ~20 % off in area for a turned cube, hence the flat band.)
    quality = min(1.0, area_ratio / 0.8, 1.25 / area_ratio) ** 4
    face = transform_points(camera.board.pose(), [point[0], point[1], -face_h])[0]
    rejected = None
    if blob.touches_border:
        rejected = "cut off by the image border"
    elif not _AREA_RATIO_LIMITS[0] <= area_ratio <= _AREA_RATIO_LIMITS[1]:
        rejected = f"blob area is {area_ratio:.2f} times the expected silhouette"
    return CameraEstimate(
        position=face,
        face_height_m=face_h,
        z_from_depth=from_depth,
        sigma_m=sigma,
        area_ratio=area_ratio,
        weight=quality / sigma**2,
        silhouette_px=sil,
        rejected=rejected,
        depth_note=depth_note,
    )


def _rejected(reason: str) -> CameraEstimate:
    return CameraEstimate(
        position=np.full(3, np.nan),
        face_height_m=float("nan"),
        z_from_depth=False,
        sigma_m=float("inf"),
        area_ratio=float("nan"),
        weight=0.0,
        silhouette_px=None,
        rejected=reason,
    )
