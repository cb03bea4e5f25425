"""The viser scene: frames, geometry from a snapshot, and a real viser server drawing it."""

from __future__ import annotations

import math
from dataclasses import replace

import httpx
import pytest

from app.config import Settings
from app.episode.samples import Sample
from app.live.runtime import Runtime
from app.viz.geometry import BASE_HEIGHT, force_to_world, frame_geometry, to_world
from app.viz.replay import Replay
from app.viz.scene import SceneView


def test_world_frame_is_base_frame_rotated_about_x() -> None:
    assert to_world((0.0, 0.0, 0.0)) == (0.0, 0.0, BASE_HEIGHT)
    assert to_world((0.1, 0.2, 0.70)) == pytest.approx((0.1, -0.2, 0.06))
    assert force_to_world((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)


def test_geometry_follows_the_snapshot() -> None:
    rt = Runtime(settings=Settings(experimenter_token="e", operator_token="o"))
    g = frame_geometry(rt.latest().sample)
    tip = to_world(rt.snapshot()["tip_true"])  # type: ignore[arg-type]
    assert tuple(g["body"][0]) == (0.0, 0.0, BASE_HEIGHT)
    assert tuple(g["body"][1]) == pytest.approx(tip, abs=1e-6)
    assert len(g["items"]) == 2
    g = frame_geometry(replace(rt.latest().sample, force=(2.0, 0.0, 0.0)))
    assert g["force_n"] == 2.0
    assert g["arrow"][0][1][0] > g["arrow"][0][0][0]  # the blue arrow points along +x


def test_live_and_replay_draw_the_same_sample() -> None:
    rt = Runtime(settings=Settings(experimenter_token="e", operator_token="o"))
    recorded: list[Sample] = []
    rt.sample_sinks.append(recorded.append)
    for _ in range(3):
        rt.step(now=rt.clock())
    replay = Replay(1, recorded)
    replay.seek(replay.duration)
    assert replay.sample is rt.latest().sample and replay.tick < 0 <= rt.latest().tick
    hardware = replace(replay.sample, tip_true=(math.nan,) * 3)  # no truth: the measured tip
    assert frame_geometry(hardware)["tip"] == to_world(hardware.tip)


async def test_viser_serves_and_updates(free_port) -> None:
    rt = Runtime(settings=Settings(experimenter_token="e", operator_token="o"))
    port = free_port()
    view = SceneView(rt, port=port, hz=60)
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
