"""The WebSocket protocol against a real uvicorn server, with the real ``websockets`` client."""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import threading
from typing import Any

import pytest
import websockets
from holding import hold_resets

from app.client import ConsoleClient, run_simulated_operator, ws_url
from app.control.paradigms import PRESETS
from app.devices.hardware import HardwareError

STATE_KEYS = {
    "tick", "t", "paradigm", "alpha", "guidance", "phase", "item", "tip", "desired", "goal",
    "force", "force_device", "holding", "seq_ack", "watchdog", "loop", "items", "done",
}  # fmt: skip


async def _ticking(c: ConsoleClient) -> int:
    """The loop still ticks: two state frames with increasing tick numbers."""
    a = await c.recv_type("state")
    b = await c.wait_state(lambda s: s["tick"] > a["tick"])
    return int(b["tick"])


async def _acked(c: ConsoleClient, **kw: Any) -> dict[str, Any]:
    seq = await c.command((0.0, 0.0, 0.0), device="keyboard", **kw)
    return await c.wait_state(lambda s: (s["seq_ack"] or 0) >= seq)


async def test_welcome_and_state_stream(live_server) -> None:
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        w = c.welcome
        assert w["protocol"] == 1 and w["role"] == "operator"
        assert w["rate_hz"] == 100.0 and w["watchdog_ms"] == 250.0
        assert w["scene"]["table_z"] == 0.70
        assert set(w["mappings"]) == {"haptic", "gamepad", "keyboard"}
        assert w["mappings"]["haptic"]["max_abs"] == 0.1
        assert w["can_set_paradigm"] is False
        s = await c.recv_type("state")
        assert set(s) >= STATE_KEYS
        assert s["phase"] in ("grasping", "lifting-with-item", "placing", "lifting-without-item")
        assert s["item"] == 1 and s["holding"] is None
        ticks = [(await c.recv_type("state"))["tick"] for _ in range(5)]
        assert ticks == sorted(ticks) and len(set(ticks)) == 5


async def test_commands_move_the_tip_and_are_acknowledged(live_server) -> None:
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        start = await c.recv_type("state")
        seq = 0
        for _ in range(60):  # 0.6 s of full +x on the keyboard: 6 cm/s -> ~3.6 cm
            seq = await c.command((1.0, 0.0, 0.0), device="keyboard")
            await asyncio.sleep(0.01)
        s = await c.wait_state(lambda s: s["seq_ack"] == seq)
        assert s["watchdog"] is False
        assert s["desired"][0] - start["desired"][0] > 0.02
        assert s["tip"][0] > start["tip"][0]


async def test_watchdog_holds_when_commands_stop_and_resumes(live_server) -> None:
    events: list[tuple[str, dict[str, object]]] = []
    live_server.runtime.event_sinks.append(lambda k, d: events.append((k, d)))
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        s = await _acked(c)
        assert s["watchdog"] is False
        s = await c.wait_state(lambda s: s["watchdog"], timeout=3)
        held = s["desired"]
        later = await c.wait_state(lambda x: x["tick"] >= s["tick"] + 10)
        assert later["desired"] == held  # holds still
        s = await _acked(c)
        assert s["watchdog"] is False
    async with ConsoleClient(live_server.url, live_server.operator_token, role="observer") as o:
        await o.wait_state(lambda s: s["watchdog"] and not s["operator"], timeout=3)
    kinds = [(k, d.get("on", d.get("connected"))) for k, d in events]
    assert ("watchdog", False) in kinds and ("watchdog", True) in kinds
    assert ("connection", True) in kinds and ("connection", False) in kinds


async def test_dropped_connection_holds_still(live_server) -> None:
    async with ConsoleClient(live_server.url, live_server.operator_token, role="observer") as o:
        c = ConsoleClient(live_server.url, live_server.operator_token)
        await c.connect()
        await _acked(c)
        await o.wait_state(lambda s: s["operator"] and not s["watchdog"])
        assert c.ws is not None
        c.ws.transport.abort()  # no close handshake
        await o.wait_state(lambda s: s["watchdog"] and not s["operator"], timeout=3)


