"""Extrinsic calibration of one camera from one image of the chessboard on the table."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from app.vision.camera_file import Board, CameraFile, Intrinsics
from app.vision.errors import BoardNotFoundError
from app.vision.geometry import invert_rigid, project, rigid_from_rvec

F64 = NDArray[np.float64]

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)


@dataclass(frozen=True)
class Calibration:
    """A camera's pose from the board: ``board_T_cam`` and ``base_T_cam`` (4x4, metres)."""

    board_T_cam: F64
    base_T_cam: F64
    reprojection_error_px: float  # RMS over the inner corners
    corners_px: F64  # (N, 2), in the board's object-point order

    @property
    def cam_T_board(self) -> F64:
        return invert_rigid(self.board_T_cam)

    @property
    def cam_T_base(self) -> F64:
        return invert_rigid(self.base_T_cam)


def _find_corners(gray: NDArray[np.uint8], pattern: tuple[int, int]) -> F64 | None:
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    found, corners = cv2.findChessboardCorners(gray, pattern, flags=flags)
    if not found:
        # The sector-based detector copes better with blur and uneven light; it is slower,
        # so it is only the fallback.
        found, corners = cv2.findChessboardCornersSB(
            gray, pattern, flags=cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if not found:
            return None
        return np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    pts = np.asarray(corners, dtype=np.float32).reshape(-1, 1, 2)
    # Search window well inside one square, so neighbouring corners don't pull on each other.
    spacing = float(np.min(np.linalg.norm(np.diff(pts.reshape(-1, 2), axis=0), axis=1)))
    half = int(np.clip(0.3 * spacing, 2, 10))
    cv2.cornerSubPix(gray, pts, (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return np.asarray(pts, dtype=np.float64).reshape(-1, 2)


def _parity_contrast(gray: NDArray[np.uint8], corners: F64, board: Board) -> float:
    """Mean grey of the squares that should be white minus those that should be black.

    Positive when ``corners`` are in the board's object-point order, negative when the
    detector started from the opposite corner (a 180° turn flips the colour pattern of an
    odd x even board). Squares are sampled at their centres through the board homography.
    """
    w, h = board.inner_corners
    obj = board.object_points()[:, :2] / board.square_m
    hom, _ = cv2.findHomography(obj, corners)
    if hom is None:
        return 0.0
    jj, ii = np.mgrid[0 : h - 1, 0 : w - 1]
    centres = np.stack([ii.ravel() + 0.5, jj.ravel() + 0.5], axis=1)
    px = cv2.perspectiveTransform(centres.reshape(-1, 1, 2), hom).reshape(-1, 2)
    cols = np.clip(np.rint(px[:, 0]).astype(int), 0, gray.shape[1] - 1)
    rows = np.clip(np.rint(px[:, 1]).astype(int), 0, gray.shape[0] - 1)
    values = cv2.GaussianBlur(gray, (5, 5), 0)[rows, cols].astype(np.float64)
    black = ((ii + jj) % 2 == 0).ravel()  # the square diagonal to the origin's inside is black
    return float(values[~black].mean() - values[black].mean())


def _solve(corners: F64, board: Board, intr: Intrinsics) -> tuple[F64, float]:
    obj = board.object_points()
    ok, rvec, tvec = cv2.solvePnP(
        obj, corners, intr.matrix(), intr.dist_array(), flags=cv2.SOLVEPNP_IPPE
    )
    if not ok:
        return np.full((4, 4), np.nan), float("inf")
    rvec, tvec = cv2.solvePnPRefineLM(obj, corners, intr.matrix(), intr.dist_array(), rvec, tvec)
    cam_t_board = rigid_from_rvec(rvec, tvec)
    resid = project(cam_t_board, obj, intr) - corners
    return cam_t_board, float(np.sqrt(np.mean(np.sum(resid**2, axis=1))))


def calibrate(
    image_bgr: NDArray[np.uint8], camera: CameraFile, *, image_name: str = "image"
) -> Calibration:
    """Pose of the camera from the chessboard: find corners, refine sub-pixel, solve PnP.

    The corner order is normalised before solving, because OpenCV may start from any corner:
    the colour pattern decides between a corner and its opposite, and the requirement that
    the camera looks at the board from its -z side (from above the table) rejects the
    mirrored order.

    Raises:
        BoardNotFoundError: the board is not (fully) visible or ``inner_corners`` is wrong.
    """
    board, intr = camera.board, camera.intrinsics
    w, h = board.inner_corners
    gray = np.asarray(
        cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY) if image_bgr.ndim == 3 else image_bgr,
        dtype=np.uint8,
    )
    corners = _find_corners(gray, (w, h))
    if corners is None:
        raise BoardNotFoundError(
            f"chessboard {w}x{h} not found in image {image_name}; check inner_corners and "
            "that the board is fully visible"
        )
    if _parity_contrast(gray, corners, board) < 0:
        corners = corners[::-1].copy()
    cam_t_board, err = _solve(corners, board, intr)
    if invert_rigid(cam_t_board)[2, 3] > 0:  # camera below the board: rows came mirrored
        corners = corners.reshape(h, w, 2)[::-1].reshape(-1, 2).copy()
        cam_t_board, err = _solve(corners, board, intr)
    board_t_cam = invert_rigid(cam_t_board)
    if not np.isfinite(err) or board_t_cam[2, 3] > 0:
        raise BoardNotFoundError(
            f"chessboard {w}x{h} in image {image_name}: no consistent pose (camera must look "
            "at the board from above the table); check inner_corners and the intrinsics"
        )
    return Calibration(
        board_T_cam=board_t_cam,
        base_T_cam=board.pose() @ board_t_cam,
        reprojection_error_px=err,
        corners_px=corners,
    )
