"""Issue 19, item 4: a running trial is protected (409 for reset, scene, paradigm and scans;
an interrupted trial ends at its last sample)."""

from __future__ import annotations

import json
from collections.abc import Callable
from datetime import timedelta
from typing import TYPE_CHECKING

import httpx
import websockets

from app.config import Settings
from app.study.db import SampleRow, Trial, make_engine, recover_interrupted, session_factory

if TYPE_CHECKING:
    from conftest import LiveServer  # the fixture's type (tests/conftest.py)

# a trial starts without a consent response where the settings know that rule
NO_CONSENT = {"require_consent": False} if "require_consent" in Settings.model_fields else {}


def _running_trial(server: LiveServer) -> int:
    h = server.experimenter_headers
    with httpx.Client(base_url=server.url, headers=h) as c:
        pid = c.post("/api/participants", json={"code": "G1", "expertise": "naive"}).json()["id"]
        s = c.post(
            "/api/sessions",
            json={"participant_id": pid, "paradigms": ["msae"], "trials_per_paradigm": 1},
        ).json()
        trial: int = s["schedule"][0]["id"]
        r = c.post(f"/api/trials/{trial}/start")
        assert r.status_code == 200 and r.json()["status"] == "running", r.text
    return trial


async def test_reset_scene_paradigm_and_scan_are_409_while_a_trial_runs(
    live_server_factory: Callable[..., LiveServer],
) -> None:
    server = live_server_factory(**NO_CONSENT)
    trial = _running_trial(server)
    with httpx.Client(base_url=server.url, headers=server.experimenter_headers) as c:
        scene = c.get("/api/scene").json()
        for method, path, body in [
            ("POST", "/api/reset", {}),
            ("PUT", "/api/scene", scene),
            ("PUT", "/api/paradigm", {"paradigm": "full-teleoperation"}),
            ("POST", "/api/workspace/scan/simulated", None),
        ]:
            r = c.request(method, path, json=body)
            assert r.status_code == 409, (path, r.text)
            assert f"trial {trial} is running" in r.json()["detail"]
        assert c.get("/api/paradigm").json()["name"] != "full-teleoperation"
    url = f"{server.ws_url}/ws/operator?token={server.experimenter_token}"
    async with websockets.connect(url) as ws:
        json.loads(await ws.recv())  # welcome
        await ws.send(json.dumps({"type": "set_paradigm", "paradigm": "full-teleoperation"}))
        while (msg := json.loads(await ws.recv()))["type"] != "error":
            pass
    assert msg["code"] == "trial_running"
    with httpx.Client(base_url=server.url, headers=server.experimenter_headers) as c:
        assert c.post(f"/api/trials/{trial}/stop").status_code == 200
        assert c.post("/api/reset", json={}).status_code == 200  # between trials: fine


def test_an_interrupted_trial_ends_at_its_last_sample(tmp_path: object) -> None:
    factory = session_factory(make_engine(f"sqlite:///{tmp_path}/r.sqlite"))
    from app.study.db import Participant, StudySession, now, transaction

    with transaction(factory) as s:
        p = Participant(code="I1", expertise="naive", notes="")
        s.add(p)
        s.flush()
        ss = StudySession(
            participant_id=p.id, paradigms='["msae"]', trials_per_paradigm=1,
            order="fixed", seed=0, ordinal=0,
        )  # fmt: skip
        s.add(ss)
        s.flush()
        started = now() - timedelta(hours=1)
        t = Trial(
            session_id=ss.id, index=0, paradigm="msae", repetition=0, seed=0,
            status="running", started_at=started,
        )  # fmt: skip
        s.add(t)
        s.flush()
        trial_id = t.id
        table = SampleRow.__table__

        def row(seq: int, t: float) -> dict[str, object]:
            filler = {c.name: ("" if c.type.python_type is str else 0) for c in table.c}
            return {**filler, "trial_id": trial_id, "seq": seq, "t": t}

        s.execute(table.insert(), [row(0, 0.0), row(1, 4.85)])
    assert recover_interrupted(factory) == [trial_id]
    with factory() as s:
        got = s.get(Trial, trial_id)
        assert got is not None and got.status == "interrupted"
        assert got.ended_at == started + timedelta(seconds=4.85)
