"""Synthetic RGB-D cameras: output format, determinism, geometry of the depth.

The rendering time is a figure of ``python -m bench --only vision``, never asserted here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.core.scene import Scene
from app.vision.camera_file import load_camera_file
from app.vision.synthetic import SimBoard, default_rig, render_rig, render_view, write_sim_dataset


def test_four_views_of_the_right_format() -> None:
    views = render_rig(Scene(), seed=1)
    assert [v.camera.name for v in views] == ["cam_1", "cam_2", "cam_3", "cam_4"]
    for v in views:
        assert v.image.shape == (720, 1280, 3) and v.image.dtype == np.uint8
        assert v.depth_mm.shape == (720, 1280) and v.depth_mm.dtype == np.uint16
        assert v.camera_file.image_size == (1280, 720)


def test_same_seed_same_images_other_seed_differs() -> None:
    a = render_rig(Scene(), seed=3)
    b = render_rig(Scene(), seed=3)
    c = render_rig(Scene(), seed=4)
    for va, vb, vc in zip(a, b, c, strict=True):
        assert np.array_equal(va.image, vb.image) and np.array_equal(va.depth_mm, vb.depth_mm)
        assert not np.array_equal(va.image, vc.image)


def test_depth_is_z_depth_of_table_and_cube_top() -> None:
    scene = Scene()
    cam = default_rig()[0]
    view = render_view(scene, cam, seed=2)
    cam_t_base = np.linalg.inv(cam.base_T_cam)
    points = {
        "table": np.array([0.0, 0.25, scene.table_z]),
        "cube top": np.array(scene.item_grasp_point(1)),
    }
    for what, p in points.items():
        u, v = np.rint(cam.project([p])[0]).astype(int)
        patch = view.depth_mm[v - 2 : v + 3, u - 2 : u + 3].astype(float)
        expected_mm = 1000 * (cam_t_base[:3, :3] @ p + cam_t_base[:3, 3])[2]
        assert abs(np.median(patch) - expected_mm) < 3.0, (what, np.median(patch), expected_mm)


def test_default_board_clear_of_the_default_objects() -> None:
    scene, board = Scene(), SimBoard()
    hx, hy = board.paper_half_extent()
    for o in scene.items:
        reach = scene.cube_size / 2
        assert abs(o.xy[0]) - reach > hx or abs(o.xy[1]) - reach > hy, o.name
    for o in scene.targets:
        dx = max(abs(o.xy[0]) - hx, 0.0)
        dy = max(abs(o.xy[1]) - hy, 0.0)
        assert np.hypot(dx, dy) > scene.target_radius, o.name


def test_hidden_objects_and_covered_board_are_not_drawn() -> None:
    scene = Scene()
    cam = default_rig()[0]
    full = render_view(scene, cam, seed=5)
    bare = render_view(scene, cam, seed=5, hidden={"item_1"}, board_visible=False)
    u, v = np.rint(cam.project([scene.item_grasp_point(0)])[0]).astype(int)
    assert full.image[v, u, 1] < 0.5 * bare.image[v, u, 1]  # red cube (low green) gone
    bu, bv = np.rint(cam.project([[0.0, 0.0, scene.table_z]])[0]).astype(int)
    assert bare.image[bv - 20 : bv + 20, bu - 20 : bu + 20].std() < 15  # no checkerboard


def test_write_sim_dataset(tmp_path: Path) -> None:
    paths = write_sim_dataset(Scene(), tmp_path, seed=0)
    assert len(paths) == 4
    for cam_json, img, depth in paths:
        cam = load_camera_file(cam_json)
        assert cam.board.inner_corners == (9, 6)
        assert img.stat().st_size > 10_000 and depth.stat().st_size > 10_000
    assert (tmp_path / "scene.json").exists()
