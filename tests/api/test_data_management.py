"""Events, the whole-study export and withdrawal over real HTTP (docs/studies-api.md)."""

from __future__ import annotations

import csv
import io
import zipfile
from typing import TYPE_CHECKING

import httpx

if TYPE_CHECKING:
    from conftest import LiveServer  # the fixture's type (tests/conftest.py)


def test_events_study_export_and_withdrawal(live_server: LiveServer) -> None:
    auth = {"Authorization": f"Bearer {live_server.experimenter_token}"}
    op = {"Authorization": f"Bearer {live_server.operator_token}"}
    with httpx.Client(base_url=live_server.url, headers=auth, timeout=30) as c:
        keep = c.post("/api/participants", json={"code": "K1", "expertise": "expert"}).json()
        gone = c.post("/api/participants", json={"code": "W1", "expertise": "naive"}).json()
        body = {"trials_per_paradigm": 1, "order": "fixed", "paradigms": ["asme", "msae"]}
        s_keep = c.post("/api/sessions", json={**body, "participant_id": keep["id"]}).json()
        s_gone = c.post("/api/sessions", json={**body, "participant_id": gone["id"]}).json()
        trial = s_gone["schedule"][0]["id"]

        assert c.post(f"/api/trials/{trial}/start").status_code == 200
        assert c.post("/api/estop", json={"reason": "test"}).status_code == 200
        assert c.delete("/api/estop").status_code == 200
        r = c.delete(f"/api/participants/{gone['id']}")
        assert r.status_code == 409 and f"trial {trial}" in r.json()["detail"]
        assert c.post(f"/api/trials/{trial}/stop").status_code == 200

        events = c.get(f"/api/trials/{trial}/events")
        assert events.status_code == 200, events.text
        estops = [e for e in events.json() if e["kind"] == "estop"]
        assert [e["data"]["on"] for e in estops] == [True, False]
        assert all(e["trial_id"] == trial for e in events.json())
        assert c.get(f"/api/sessions/{s_gone['id']}/events").json() == events.json()
        assert c.get(f"/api/sessions/{s_keep['id']}/events").json() == []
        assert httpx.get(f"{live_server.url}/api/trials/{trial}/events").status_code == 401
        assert c.get(f"/api/trials/{trial}/events", headers=op).status_code == 403
        assert c.get("/api/trials/99999/events").status_code == 404

        z = zipfile.ZipFile(io.BytesIO(c.get(f"/api/sessions/{s_gone['id']}/export").content))
        rows = list(csv.DictReader(io.StringIO(z.read("events.csv").decode())))
        assert [r["event_id"] for r in rows] == [str(e["id"]) for e in events.json()]

        r = c.get("/api/study/export")
        assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
        names = zipfile.ZipFile(io.BytesIO(r.content)).namelist()
        assert {
            f"session_{s_gone['id']}/events.csv",
            f"session_{s_keep['id']}/session.json",
        } <= set(names)
        assert c.get("/api/study/export", headers=op).status_code == 403

        assert c.delete(f"/api/participants/{gone['id']}", headers=op).status_code == 403
        w = c.delete(f"/api/participants/{gone['id']}")
        assert w.status_code == 200, w.text
        assert set(w.json()) == {"participant_id", "withdrawn_at"}
        assert c.delete(f"/api/participants/{gone['id']}").status_code == 404
        assert c.get(f"/api/sessions/{s_gone['id']}").status_code == 404
        assert c.get(f"/api/trials/{trial}/events").status_code == 404
        assert [p["code"] for p in c.get("/api/participants").json()] == ["K1"]
        assert [x["participant_id"] for x in c.get("/api/withdrawals").json()] == [gone["id"]]

        z = zipfile.ZipFile(io.BytesIO(c.get("/api/study/export").content))
        assert not any(n.startswith(f"session_{s_gone['id']}/") for n in z.namelist())
        assert "W1" not in z.read("withdrawals.csv").decode()
