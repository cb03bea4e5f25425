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

Every estimate carries an uncertainty derived from what the image shows (see
:func:`_blob_vs_model`): the model silhouette is fitted to the blob (position and yaw), and
the pixels where blob and model disagree bound how far they can have moved the centroid. A
complete blob disagrees only along its rim (well under a pixel of shift); a blob that lacks
a face, or half its pixels because the hue range missed them, disagrees on one side and its
bound grows to the size of the error. The measured face height's distance from ``height_m``
adds its effect on the mid-height plane, and the calibration's reprojection error its own.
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
# A box's silhouette repeats every 90° of yaw; 3° steps change its outline by well under a
# pixel at the rig's scale, far below what a partial blob does.
_YAWS = np.radians(np.arange(0.0, 90.0, 3.0))
_SS = 4  # supersampling of the blob-vs-model comparison, per pixel side
# How far blur (sigma up to ~1 px) and the colour threshold can put a blob's edge from the
# object's outline, all round; a uniform offset like that moves no centroid.
_EDGE_PX = 2.0


@dataclass(frozen=True)
class CameraEstimate:
    """One camera's view of one object.

    ``position`` is in the base frame: the object's vertical axis at the height of its
    detected face (cube: top-face centre; disc: its centre on the table).
    """

    position: F64
    face_height_m: float  # above the table
    z_from_depth: bool
    sigma_m: float  # ground distance of one pixel at the object (worst direction)
    area_ratio: float  # blob area / model silhouette area (1 if no model)
    weight: float
    silhouette_px: F64 | None  # model silhouette at the estimate, for drawing
    # Uncertainties from the evidence (metres): xy of the position, z of the face.
    xy_uncertainty_m: float = float("inf")
    z_uncertainty_m: float = float("inf")
    overlap: float = float("nan")  # blob vs fitted model silhouette: intersection / union
    yaw_deg: float = 0.0  # the fitted model's yaw (boxes; board frame)
    rejected: str | None = None
    depth_note: str | None = None  # why a given depth image was not used
    uncertainty_note: str = ""  # what limits the uncertainty, in words


def _hull(px: F64) -> F64:
    hull = cv2.convexHull(px.astype(np.float32).reshape(-1, 1, 2)).reshape(-1, 2)
    return np.asarray(hull, dtype=np.float64)


def _silhouettes(
    xy: F64,
    spec: ObjectSpec,
    face_h: float,
    cal: Calibration,
    camera: CameraFile,
    yaws: NDArray[np.float64],
) -> list[F64]:
    """Model outlines in the image for the object at board-frame ``xy``, one per yaw (a disc
    has one whatever the yaw); empty without a footprint to build the model from."""
    size = spec.footprint
    if size is None:
        return []
    if spec.kind == "box":
        half = 0.5 * size
        corners = np.array([[sx, sy] for sx in (-1, 1) for sy in (-1, 1)]) * half
        c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
        gx = xy[0] + c * corners[:, 0] - s * corners[:, 1]  # (yaws, 4)
        gy = xy[1] + s * corners[:, 0] + c * corners[:, 1]
        pts = np.stack(
            [
                np.concatenate([gx, gx], axis=1),
                np.concatenate([gy, gy], axis=1),
                np.concatenate([np.zeros_like(gx), np.full_like(gx, -face_h)], axis=1),
            ],
            axis=-1,
        )  # (yaws, 8, 3)
        px = project(cal.cam_T_board, pts.reshape(-1, 3), camera.intrinsics).reshape(-1, 8, 2)
        return [_hull(p) for p in px]
    a = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    r = 0.5 * size
    ring = np.stack([xy[0] + r * np.cos(a), xy[1] + r * np.sin(a), np.full_like(a, -face_h)], 1)
    return [_hull(project(cal.cam_T_board, ring, camera.intrinsics))]


