"""Network injection in the live server, with real HTTP and WebSocket clients: who may set it,
what is refused (naming the field), the frames that say it is on, commands that arrive late
and still meet the watchdog, and an emergency stop that never waits for the channel."""

from __future__ import annotations

import asyncio
import json

import httpx

from app.client import ConsoleClient


def _auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def test_read_and_set_with_the_experimenter_token_only(live_server) -> None:  # type: ignore[no-untyped-def]
    url = f"{live_server.url}/api/network"
    op, ex = _auth(live_server.operator_token), _auth(live_server.experimenter_token)
    assert httpx.get(url).status_code == 401
    got = httpx.get(url, headers=op).json()
    assert got["active"] is False and got["command_delay_ms"] == 0.0
    body = {"command_delay_ms": 80, "state_delay_ms": 40, "jitter_ms": 5, "loss": 0.01}
    assert httpx.put(url, json=body).status_code == 401
    assert httpx.put(url, headers=op, json=body).status_code == 403
    events: list[tuple[str, dict[str, object]]] = []
    live_server.runtime.event_sinks.append(lambda kind, data: events.append((kind, data)))
    r = httpx.put(url, headers=ex, json=body)
    assert r.status_code == 200, r.text
    assert r.json()["active"] is True and r.json()["state_delay_ms"] == 40.0
    assert httpx.get(url, headers=op).json()["command_delay_ms"] == 80.0
    assert [d["command_delay_ms"] for k, d in events if k == "network"] == [80.0]  # recorded
    r = httpx.put(url, headers=ex, json={})  # all zero: the direct link again
    assert r.status_code == 200 and r.json()["active"] is False


BAD = [
    ('{"command_delay_ms": -1}', "command_delay_ms"),
    ('{"state_delay_ms": NaN}', "state_delay_ms"),
    ('{"jitter_ms": Infinity}', "jitter_ms"),
    ('{"state_delay_ms": 1e9}', "state_delay_ms"),
    ('{"loss": 1}', "loss"),
    ('{"loss": -0.5}', "loss"),
    ('{"delay": 5}', "delay"),
]


def test_a_bad_value_is_a_422_naming_the_field(live_server) -> None:  # type: ignore[no-untyped-def]
    headers = {**_auth(live_server.experimenter_token), "Content-Type": "application/json"}
    for content, field in BAD:  # one server for all: each server costs a second to start
        r = httpx.put(f"{live_server.url}/api/network", headers=headers, content=content)
        assert r.status_code == 422, (content, r.text)
        assert field in r.text, (content, r.text)
        assert live_server.runtime.network.active is False


async def test_late_commands_meet_the_watchdog_and_the_estop_is_never_delayed(live_server) -> None:  # type: ignore[no-untyped-def]
    url, ex = f"{live_server.url}/api/network", _auth(live_server.experimenter_token)
    slow = {"command_delay_ms": 10_000, "state_delay_ms": 0}
    async with httpx.AsyncClient() as http:
        assert (await http.put(url, headers=ex, json=slow)).status_code == 200
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        seq = await c.command((0.0, 0.0, 0.05))
        # the frames say injection is on; the command is on its way, so nothing is heard yet:
        # the loop holds as for a silent operator (the watchdog), and nothing is acknowledged
        s = await c.wait_state(lambda m: "network" in m, timeout=30)
        assert s["network"]["command_delay_ms"] == 10_000.0 and s["network"]["active"] is True
        for _ in range(5):
            s = await c.recv_type("state", timeout=30)
            assert s["watchdog"] is True and s["seq_ack"] != seq
        await c.send({"type": "estop", "reason": "late link"})
        s = await c.wait_state(lambda m: m["estop"] is True, timeout=30)
        status = live_server.runtime.network_status()
        assert status["commands_sent"] == 1  # the command, not the stop
        assert live_server.runtime.estop.on is True
    # the connection went: what it sent never arrives after it (the server drops it once it has
    # handled the close, which a loaded machine did after the client returned: a bound on the
    # wait, not on speed)
    for _ in range(300):
        if live_server.runtime.network_status()["commands_in_flight"] == 0:
            break
        await asyncio.sleep(0.1)
    assert live_server.runtime.network_status()["commands_in_flight"] == 0


async def test_a_delayed_command_is_applied_once_it_arrives(live_server) -> None:  # type: ignore[no-untyped-def]
    url, ex = f"{live_server.url}/api/network", _auth(live_server.experimenter_token)
    async with httpx.AsyncClient() as http:
        r = await http.put(url, headers=ex, json={"command_delay_ms": 30, "state_delay_ms": 30})
        assert r.status_code == 200
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        seq = 0
        for _ in range(400):  # a steady stream, as a console sends; until one is acknowledged
            seq = await c.command((0.0, 0.0, 0.05))
            s = await c.recv_type("state", timeout=30)
            if s["seq_ack"] is not None and not s["watchdog"]:
                break
        assert s["seq_ack"] is not None and s["seq_ack"] <= seq
    status = live_server.runtime.network_status()
    assert status["commands_sent"] >= 1 and status["states_sent"] >= 1


def test_a_trial_records_its_channel_and_keeps_it(live_server) -> None:  # type: ignore[no-untyped-def]
    ex = _auth(live_server.experimenter_token)
    spec = {"command_delay_ms": 50, "state_delay_ms": 50, "jitter_ms": 0, "loss": 0}
    with httpx.Client(base_url=live_server.url, headers=ex, timeout=30) as c:
        assert c.put("/api/network", json=spec).status_code == 200
        pid = c.post("/api/participants", json={"code": "NW1", "expertise": "naive"}).json()["id"]
        session = c.post(
            "/api/sessions",
            json={"participant_id": pid, "paradigms": ["msae"], "trials_per_paradigm": 1},
        ).json()
        trial = session["schedule"][0]["id"]
        assert c.post(f"/api/trials/{trial}/start").status_code == 200
        r = c.put("/api/network", json={})  # a running trial keeps the channel it began with
        assert r.status_code == 409, r.text
        assert c.post(f"/api/trials/{trial}/stop").status_code == 200
    from sqlalchemy import create_engine, text

    engine = create_engine(live_server.database_url)
    with engine.connect() as conn:
        rows = conn.execute(
            text("SELECT data FROM events WHERE kind = 'network' AND trial_id = :t"), {"t": trial}
        ).all()
    engine.dispose()
    events = [json.loads(r[0]) for r in rows]
    assert [(e["command_delay_ms"], e["active"]) for e in events] == [(50.0, True)]
