"""Consent, the schedule of instruments, answers bound to their block, scores: over HTTP."""

from __future__ import annotations

import csv
import io
import zipfile
from collections.abc import Callable
from typing import TYPE_CHECKING

import httpx

if TYPE_CHECKING:
    from conftest import LiveServer  # the fixture's type (tests/conftest.py)

TLX = (
    "mental_demand",
    "physical_demand",
    "temporal_demand",
    "performance",
    "effort",
    "frustration",
)


def test_consent_due_instruments_replacement_and_scores(
    live_server_factory: Callable[..., LiveServer],
) -> None:
    server = live_server_factory(require_consent=True)
    exp = httpx.Client(base_url=server.url, headers=server.experimenter_headers, timeout=30)
    pid = exp.post("/api/participants", json={"code": "C1", "expertise": "naive"}).json()["id"]
    asked = ["nasa-tlx", "sus", "nasa-tlx-weights", "ranking"]
    body = {"participant_id": pid, "trials_per_paradigm": 1, "order": "fixed",
            "paradigms": ["msae", "asme"], "questionnaires": asked}  # fmt: skip
    s = exp.post("/api/sessions", json=body).json()
    sid, (first, second) = s["id"], [t["id"] for t in s["schedule"]]
    assert s["questionnaires"] == ["consent", *asked]
    bad = exp.post("/api/sessions", json={**body, "questionnaires": ["tlx"]})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "questionnaires"]

    # no trial before consent: 409 with what to do
    r = exp.post(f"/api/trials/{first}/start")
    assert r.status_code == 409 and "consent" in r.text and "C1" in r.text
    link = exp.get(f"/api/sessions/{sid}/link").json()
    assert f"participant.html?session={sid}#token={link['token']}" in link["url"]
    assert link["qr_svg"].startswith("<svg") and link["note"]  # loopback: a tablet cannot reach
    tab = httpx.Client(
        base_url=server.url, headers={"Authorization": f"Bearer {link['token']}"}, timeout=30
    )
    due = tab.get(f"/api/sessions/{sid}/due").json()
    assert [(d["questionnaire"], d["block"], d["state"]) for d in due] == [
        ("consent", None, "due"),
        ("nasa-tlx", "msae", "later"),
        ("sus", "msae", "later"),
        ("nasa-tlx-weights", None, "later"),
        ("nasa-tlx", "asme", "later"),
        ("sus", "asme", "later"),
        ("ranking", None, "later"),
    ]
    r = tab.post(f"/api/sessions/{sid}/responses", json={"questionnaire": "consent", "answers": {}})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "answers", "agree"]
    consent = {"questionnaire": "consent", "answers": {"agree": True}}
    r = tab.post(f"/api/sessions/{sid}/responses", json=consent)
    assert r.status_code == 201 and r.json()["version"] == "1", r.text
    other = httpx.get(
        f"{server.url}/api/sessions/{sid}/responses",
        headers={"Authorization": f"Bearer {link['token']}"},
    )
    assert other.status_code == 401  # the link posts answers; it reads nothing else

    for trial in (first, second):
        assert exp.post(f"/api/trials/{trial}/start").status_code == 200
        assert exp.post(f"/api/trials/{trial}/stop").status_code == 200
    ratings = dict(zip(TLX, (70, 10, 60, 30, 50, 20), strict=True))
    for p in ("msae", "asme"):
        tlx = {"paradigm": p, "questionnaire": "nasa-tlx", "answers": ratings}
        r = tab.post(f"/api/sessions/{sid}/responses", json=tlx)
        assert r.status_code == 201, r.text
        assert r.json()["scores"] == {"raw": 40.0}  # no comparisons yet
    r = tab.post(f"/api/sessions/{sid}/responses", json={"paradigm": "msae", "questionnaire": "sus",
                 "answers": {f"q{k}": 3 for k in range(1, 10)}})  # fmt: skip
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "answers", "q10"]
    sus = {
        "paradigm": "msae",
        "questionnaire": "sus",
        "answers": {f"q{k}": 3 for k in range(1, 11)},
    }
    assert tab.post(f"/api/sessions/{sid}/responses", json=sus).json()["scores"] == {"score": 50.0}
    again = tab.post(f"/api/sessions/{sid}/responses", json=sus)
    assert again.status_code == 409 and "answered already" in again.text
    better = {**sus, "answers": {f"q{k}": 5 if k % 2 else 1 for k in range(1, 11)}, "replace": True}
    r = exp.post(f"/api/sessions/{sid}/responses", json=better)
    assert r.status_code == 201 and r.json()["scores"] == {"score": 100.0}
    wanted = dict(zip(TLX, (5, 0, 4, 2, 3, 1), strict=True))
    pairs = {f"{a}__{b}": a if wanted[a] > wanted[b] else b
             for i, a in enumerate(TLX) for b in TLX[i + 1:]}  # fmt: skip
    per_block = {"paradigm": "msae", "questionnaire": "nasa-tlx-weights", "answers": pairs}
    r = tab.post(f"/api/sessions/{sid}/responses", json=per_block)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "paradigm"]
    weights = {"questionnaire": "nasa-tlx-weights", "answers": pairs}
    assert tab.post(f"/api/sessions/{sid}/responses", json=weights).status_code == 201
    rank = {"questionnaire": "ranking",
            "answers": {"easiest": ["asme", "msae"], "preferred": ["msae", "asme"]}}  # fmt: skip
    assert tab.post(f"/api/sessions/{sid}/responses", json=rank).status_code == 201
    assert {d["state"] for d in tab.get(f"/api/sessions/{sid}/due").json()} == {"done", "due"}

    stored = exp.get(f"/api/sessions/{sid}/responses").json()
    by = {(r["questionnaire"], r["paradigm"]): r for r in stored}
    assert by[("nasa-tlx", "msae")]["scores"]["weighted"] == 820 / 15  # weights now there
    assert by[("sus", "msae")]["scores"] == {"score": 100.0}  # the replacement stands
    assert by[("ranking", None)]["scores"]["easiest.asme"] == 1.0
    z = zipfile.ZipFile(io.BytesIO(exp.get(f"/api/sessions/{sid}/export").content))
    scores = list(csv.DictReader(io.StringIO(z.read("scores.csv").decode())))
    assert {"raw", "weighted", "score", "mental_demand"} <= {r["score"] for r in scores}
    answers = list(csv.DictReader(io.StringIO(z.read("responses.csv").decode())))
    agree = next(r for r in answers if r["questionnaire"] == "consent")
    assert agree["version"] == "1" and agree["created_at"]
    png = exp.get(f"/api/sessions/{sid}/plots/ratings.png")
    assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
    exp.close()
    tab.close()
