"""End-to-end accuracy of the workspace scan on synthetic cameras, and its error paths.

Tolerance: 3 mm in x and y, 5 mm in z (the z of the detected face) when depth is used.
Each assertion message carries the measured errors.
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from app.core.scene import Scene
from app.vision.camera_file import Intrinsics
from app.vision.errors import ImageReadError, VisionError
from app.vision.scan import CameraInput, annotate, apply_to_scene, locate, scan_simulated
from app.vision.synthetic import RenderedView, default_rig, render_rig


def test_default_layout_four_cameras(
    scene: Scene, default_views: list[RenderedView], kit: SimpleNamespace
) -> None:
    colour_only = locate(kit.inputs(default_views, depth=False))
    kit.assert_accurate(colour_only, scene, check_z=True, label="colour only")
    with_depth = locate(kit.inputs(default_views))
    kit.assert_accurate(with_depth, scene, check_z=True, label="with depth")
    assert all(p.z_from_depth for p in with_depth.objects.values())
    assert not any(p.z_from_depth for p in colour_only.objects.values())


def test_each_camera_alone(
    scene: Scene, default_views: list[RenderedView], kit: SimpleNamespace
) -> None:
    for view in default_views:
        result = locate(kit.inputs([view]))
        kit.assert_accurate(result, scene, check_z=True, label=view.camera.name)


@pytest.mark.parametrize("layout_seed", [11, 12, 13])
def test_random_layouts_with_turned_cubes(
    scene: Scene, kit: SimpleNamespace, layout_seed: int
) -> None:
    rng = np.random.default_rng(layout_seed)
    moved = kit.random_layout(rng, scene)
    yaws = {o.name: float(rng.uniform(0, np.pi / 2)) for o in moved.items}
    views = render_rig(moved, seed=layout_seed, yaws=yaws)
    result = locate(kit.inputs(views))
    kit.assert_accurate(result, moved, check_z=True, label=f"layout {layout_seed} yaws {yaws}")


def test_lens_distortion_is_modelled(scene: Scene, kit: SimpleNamespace) -> None:
    lens = Intrinsics(fx=900, fy=900, cx=640, cy=360, dist=(-0.08, 0.03, 0.0005, -0.0003, 0.0))
    views = render_rig(scene, seed=51, cameras=default_rig(intrinsics=lens))
    result = locate(kit.inputs(views))
    kit.assert_accurate(result, scene, check_z=True, label="distorted lens")
    assert all(c.reprojection_error_px < 0.2 for c in result.cameras)


def test_lighting_changes(
    scene: Scene, kit: SimpleNamespace, lit_views: tuple[str, list[RenderedView]]
) -> None:
    label, views = lit_views
    result = locate(kit.inputs(views))
    kit.assert_accurate(result, scene, check_z=True, label=label)


def test_occlusion_patch_over_a_cube(
    scene: Scene, default_views: list[RenderedView], kit: SimpleNamespace
) -> None:
    view = default_views[0]
    centre = view.camera.project([scene.item_center(0)])[0]
    half = 0.5 * 900 * scene.cube_size / 0.75  # about half the cube's size in the image
    img = view.image.copy()
    x0, y0 = int(centre[0] + 0.2 * half), int(centre[1] - 2 * half)
    cv2.rectangle(img, (x0, y0), (x0 + int(2 * half), y0 + int(4 * half)), (115, 118, 120), -1)
    patched = [dataclasses.replace(view, image=img), *default_views[1:]]
    result = locate(kit.inputs(patched))
    kit.assert_accurate(result, scene, check_z=True, label="occluded")
    det = result.cameras[0].detections["item_1"]
    assert det.estimate is not None and det.estimate.area_ratio < 0.85, det
    # On its own the occluded view cannot support the target: it is flagged, not presented.
    alone = locate(kit.inputs(patched[:1]))
    assert "item_1" not in alone.positions() and "item_1" in alone.uncertain
    assert "cam_1: blob covers" in alone.uncertain["item_1"], alone.uncertain
    fused = alone.objects["item_1"]
    err = np.hypot(*(fused.position[:2] - kit.truth(scene)["item_1"][:2]))
    assert kit.XY_TOL_M < err <= fused.xy_uncertainty_m, (err, fused)


def test_object_not_seen_is_missing_and_the_rest_located(
    scene: Scene, kit: SimpleNamespace
) -> None:
    views = render_rig(scene, seed=31, hidden={"item_2"})
    result = locate(kit.inputs(views))
    assert result.missing == ["item_2"]
    errs = kit.errors_mm(result, scene)
    assert set(errs) == {"item_1", "target_1", "target_2"}
    assert all(exy <= 3.0 and ez <= 5.0 for exy, ez in errs.values()), errs
    assert all(c.detections["item_2"].status == "not seen" for c in result.cameras)
    assert result.to_json()["missing"] == ["item_2"]


def test_implausible_depth_is_ignored_with_a_note(
    scene: Scene, default_views: list[RenderedView], kit: SimpleNamespace
) -> None:
    # a depth scaled 10 % too large puts the faces far from their configured heights
    views = [
        dataclasses.replace(v, depth_mm=(v.depth_mm * 1.1).astype(np.uint16)) for v in default_views
    ]
    result = locate(kit.inputs(views))
    kit.assert_accurate(result, scene, check_z=True, label="bad depth")
    assert not any(p.z_from_depth for p in result.objects.values())
    notes = result.to_json()["cameras"][0]["depth_notes"]
    assert "depth ignored" in notes["item_1"] and "aligned" in notes["item_1"]


def test_unreadable_images(default_views: list[RenderedView]) -> None:
    view = default_views[0]
    with pytest.raises(VisionError, match="no cameras given"):
        locate([])
    with pytest.raises(ImageReadError, match=r"cannot decode image junk\.png"):
        locate([CameraInput(camera=view.camera_file, image=b"\x89PNG garbage", name="junk.png")])
    with pytest.raises(ImageReadError, match="cannot decode depth image"):
        locate(
            [CameraInput(camera=view.camera_file, image=view.image_png(), depth=b"nope", name="c")]
        )
    with pytest.raises(ImageReadError, match="16-bit"):
        locate(
            [CameraInput(camera=view.camera_file, image=view.image_png(), depth=view.image_png())]
        )
    small = cv2.resize(view.image, (640, 360))
    with pytest.raises(ImageReadError, match="image_size 1280x720"):
        locate([CameraInput(camera=view.camera_file, image=small, name="small")])
    no_size = view.camera_file.model_copy(update={"image_size": None})
    with pytest.raises(ImageReadError, match="aligned"):
        locate([CameraInput(camera=no_size, image=small, depth=view.depth_mm, name="small")])


def test_from_bytes_and_json_shape(scene: Scene, default_views: list[RenderedView]) -> None:
    cams = [
        CameraInput.from_bytes(
            v.camera_file.model_dump_json(), v.image_png(), v.depth_png(), name=v.camera.name
        )
        for v in default_views[:2]
    ]
    data = locate(cams).to_json()
    assert set(data) >= {"objects", "cameras", "missing"}
    assert sorted(data["objects"]) == ["item_1", "item_2", "target_1", "target_2"]
    assert all(len(xyz) == 3 for xyz in data["objects"].values())
    assert [c["name"] for c in data["cameras"]] == ["cam_1", "cam_2"]
    assert all(c["reprojection_error_px"] < 0.2 for c in data["cameras"])


def test_apply_to_scene_moves_located_objects_only(scene: Scene, kit: SimpleNamespace) -> None:
    moved = scene.with_positions({"item_1": (-0.2, -0.2), "target_2": (-0.2, 0.2)})
    result, views = scan_simulated(moved, seed=41)
    assert len(views) == 4
    # pretend target_1 was not found: it must keep the (old) position of the given scene
    del result.objects["target_1"]
    updated = apply_to_scene(scene, result)
    pos = {o.name: o.xy for o in (*updated.items, *updated.targets)}
    assert np.allclose(pos["item_1"], (-0.2, -0.2), atol=kit.XY_TOL_M)
    assert np.allclose(pos["target_2"], (-0.2, 0.2), atol=kit.XY_TOL_M)
    assert np.allclose(pos["item_2"], scene.items[1].xy, atol=kit.XY_TOL_M)
    assert pos["target_1"] == scene.targets[0].xy
    assert updated.table_z == scene.table_z


def test_annotated_png(default_views: list[RenderedView], kit: SimpleNamespace) -> None:
    result = locate(kit.inputs(default_views[:2]))
    png = annotate(default_views[1].image_png(), result, camera=1)
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == default_views[1].image.shape
    assert np.any(img != default_views[1].image)
