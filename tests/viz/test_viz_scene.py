"""The viser scene: frames, geometry from a snapshot, and a real viser server drawing it."""

from __future__ import annotations

import httpx
import pytest

from app.config import Settings
from app.live.runtime import Runtime
from app.viz.scene import BASE_HEIGHT, SceneView, force_to_world, frame_geometry, to_world


def test_world_frame_is_base_frame_rotated_about_x() -> None:
    assert to_world((0.0, 0.0, 0.0)) == (0.0, 0.0, BASE_HEIGHT)
    assert to_world((0.1, 0.2, 0.70)) == pytest.approx((0.1, -0.2, 0.06))
    assert force_to_world((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)


def test_geometry_follows_the_snapshot() -> None:
    rt = Runtime(settings=Settings(experimenter_token="e", operator_token="o"))
    g = frame_geometry(rt.snapshot())
    tip = to_world(rt.snapshot()["tip_true"])  # type: ignore[arg-type]
    assert tuple(g["body"][0]) == (0.0, 0.0, BASE_HEIGHT)
    assert tuple(g["body"][1]) == pytest.approx(tip, abs=1e-6)
    assert len(g["items"]) == 2
    snap = dict(rt.snapshot(), force=[2.0, 0.0, 0.0])
    g = frame_geometry(snap)
    assert g["force_n"] == 2.0
    assert g["arrow"][0][1][0] > g["arrow"][0][0][0]  # the blue arrow points along +x


async def test_viser_serves_and_updates(free_port) -> None:
    rt = Runtime(settings=Settings(experimenter_token="e", operator_token="o"))
    port = free_port()
    view = SceneView(rt, host="127.0.0.1", port=port, hz=60)
    view.start()
    try:
        r = httpx.get(f"http://127.0.0.1:{port}/", timeout=5)
        assert r.status_code == 200 and "<html" in r.text.lower()
        frames = view.frames
        view.update()  # no tick since: nothing to redraw
        assert view.frames == frames
        rt.step(now=rt.clock())
        view.update()
        assert view.frames == frames + 1
        tip = to_world(rt.snapshot()["tip_true"])  # type: ignore[arg-type]
        assert tuple(view._h["tip"].position) == pytest.approx(tip, abs=1e-6)
    finally:
        await view.stop()