async def test_tokens_and_roles(live_server) -> None:
    for path in ("/ws/operator", "/ws/observer"):
        for q in ("", "?token=wrong"):
            async with websockets.connect(f"{live_server.ws_url}{path}{q}") as ws:
                err = json.loads(await ws.recv())
                assert err["type"] == "error" and err["code"] == "unauthorized"
                with pytest.raises(websockets.ConnectionClosed) as info:
                    await ws.recv()
                assert info.value.rcvd is not None and info.value.rcvd.code == 4401
    # observers are read-only, with either token
    async with ConsoleClient(live_server.url, live_server.operator_token, role="observer") as o:
        assert o.welcome["role"] == "observer"
        await o.command((0.0, 0.0, 0.0), device="keyboard")
        err = await o.recv_type("error")
        assert err["code"] == "read_only"
        await o.set_paradigm("msae")
        assert (await o.recv_type("error"))["code"] == "read_only"  # observers only watch
        await _ticking(o)
    # the operator token may not switch paradigms; the experimenter's may
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        await c.set_paradigm("msae")
        assert (await c.recv_type("error"))["code"] == "forbidden"
    async with ConsoleClient(live_server.url, live_server.experimenter_token) as c:
        assert c.welcome["can_set_paradigm"] is True
        await c.set_paradigm("asme")
        s = await c.wait_state(lambda s: s["paradigm"] == "asme")
        assert s["alpha_target"] == [1.0, 1.0, 0.0]
        await c.set_paradigm(alpha=(0.2, 0.3, 0.4), guidance="assist-as-needed")
        s = await c.wait_state(lambda s: s["paradigm"] == "blended")
        assert s["guidance"] == "assist-as-needed"
    assert live_server.runtime.paradigm.alpha == (0.2, 0.3, 0.4)


async def test_one_operator_at_a_time_and_takeover(live_server) -> None:
    async with ConsoleClient(live_server.url, live_server.operator_token) as first:
        with pytest.raises(ConnectionError, match="operator_busy"):
            await ConsoleClient(live_server.url, live_server.operator_token).connect()
        await _acked(first)  # unaffected by the refused second one
        async with ConsoleClient(
            live_server.url, live_server.operator_token, takeover=True
        ) as second:
            err = await first.recv_type("error")
            assert err["code"] == "taken_over"
            with pytest.raises(websockets.ConnectionClosed) as info:
                while True:
                    await first.recv()
            assert info.value.rcvd is not None and info.value.rcvd.code == 4409
            s = await _acked(second)
            assert s["operator"] is True and s["watchdog"] is False
    async with ConsoleClient(live_server.url, live_server.operator_token, role="observer") as o:
        await o.wait_state(lambda s: not s["operator"], timeout=3)


def _cmd(**kw: Any) -> str:
    base: dict[str, Any] = {
        "type": "command", "seq": 1, "t": 0.0, "device": "keyboard", "mode": "rate",
        "vector": [0.0, 0.0, 0.0],
    }  # fmt: skip
    base.update(kw)
    return json.dumps(base)


BAD_FRAMES = {
    "malformed json": ("{not json", "bad_json"),
    "not an object": ("[1, 2, 3]", "bad_json"),
    "unknown type": ('{"type": "teleport"}', "unknown_type"),
    "missing type": ('{"seq": 1}', "unknown_type"),
    "unknown paradigm": ('{"type": "set_paradigm", "paradigm": "warp"}', "unknown_paradigm"),
    "alpha out of range": ('{"type": "set_paradigm", "alpha": [0, 0, 2]}', "unknown_paradigm"),
    "vector of two": (_cmd(vector=[0.0, 0.0]), "invalid"),
    "vector of strings": (_cmd(vector=["1", 0, 0]), "invalid"),
    "unknown device": (_cmd(device="joystick"), "invalid"),
    "unknown mode": (_cmd(mode="velocity"), "invalid"),
    "seq not an int": (_cmd(seq=1.5), "invalid"),
    "extra field": (_cmd(speed=3), "invalid"),
    "buttons not bools": (_cmd(buttons={"gripper": 1, "grasped": 0}), "invalid"),
    "NaN": (_cmd().replace("[0.0, 0.0, 0.0]", "[NaN, 0, 0]"), "not_finite"),
    "infinity": (_cmd().replace("[0.0, 0.0, 0.0]", "[1e999, 0, 0]"), "not_finite"),
    "ping with NaN": ('{"type": "ping", "t": NaN}', "not_finite"),
    "beyond max_abs": (_cmd(vector=[1.5, 0.0, 0.0]), "out_of_range"),
    "haptic beyond 0.1 m": (_cmd(device="haptic", vector=[0.0, 0.2, 0.0]), "out_of_range"),
    "link rate negative": (_cmd(link={"device_hz": -1.0, "state_age_ms": 1.0}), "invalid"),
    "link age a string": (_cmd(link={"device_hz": 1000.0, "state_age_ms": "4"}), "invalid"),
    "link with extra": (_cmd(link={"device_hz": 1.0, "state_age_ms": 1.0, "x": 1}), "invalid"),
    "oversized": (_cmd(pad="x" * 10_000), "too_large"),
    "deeply nested": ("[" * 3000 + "]" * 3000, "too_large"),
}


