"""Workspace scan over REST: simulated cameras and uploaded camera files set the scene."""

from __future__ import annotations

import json
import math
from pathlib import Path

import httpx

from app.core.scene import Scene


def test_simulated_scan_sets_the_scene(live_server) -> None:  # type: ignore[no-untyped-def]
    before = Scene.model_validate(httpx.get(f"{live_server.url}/api/scene").json())
    r = httpx.post(
        f"{live_server.url}/api/workspace/scan/simulated?seed=2",
        headers=live_server.experimenter_headers,
        timeout=60,
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["missing"] == [] and len(body["cameras"]) == 4
    after = Scene.model_validate(httpx.get(f"{live_server.url}/api/scene").json())
    for a, b in zip((*after.items, *after.targets), (*before.items, *before.targets), strict=True):
        assert math.dist(a.xy, b.xy) < 0.003 and a.xy != b.xy  # scanned, so not bit-identical
    img = httpx.get(
        f"{live_server.url}{body['images'][0]}", headers=live_server.experimenter_headers
    )
    assert img.status_code == 200 and img.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_uploaded_scan_and_its_errors(live_server, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from app.vision.cli import main as vision_main

    assert vision_main(["vision", "render-sim", str(tmp_path), "--seed", "1"]) == 0
    cams = sorted(tmp_path.glob("cam_?.json"))
    files = [("cameras", (c.name, c.read_bytes(), "application/json")) for c in cams]
    files += [
        ("images", (c.stem + ".png", c.with_suffix(".png").read_bytes(), "image/png")) for c in cams
    ]
    url = f"{live_server.url}/api/workspace/scan"
    r = httpx.post(url, files=files, headers=live_server.experimenter_headers, timeout=60)
    assert r.status_code == 200, r.text
    assert set(r.json()["objects"]) == {"item_1", "item_2", "target_1", "target_2"}

    assert httpx.post(url, files=files, timeout=60).status_code == 401
    bad = [("cameras", ("c.json", b'{"intrinsics": {"fx": "x"}}', "application/json"))]
    bad += [("images", ("i.png", cams[0].with_suffix(".png").read_bytes(), "image/png"))]
    r = httpx.post(url, files=bad, headers=live_server.experimenter_headers, timeout=60)
    assert r.status_code == 422 and "intrinsics" in r.json()["detail"]
    mismatched = files[:1] + files[len(cams) : len(cams) + 2]
    r = httpx.post(url, files=mismatched, headers=live_server.experimenter_headers, timeout=60)
    assert r.status_code == 422 and "one image" in r.json()["detail"]


def test_uncertain_object_is_flagged_and_left_where_it_was(live_server, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """One camera whose view of the red cube is half hidden: the endpoint says uncertain, with
    the reason, and does not move the cube; the by-hand red range gets a warning."""
    import cv2
    import numpy as np

    from app.vision.cli import main as vision_main

    assert vision_main(["vision", "render-sim", str(tmp_path), "--seed", "1"]) == 0
    scene = Scene.model_validate_json((tmp_path / "scene.json").read_text())
    cam = json.loads((tmp_path / "cam_1.json").read_text())
    cam["objects"]["item_1"].update(hsv_low=[0, 120, 90], hsv_high=[8, 255, 255])
    img = cv2.imread(str(tmp_path / "cam_1.png"))
    from app.vision.synthetic import default_rig

    u, v = default_rig()[0].project([scene.item_center(0)])[0]
    half = int(0.5 * 900 * scene.cube_size / 0.75)
    x0, y0 = int(u + 0.2 * half), int(v - 2 * half)
    cv2.rectangle(img, (x0, y0), (x0 + 2 * half, y0 + 4 * half), (115, 118, 120), -1)
    ok, png = cv2.imencode(".png", img)
    assert ok
    before = Scene.model_validate(httpx.get(f"{live_server.url}/api/scene").json())
    files = [
        ("cameras", ("cam_1.json", json.dumps(cam).encode(), "application/json")),
        ("images", ("cam_1.png", np.asarray(png).tobytes(), "image/png")),
    ]
    r = httpx.post(
        f"{live_server.url}/api/workspace/scan",
        files=files,
        headers=live_server.experimenter_headers,
        timeout=60,
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert "item_1" not in body["objects"] and "item_1" in body["uncertain"], body
    flagged = body["uncertain"]["item_1"]
    assert "over the 3 mm target" in flagged["reason"] and flagged["uncertainty_mm"]["xy"] > 3
    assert body["details"]["item_1"]["uncertain"] is True
    assert any("item_1" in w and "across the wrap" in w for w in body["warnings"])
    after = Scene.model_validate(body["scene"])
    assert after.items[0].xy == before.items[0].xy  # not moved to a doubtful position
    assert math.dist(after.items[1].xy, scene.items[1].xy) < 0.003