def _best_fit(blob_hull: F64, candidates: list[F64]) -> tuple[int, float]:
    """Index and intersection-over-union of the candidate outline that best covers the blob."""
    b = blob_hull.astype(np.float32)
    _, area_b = polygon_centroid_area(blob_hull)
    best, best_iou = 0, -1.0
    for k, cand in enumerate(candidates):
        inter, _ = cv2.intersectConvexConvex(b, cand.astype(np.float32))
        _, area_c = polygon_centroid_area(cand)
        iou = float(inter) / max(area_b + area_c - float(inter), 1e-9)
        if iou > best_iou:
            best, best_iou = k, iou
    return best, best_iou


def _blob_vs_model(blob: Blob, model: F64) -> tuple[float, float]:
    """How far the blob's centroid can be from the model's, in pixels, and their overlap.

    The blob is the object's silhouette S less what segmentation missed (M) plus what it
    took in extra (E), so its centroid moves from S's by
    ``(|M| (c_S - c_M) + |E| (c_E - c_S)) / |B|``, at most the first moment of M and E
    about c_S over the blob's area. M and E are estimated as the pixels where the blob and
    the model disagree. Blur and the threshold put a blob's edge up to ``_EDGE_PX`` outside
    or inside the true outline all round, which moves no centroid; so the model is first
    grown or shrunk by the offset that fits the blob best, and only what remains counts. A
    missing face, or the pixels a hue range missed, lie on one side and count in full.
    Compared on a grid ``_SS`` times finer than the image.
    """
    pad = _EDGE_PX + 2
    lo = np.floor(np.minimum(blob.hull.min(axis=0), model.min(axis=0))) - pad
    hi = np.ceil(np.maximum(blob.hull.max(axis=0), model.max(axis=0))) + pad
    w, h = (int(v) for v in (hi - lo) * _SS)
    shift = 4  # fractional bits for the polygon vertices

    def raster(poly: F64) -> NDArray[np.uint8]:
        img = np.zeros((h, w), dtype=np.uint8)
        pts = np.rint(((poly - lo + 0.5) * _SS - 0.5) * (1 << shift)).astype(np.int32)
        cv2.fillConvexPoly(img, pts.reshape(-1, 1, 2), 1, cv2.LINE_8, shift)
        return img

    b = raster(blob.hull) > 0
    m = raster(model)
    n_b = int(b.sum())
    if n_b == 0:
        return float("inf"), 0.0
    outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    inside = cv2.distanceTransform(m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    signed = np.where(m > 0, -inside, outside) / _SS  # image pixels from the outline
    offsets = np.arange(-_EDGE_PX, _EDGE_PX + 1e-9, 1.0 / _SS)
    fits = [signed <= d for d in offsets]
    grown = min(fits, key=lambda f: int((b ^ f).sum()))
    centre, _ = polygon_centroid_area(model)
    rows, cols = np.nonzero(b ^ grown)
    px = np.stack([cols, rows], axis=1) / _SS + lo - 0.5 + 0.5 / _SS
    moment = float(np.linalg.norm(px - centre, axis=1).sum()) / n_b
    return moment, int((b & grown).sum()) / max(int((b | grown).sum()), 1)


def _face_height(heights: F64) -> tuple[float, float]:
    """Height of the highest flat cluster (the top face) among back-projected pixels, and
    the standard error of that median (from the cluster's robust spread)."""
    est = float(np.median(heights[heights > np.percentile(heights, 98) - 0.008]))
    se = float("inf")
    for _ in range(3):
        near = heights[np.abs(heights - est) < 0.008]
        spread = 1.4826 * float(np.median(np.abs(near - est))) if len(near) else 0.0
        window = 2.5 * max(spread, 0.0015)
        near = heights[np.abs(heights - est) < window]
        if len(near) == 0:
            break
        est = float(np.median(near))
        # the median of n normal samples has 1.2533 times the mean's standard error
        se = 1.2533 * max(spread, 1e-6) / np.sqrt(len(near))
    return est, se


def _depth_face_height(
    blob: Blob, depth_m: F64, cal: Calibration, camera: CameraFile
) -> tuple[float, float] | None:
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
    depth_se = float("inf")
    if depth_m is not None:
        measured = _depth_face_height(blob, depth_m, cal, camera)
        if measured is None:
            depth_note = "depth ignored: too few depth readings on the object"
        elif abs(measured[0] - face_h) > _DEPTH_TRUST_M + 0.5 * face_h:
            # Far from the configured height: a misregistered or wrong depth image is more
            # likely than a different object, so keep the geometric height.
            depth_note = (
                f"depth ignored: face measured {1000 * measured[0]:.0f} mm above the table, "
                f"height_m says {1000 * face_h:.0f} mm; is the depth aligned and in mm?"
            )
        else:
            (face_h, depth_se), from_depth = measured, True
    centre_h = max(0.5 * face_h if spec.kind == "box" else face_h, 0.0)

    eye = cal.board_T_cam[:3, 3]
    rot = cal.board_T_cam[:3, :3]
    offset = np.zeros(2)
    sil: F64 | None = None
    yaw = 0.0
    point = np.full(3, np.nan)
    for _ in range(3):
        ray = rot @ normalized_rays(blob.centroid - offset, camera.intrinsics)[0]
        point = intersect_z_plane(eye, ray, -centre_h)[0]
        if not np.all(np.isfinite(point)):
            break
        yaws = _YAWS if spec.kind == "box" else np.zeros(1)
        candidates = _silhouettes(point[:2], spec, face_h, cal, camera, yaws)
        if not candidates:
            break
        k, _ = _best_fit(blob.hull, candidates)
        sil, yaw = candidates[k], float(yaws[k])
        c_sil, _ = polygon_centroid_area(sil)
        c_ref = project(cal.cam_T_board, point, camera.intrinsics)[0]
        offset = c_sil - c_ref

    if not np.all(np.isfinite(point)):
        return _rejected("the blob's ray does not meet the table (camera looking away?)")
    ray_len = float(np.linalg.norm(point - eye))
    cos_inc = abs(float((point - eye)[2])) / max(ray_len, 1e-9)
    # Ground distance of one pixel at the object, along the ray's slant (the worst direction).
    sigma = ray_len / camera.intrinsics.fx / max(cos_inc, 0.2)
    tan_inc = np.sqrt(max(1.0 - cos_inc**2, 0.0)) / max(cos_inc, 0.2)
    area_ratio, overlap, moment_px = 1.0, float("nan"), float("inf")
    if sil is not None:
        _, expected = polygon_centroid_area(sil)
        area_ratio = blob.area_px / max(expected, 1e-9)
        moment_px, overlap = _blob_vs_model(blob, sil)
    # The calibration's own residual, seen at the object's distance.
    cal_m = cal.reprojection_error_px * ray_len / camera.intrinsics.fx
    terms = {"blob vs model silhouette": moment_px * sigma, "calibration": cal_m}
    z_terms = {"calibration": cal_m}
    if from_depth:
        # Measured and configured heights should agree; whichever is wrong, the gap moves
        # the plane the ray is cut at and the reported z by that much.
        gap = abs(face_h - spec.height_m)
        plane_gap = 0.5 * gap if spec.kind == "box" else gap
        terms["measured height vs height_m"] = plane_gap * tan_inc
        z_terms["depth of the top face"] = depth_se
        z_terms["measured height vs height_m"] = gap
    xy_u = float(np.sqrt(sum(v**2 for v in terms.values())))
    z_u = float(np.sqrt(sum(v**2 for v in z_terms.values())))
    if sil is None:
        note = "no footprint_m to check the blob against, so its completeness is unknown"
    else:
        note = max(terms, key=lambda k: terms[k])
        if note == "blob vs model silhouette":
            note = f"blob covers {100 * overlap:.0f} % of the fitted model silhouette"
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
        weight=1.0 / max(xy_u if np.isfinite(xy_u) else sigma, 1e-9) ** 2,
        silhouette_px=sil,
        xy_uncertainty_m=xy_u,
        z_uncertainty_m=z_u,
        overlap=overlap,
        yaw_deg=float(np.degrees(yaw)),
        rejected=rejected,
        depth_note=depth_note,
        uncertainty_note=note,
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