@pytest.mark.parametrize("name", list(BAD_FRAMES))
async def test_bad_input_gets_an_error_and_changes_nothing(live_server, name: str) -> None:
    frame, code = BAD_FRAMES[name]
    async with ConsoleClient(live_server.url, live_server.experimenter_token) as c:
        before = await _acked(c)
        await c.send(frame)
        err = await c.recv_type("error")
        assert err["code"] == code, err
        assert err["message"]
        await _ticking(c)
        after = await _acked(c)  # the connection still works
        assert after["paradigm"] == before["paradigm"]
        assert after["seq_ack"] == c.seq
    assert live_server.runtime.running


async def test_a_bridges_device_rate_and_state_age_are_shown_and_recorded(live_server) -> None:
    """A command's optional ``link`` reaches every client's state frame (the Link card) and is
    recorded as a ``device_link`` event, at most once a second; without it the frames say
    ``null``, and so they do once the bridge has gone."""
    events: list[dict[str, object]] = []
    live_server.runtime.event_sinks.append(
        lambda kind, data: events.append(data) if kind == "device_link" else None
    )
    link = {"device_hz": 998.5, "state_age_ms": 4.25}
    async with ConsoleClient(live_server.url, live_server.experimenter_token, role="observer") as o:
        async with ConsoleClient(live_server.url, live_server.operator_token) as c:
            s = await _acked(c)
            assert s["operator_link"] is None
            for _ in range(5):
                s = await _acked(c, link=link)
            assert s["operator_link"] == link
            seen = await o.wait_state(lambda s: s["operator_link"] is not None)
            assert seen["operator_link"] == link
        gone = await o.wait_state(lambda s: not s["operator"])
        assert gone["operator_link"] is None
    assert len(events) == 1 and {k: events[0][k] for k in link} == link


async def test_binary_frames_are_refused(live_server) -> None:
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        assert c.ws is not None
        await c.ws.send(b"\x00\x01")
        assert (await c.recv_type("error"))["code"] == "bad_frame"
        await _acked(c)


async def test_flood_is_rate_limited_and_survived(live_server) -> None:
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        frame = json.dumps({"type": "ping", "t": 1.0})
        assert c.ws is not None
        for _ in range(3000):  # far beyond the 500-frame burst, all at once
            await c.ws.send(frame)
        err = await c.recv_type("error", timeout=10)
        assert err["code"] == "rate_limited"
        await asyncio.sleep(0.6)  # let the bucket refill
        await _acked(c)
        await _ticking(c)
    assert live_server.runtime.running


async def test_ping_pong_echoes_t(live_server) -> None:
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        await c.send({"type": "ping", "t": 12345.5})
        pong = await c.recv_type("pong")
        assert pong["t"] == 12345.5 and isinstance(pong["server_t"], float)


async def test_buttons_events_and_sample_sinks(live_server) -> None:
    rt = live_server.runtime
    samples: list[Any] = []
    events: list[tuple[str, dict[str, object]]] = []

    def broken(_: Any) -> None:
        raise RuntimeError("a faulty sink")

    rt.sample_sinks.extend([broken, samples.append])
    rt.event_sinks.extend([lambda k, d: 1 / 0, lambda k, d: events.append((k, d))])
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        await _acked(c, gripper=True, grasped=False)
        s = await _acked(c, gripper=True, grasped=True)
        assert s["gripper"] is True and s["grasped"] is True
        s = await _acked(c)  # no buttons: levels stay
        assert s["gripper"] is True
        await _ticking(c)
    buttons = [d for k, d in events if k == "button"]
    assert (buttons[0]["gripper"], buttons[0]["grasped"]) == (True, False)
    assert buttons[-1]["grasped"] is True
    assert rt.sink_errors > 0 and rt.running
    assert len(samples) >= 3
    steps = [b.t - a.t for a, b in itertools.pairwise(samples)]
    assert all(abs(d - 0.01) < 1e-9 for d in steps)  # one sample per tick, none skipped
    assert all(math.isfinite(x.lateness_ms) and x.lateness_ms >= 0 for x in samples)
    assert any(x.gripper for x in samples)


