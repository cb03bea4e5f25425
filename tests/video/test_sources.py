"""Naming cameras: what no camera can be made of is refused with its name; a device that is not
there fails to open with what to check; the simulated camera renders the scene as it moves."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.core.scene import Scene
from app.video import sources
from app.video.sources import Caps, CaptureSource, SceneNow, check_source, load_cameras_file


@pytest.mark.parametrize(
    ("name", "target", "why"),
    [
        ("front", "sim:cam_9", "no simulated camera"),
        ("front", "webcam", "neither sim:cam_N"),
        ("bad name", "/dev/video0", "use letters"),
        ("", "0", "use letters"),
    ],
)
def test_a_source_no_camera_can_be_made_of_is_refused(name: str, target: str, why: str) -> None:
    with pytest.raises(ValueError, match=why):
        check_source(name, target)


def test_the_sources_a_camera_can_be(tmp_path: Path) -> None:
    for target in ("sim:cam_1", "/dev/video0", "0", "rtsp://10.0.0.5/s", "http://cam/video.mjpg"):
        check_source("c", target)
    path = tmp_path / "cams.json"
    path.write_text(json.dumps({"cameras": {"front": "/dev/video0", "sim": "sim:cam_2"}}))
    assert load_cameras_file(path) == {"front": "/dev/video0", "sim": "sim:cam_2"}
    for bad, why in (
        ("{", "not valid JSON"),
        ('{"cameras": ["x"]}', "expected"),
        ('{"cameras": {}, "extra": 1}', "unknown field"),
        ('{"cameras": {"a": "nowhere"}}', "neither"),
    ):
        path.write_text(bad)
        with pytest.raises(ValueError, match=why):
            load_cameras_file(path)
    with pytest.raises(ValueError, match="cameras file"):
        load_cameras_file(tmp_path / "missing.json")


def test_a_device_that_is_not_there_fails_to_open_saying_what_to_check() -> None:
    cam = CaptureSource("front", "/dev/video-missing", Caps())
    with pytest.raises(OSError, match="does not open: check that it exists"):
        cam.open()


def test_the_simulated_camera_renders_the_scene_as_it_moves() -> None:
    scene = Scene()
    items = tuple(scene.item_center(i) for i in range(len(scene.items)))
    now = [10.0]
    tip = [(0.0, 0.0, 0.45)]

    def world() -> SceneNow:
        return SceneNow(scene=scene, tip=tip[0], items=items, gripper=False)

    (cam,) = sources.make_sources(
        {"scene": "sim:cam_1"}, Caps(width=320, height=180, fps=10.0), world, table_z=scene.table_z
    )
    assert isinstance(cam, sources.SimCameraSource)
    cam._clock = lambda: now[0]  # the test's clock: frames come when it says
    cam.open()
    first = cam.read()
    assert first is not None and first.image.shape == (180, 320, 3) and first.capture_s == 10.0
    now[0] += 0.1
    tip[0] = (0.0, 0.0, 0.62)  # grown towards the table
    second = cam.read()
    assert second is not None and second.index == first.index + 1 and second.capture_s == 10.1
    assert not np.array_equal(first.image, second.image)  # the body moved in the picture
    cam.close()
