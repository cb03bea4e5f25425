"""Workspace scan over REST: simulated cameras and uploaded camera files set the scene."""

from __future__ import annotations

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
    img = httpx.get(f"{live_server.url}{body['images'][0]}")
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
