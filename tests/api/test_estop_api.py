"""The emergency stop over REST and the WebSocket, against a real server: who may raise and
clear it, the ``estop`` of every state frame and of /api/health, and the trial's record."""

from __future__ import annotations

import asyncio
import json

import httpx
import pytest

from app.client import ConsoleClient


def _auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def test_raise_read_and_clear_over_rest(live_server) -> None:  # type: ignore[no-untyped-def]
    url = f"{live_server.url}/api/estop"
    op, ex = _auth(live_server.operator_token), _auth(live_server.experimenter_token)
    assert httpx.get(url).status_code == 401
    assert httpx.post(url).status_code == 401
    assert httpx.get(url, headers=op).json() == {
        "estop": False,
        "reason": None,
        "by": None,
        "since_t": None,
    }
    r = httpx.post(url, headers=op, json={"reason": "cube fell off the table"})
    assert r.status_code == 200
    body = r.json()
    assert body["estop"] is True and body["by"] == "operator"
    assert body["reason"] == "cube fell off the table" and isinstance(body["t"], float)
    again = httpx.post(url, headers=ex)  # no body: allowed, and idempotent
    assert again.status_code == 200 and again.json() == body
    got = httpx.get(url, headers=ex).json()
    assert got == {"estop": True, "reason": body["reason"], "by": "operator", "since_t": body["t"]}
    assert httpx.get(f"{live_server.url}/api/health").json()["estop"] == got
    assert httpx.delete(url).status_code == 401
    assert httpx.delete(url, headers=op).status_code == 403  # the operator cannot lift it
    assert httpx.get(url, headers=op).json()["estop"] is True
    r = httpx.delete(url, headers=ex)
    assert r.status_code == 200 and r.json() == {"estop": False}
    assert httpx.get(f"{live_server.url}/api/health").json()["estop"]["estop"] is False


@pytest.mark.parametrize(
    "body",
    [{"reason": "x" * 201}, {"reason": 3}, {"reason": "ok", "extra": 1}],
)
def test_a_bad_body_is_refused_and_raises_nothing(live_server, body) -> None:  # type: ignore[no-untyped-def]
    url = f"{live_server.url}/api/estop"
    r = httpx.post(url, headers=_auth(live_server.operator_token), json=body)
    assert r.status_code == 422
    assert live_server.runtime.estop.on is False


async def test_the_operator_socket_raises_it_and_the_observer_cannot(live_server) -> None:  # type: ignore[no-untyped-def]
    url, token = live_server.url, live_server.operator_token
    async with ConsoleClient(url, token, role="observer") as o:
        await o.send({"type": "estop"})
        err = await o.recv_type("error")
        assert err["code"] == "read_only"
        state = await o.recv_type("state")
        assert state["estop"] is False
        keys = list(state)
        assert keys[keys.index("watchdog") + 1] == "estop"
    async with ConsoleClient(url, token) as c:
        await c.send({"type": "estop", "reason": "ok", "force": 1})
        assert (await c.recv_type("error"))["code"] == "invalid"
        await c.send({"type": "estop", "reason": "x" * 201})
        assert (await c.recv_type("error"))["code"] == "invalid"
        await c.send({"type": "estop", "reason": "from the socket"})
        s = await c.wait_state(lambda s: s["estop"])
        start = s["desired"]
        seq = 0
        for _ in range(20):  # commands are heard, not applied
            seq = await c.command((1.0, 0.0, 0.0), device="keyboard")
            await asyncio.sleep(0.01)
        s = await c.wait_state(lambda s: s["seq_ack"] == seq)
        assert s["estop"] is True and s["desired"] == start
    got = live_server.runtime.estop
    assert got.on and got.reason == "from the socket" and got.by == "operator"
    r = httpx.delete(f"{url}/api/estop", headers=_auth(live_server.experimenter_token))
    assert r.status_code == 200
    async with ConsoleClient(url, token) as c:
        s = await c.wait_state(lambda s: not s["estop"])
        for _ in range(30):
            seq = await c.command((1.0, 0.0, 0.0), device="keyboard")
            await asyncio.sleep(0.01)
        s = await c.wait_state(lambda s: s["seq_ack"] == seq)
        assert s["desired"][0] > start[0] + 0.005  # driving again


def test_a_trial_that_saw_an_estop_says_so(live_server) -> None:  # type: ignore[no-untyped-def]
    ex = _auth(live_server.experimenter_token)
    with httpx.Client(base_url=live_server.url, headers=ex, timeout=10) as c:
        pid = c.post("/api/participants", json={"code": "ES1", "expertise": "naive"}).json()["id"]
        session = c.post(
            "/api/sessions",
            json={"participant_id": pid, "paradigms": ["msae"], "trials_per_paradigm": 2},
        ).json()
        first, second = (t["id"] for t in session["schedule"])
        assert c.post(f"/api/trials/{first}/start").status_code == 200
        assert c.get(f"/api/trials/{first}").json()["metrics"]["estops"] == 0
        c.post("/api/estop", json={"reason": "drill"})
        c.delete("/api/estop")
        c.post("/api/estop", json={"reason": "again"})
        assert c.get(f"/api/trials/{first}").json()["metrics"]["estops"] == 2  # live
        c.delete("/api/estop")
        ended = c.post(f"/api/trials/{first}/stop").json()
        assert ended["metrics"]["estops"] == 2
        assert c.get(f"/api/trials/{first}").json()["metrics"]["estops"] == 2  # stored
        assert c.post(f"/api/trials/{second}/start").status_code == 200
        assert c.post(f"/api/trials/{second}/stop").json()["metrics"]["estops"] == 0
    from sqlalchemy import create_engine, text

    engine = create_engine(live_server.database_url)
    with engine.connect() as conn:
        rows = conn.execute(
            text("SELECT data FROM events WHERE kind = 'estop' AND trial_id = :t"), {"t": first}
        ).all()
    engine.dispose()
    events = [json.loads(r[0]) for r in rows]
    assert [(e["on"], e["reason"]) for e in events] == [
        (True, "drill"),
        (False, "drill"),
        (True, "again"),
        (False, "again"),
    ]
    assert all(e["by"] == "experimenter" and isinstance(e["t"], float) for e in events)