async def test_reset_and_set_paradigm_hooks(live_server) -> None:
    rt = live_server.runtime
    events: list[tuple[str, dict[str, object]]] = []
    rt.event_sinks.append(lambda k, d: events.append((k, d)))
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        for _ in range(30):
            await c.command((1.0, 0.0, 0.0), device="keyboard", gripper=True, grasped=True)
            await asyncio.sleep(0.01)
        moved = await c.wait_state(lambda s: s["desired"][0] > 0.005)
        assert moved["gripper"]
        rt.set_paradigm(PRESETS["assist-as-needed"])
        s = await c.wait_state(lambda s: s["guidance"] == "assist-as-needed")
        assert abs(s["desired"][0] - moved["desired"][0]) < 0.05  # bumpless
        rt.reset(paradigm=PRESETS["msae"], seed=1)
        await c.recv_type("resetting")  # first: the loop stands still until "reset"
        await c.recv_type("reset")
        s = await c.wait_state(lambda s: s["paradigm"] == "msae")
        assert s["gripper"] is False and s["grasped"] is False  # the operator's buttons reset
        assert abs(s["desired"][0]) < 0.01 and s["t"] < 0.5
    assert ("paradigm", "assist-as-needed") in [(k, d.get("name")) for k, d in events]
    snap = rt.snapshot()
    assert snap["type"] == "state" and snap["paradigm"] == "msae"


def test_ws_url() -> None:
    assert ws_url("http://h:1", "operator", "t k") == "ws://h:1/ws/operator?token=t+k"
    assert ws_url("https://h", "observer", "x", hz="5") == "wss://h/ws/observer?token=x&hz=5"


async def test_observers_are_decimated(live_server) -> None:
    async with ConsoleClient(
        live_server.url, live_server.operator_token, role="observer", hz=25
    ) as o:
        assert o.welcome["state_hz"] == 25.0
        a = await o.recv_type("state")
        b = await o.recv_type("state")
        assert b["tick"] - a["tick"] >= 4


@pytest.mark.slow
async def test_a_whole_trial_through_the_socket(live_server) -> None:
    """The simulated expert completes a mostly-autonomous trial over the WebSocket."""
    rt = live_server.runtime
    done: list[dict[str, object]] = []
    rt.event_sinks.append(lambda k, d: done.append(d) if k == "task_done" else None)
    rt.reset(paradigm=PRESETS["mostly-autonomous"], seed=0)
    last = await run_simulated_operator(
        live_server.url, live_server.operator_token, operator="expert", seed=0, max_time_s=90
    )
    assert last["done"] is True and last["phase"] == "done"
    assert done, "task_done event"
    assert all(s == "placed" or "target" in s or s for s in last["item_status"])


async def test_a_failed_reset_says_why_and_the_loop_goes_on(live_server, monkeypatch) -> None:
    """A reset whose robot does not come back (here its tracker is silent) ends with a
    ``reset_failed`` error that says why, instead of ``reset``; the loop keeps ticking."""
    rt = live_server.runtime

    def silent(**_: object) -> object:
        raise HardwareError("no tip from the tracker for 2.0 s: is it connected?")

    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        tick = (await c.recv_type("state"))["tick"]
        monkeypatch.setattr(rt.world, "reset", silent)
        with pytest.raises(HardwareError):
            rt.reset(paradigm=PRESETS["msae"])
        await c.recv_type("resetting")
        err = await c.recv_type("error")
        assert err["code"] == "reset_failed" and "tracker" in err["message"]
        after = await c.wait_state(lambda s: s["tick"] > tick + 5)
        assert after["paradigm"] != "msae"  # nothing of the failed reset took effect


async def test_a_console_that_connects_during_a_reset_hears_of_it(live_server, monkeypatch) -> None:
    """While a reset holds the loop (the hardware on its way back to its start pose, here a
    reset held until the test lets it go), a new connection's welcome says ``resetting``."""
    rt = live_server.runtime
    gate = hold_resets(monkeypatch, rt.world)
    reset = threading.Thread(target=rt.reset, kwargs={"paradigm": rt.paradigm})
    reset.start()
    try:
        for _ in range(2000):  # (until the thread has begun its reset; a guard, not a bound)
            if rt.resets_running:
                break
            await asyncio.sleep(0.01)
        assert rt.resets_running == 1
        async with ConsoleClient(live_server.url, live_server.operator_token) as c:
            assert c.welcome["resetting"] is True
    finally:
        gate.set()
        await asyncio.to_thread(reset.join, 30.0)
    assert rt.resets_running == 0
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        assert c.welcome["resetting"] is False
