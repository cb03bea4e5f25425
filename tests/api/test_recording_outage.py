"""A database that refuses writes in the middle of a trial: the health endpoint says so, and once
it takes writes again every tick of the trial is in it (the samples table renamed away and back
under the running server)."""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
from waiting import wait_until

if TYPE_CHECKING:
    from conftest import LiveServer


def test_an_outage_mid_trial_is_shown_and_no_sample_is_lost(live_server: LiveServer) -> None:
    server, h = live_server, live_server.experimenter_headers
    with httpx.Client(base_url=server.url, headers=h, timeout=30) as c:
        p = c.post("/api/participants", json={"code": "P01", "expertise": "naive"}).json()
        s = c.post(
            "/api/sessions",
            json={"participant_id": p["id"], "paradigms": ["msae"], "trials_per_paradigm": 1},
        ).json()
        trial = s["schedule"][0]["id"]
        assert c.post(f"/api/trials/{trial}/start").status_code == 200

        def recording() -> dict[str, Any]:
            r: dict[str, Any] = httpx.get(server.url + "/api/health").json()["recording"]
            return r

        wait_until(
            lambda: int(recording()["written"]) > 0,
            "the first samples written",
            timeout_s=60.0,
            poll_s=0.05,
        )
        db = sqlite3.connect(server.database_url.removeprefix("sqlite:///"), timeout=30)
        db.execute("ALTER TABLE samples RENAME TO samples_away")
        db.commit()
        # 20 refused writes: the queue is set aside in a file
        wait_until(
            lambda: recording()["unsaved_files"] == 1,
            "the queue set aside",
            timeout_s=60.0,
            poll_s=0.05,
        )
        assert recording()["ok"] is False
        db.execute("ALTER TABLE samples_away RENAME TO samples")
        db.commit()
        wait_until(
            lambda: recording()["ok"] is True,
            "the database to take writes again",
            timeout_s=60.0,
            poll_s=0.05,
        )
        assert c.post(f"/api/trials/{trial}/stop").status_code == 200
        seqs = [q for (q,) in db.execute("SELECT seq FROM samples WHERE trial_id = ?", (trial,))]
        db.close()
    assert sorted(seqs) == list(range(len(seqs)))  # every tick, none twice, none missing
    assert len(seqs) == recording()["written"]
    assert list(Path(server.settings.unsaved_dir).iterdir()) == []  # written back, deleted
