"""Replay of a recorded trial in the 3D view, driven through the REST API."""

from __future__ import annotations

import time

import httpx
import pytest
from viser_client import viser_watcher

from app.viz.geometry import frame_geometry, to_world
from app.viz.replay import Replay


def _recorded_trial(c: httpx.Client) -> int:
    pid = c.post("/api/participants", json={"code": "R1", "expertise": "expert"}).json()["id"]
    body = {"participant_id": pid, "paradigms": ["mostly-autonomous"], "trials_per_paradigm": 1}
    trial = c.post("/api/sessions", json=body).json()["schedule"][0]["id"]
    assert c.post(f"/api/trials/{trial}/start").status_code == 200
    # the autonomous command moves the tip: at least 1.5 s of trial time (150 recorded ticks),
    # however slowly a loaded machine ticks
    deadline = time.monotonic() + 60
    while c.get(f"/api/trials/{trial}").json()["metrics"]["execution_time_s"] < 1.5:
        assert time.monotonic() < deadline, "the trial did not reach 1.5 s"
        time.sleep(0.05)
    assert c.post(f"/api/trials/{trial}/stop").status_code == 200
    return int(trial)


def _shown_tip(view) -> tuple[float, ...]:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + 30  # a bound on the wait (a loaded machine), not on speed
    while time.monotonic() < deadline:
        time.sleep(0.1)  # the view task redraws at up to 60 Hz
        tip = tuple(float(v) for v in view._h["tip"].position)
        if view.replay is None or view._tick == -1 - view.replay.index:
            return tip
    raise AssertionError("the 3D view did not redraw")


def test_replay_shows_the_recorded_tip_and_returns_to_live(live_server_factory, free_port) -> None:  # type: ignore[no-untyped-def]
    server = live_server_factory(viser_port=free_port())
    view = server.app.state.scene_view
    with httpx.Client(base_url=server.url, headers=server.experimenter_headers) as c:
        trial = _recorded_trial(c)
        r = c.post(f"/api/trials/{trial}/replay")
        assert r.status_code == 200, r.text
        status = r.json()
        assert status["replaying"] and status["trial_id"] == trial and status["samples"] > 100
        samples = view.replay.samples
        with viser_watcher(view.port):  # the view redraws only while somebody watches
            for t in (0.0, 1.0):
                shown = c.put("/api/replay", json={"t": t}).json()["t"]
                assert shown == pytest.approx(t, abs=0.011)
                expected = frame_geometry(samples[view.replay.index])["tip"]
                assert _shown_tip(view) == pytest.approx(expected)
        assert to_world(samples[0].tip_true) != to_world(samples[-1].tip_true)  # it moved
        assert c.put("/api/replay", json={"t": -1}).status_code == 422
        assert c.delete("/api/replay").json() == {"replaying": False}
        assert c.put("/api/replay", json={"t": 0.5}).status_code == 409
        assert httpx.put(f"{server.url}/api/replay", json={"t": 0.5}).status_code == 401


def test_the_view_draws_only_while_somebody_watches(live_server_factory, free_port) -> None:  # type: ignore[no-untyped-def]
    """With no browser on the 3D view, nothing is drawn however long the loop ticks (an idle
    console drew for nobody at 10 % of a core); a browser that connects is drawn for."""
    server = live_server_factory(viser_port=free_port())
    view, rt = server.app.state.scene_view, server.runtime
    frames, tick = view.frames, rt.latest().tick
    deadline = time.monotonic() + 60  # a bound on the wait, not on speed
    while rt.latest().tick < tick + 100:
        assert time.monotonic() < deadline, "the loop did not tick"
        time.sleep(0.05)
    assert view.frames == frames  # 100 ticks, 60 frames' worth at 100 Hz: none drawn
    with viser_watcher(view.port):
        while view.frames < frames + 5:
            assert time.monotonic() < deadline + 60, "the view was not drawn for its watcher"
            time.sleep(0.05)
    tick = rt.latest().tick  # and once it has gone, no more
    while view.server.get_clients():
        assert time.monotonic() < deadline + 90, "viser kept the watcher"
        time.sleep(0.05)
    # a redraw that began while the watcher was there may still be finishing: the loop's next
    # look at a tick comes after it, and sees nobody
    looked = view.looks
    while view.looks < looked + 2:
        assert time.monotonic() < deadline + 120, "the redraw loop stopped looking"
        time.sleep(0.05)
    frames = view.frames
    while rt.latest().tick < tick + 100:
        time.sleep(0.05)
    assert view.frames == frames


def test_replay_needs_the_view_and_a_recording(live_server) -> None:  # type: ignore[no-untyped-def]
    with httpx.Client(base_url=live_server.url, headers=live_server.experimenter_headers) as c:
        r = c.post("/api/trials/1/replay")
        assert r.status_code == 409 and "3D view is off" in r.json()["detail"]
    with pytest.raises(ValueError, match="no recorded samples"):
        Replay(7, [])
