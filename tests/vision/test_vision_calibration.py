"""Extrinsic calibration from the chessboard recovers the simulated camera poses."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.scene import Scene
from app.vision.calibration import calibrate
from app.vision.errors import BoardNotFoundError
from app.vision.geometry import rotation_angle_deg
from app.vision.synthetic import RenderedView, render_view


def test_calibration_recovers_each_camera_pose(default_views: list[RenderedView]) -> None:
    for view in default_views:
        cal = calibrate(view.image, view.camera_file, image_name=view.camera.name)
        true = view.camera.base_T_cam
        pos_err_mm = 1000 * float(np.linalg.norm(cal.base_T_cam[:3, 3] - true[:3, 3]))
        rot_err_deg = rotation_angle_deg(cal.base_T_cam[:3, :3], true[:3, :3])
        msg = (
            f"{view.camera.name}: position error {pos_err_mm:.3f} mm, rotation error "
            f"{rot_err_deg:.4f} deg, reprojection {cal.reprojection_error_px:.3f} px"
        )
        assert pos_err_mm < 1.0, msg
        assert rot_err_deg < 0.05, msg
        assert cal.reprojection_error_px < 0.2, msg
        assert cal.corners_px.shape == (54, 2)


def test_corner_order_is_normalised_for_every_view(default_views: list[RenderedView]) -> None:
    # The four cameras see the board turned by 90° steps; the first corner must always be
    # the board's origin, so it projects to the same base-frame point from every camera.
    for view in default_views:
        cal = calibrate(view.image, view.camera_file)
        origin_px = view.camera.project([view.camera_file.board.pose()[:3, 3]])[0]
        assert np.linalg.norm(cal.corners_px[0] - origin_px) < 0.5, view.camera.name


def test_board_covered_is_reported(scene: Scene, default_views: list[RenderedView]) -> None:
    view = render_view(scene, default_views[0].camera, seed=3, board_visible=False)
    with pytest.raises(BoardNotFoundError) as exc:
        calibrate(view.image, view.camera_file, image_name="covered.png")
    msg = str(exc.value)
    assert "chessboard 9x6 not found in image covered.png" in msg
    assert "inner_corners" in msg and "fully visible" in msg


def test_wrong_inner_corners_is_reported(default_views: list[RenderedView]) -> None:
    view = default_views[1]
    board = view.camera_file.board.model_copy(update={"inner_corners": (8, 5)})
    wrong = view.camera_file.model_copy(update={"board": board})
    with pytest.raises(BoardNotFoundError, match="chessboard 8x5 not found"):
        calibrate(view.image, wrong)
