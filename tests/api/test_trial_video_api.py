"""A trial's video through a running server: recorded while it runs, listed and served after,
in its MCAP file and its session's export, kept when aborted, gone when discarded."""

from __future__ import annotations

import io
import time
import zipfile
from typing import TYPE_CHECKING

import httpx
from mcap.reader import make_reader
from video_stamps import frame
from waiting import wait_until

from app.video.recording import TrialVideo

if TYPE_CHECKING:
    from conftest import LiveServer


def _samples(c: httpx.Client, trial_id: int) -> int:
    return c.get(f"/api/trials/{trial_id}/samples.csv").text.count("\n") - 1


def _record(server: LiveServer, c: httpx.Client, trial_id: int, n: int) -> None:
    """Push ``n`` frames while the trial runs, 40 ms apart from now on."""
    video: TrialVideo = server.app.state.study.video
    wait_until(lambda: _samples(c, trial_id) > 3, "the trial's first samples")
    base = time.monotonic()
    for k in range(n):
        video.push(frame(k, base + 0.04 * k))


def test_a_trials_video_is_recorded_served_exported_and_discarded(
    live_server: LiveServer,
) -> None:
    headers = {"Authorization": f"Bearer {live_server.experimenter_token}"}
    with httpx.Client(base_url=live_server.url, headers=headers, timeout=30) as c:
        pid = c.post("/api/participants", json={"code": "V1", "expertise": "expert"}).json()["id"]
        body = {"participant_id": pid, "trials_per_paradigm": 1, "order": "fixed"}
        s = c.post("/api/sessions", json={**body, "paradigms": ["asme", "msae"]}).json()
        first, second = (t["id"] for t in s["schedule"])
        assert c.post(f"/api/trials/{first}/start").status_code == 200
        _record(live_server, c, first, 12)
        assert c.get(f"/api/trials/{first}/video/cam_1").status_code == 409  # being written
        assert c.post(f"/api/trials/{first}/stop").json()["status"] == "stopped"

        (cam,) = c.get(f"/api/trials/{first}/video").json()
        assert (cam["camera"], cam["mime"], cam["format"], cam["dropped"]) == (
            "cam_1",
            "video/mp4",
            "h264",
            0,
        )
        assert len(cam["times"]) == 12 and cam["times"] == sorted(cam["times"])
        assert cam["times"][0] >= 0.0
        mp4 = c.get(f"/api/trials/{first}/video/cam_1")
        assert mp4.status_code == 200 and mp4.headers["content-type"] == "video/mp4"
        assert mp4.content[4:8] == b"ftyp"
        assert c.get(f"/api/trials/{first}/video/cam_2").status_code == 404

        counts: dict[str, int] = {}
        mcap = c.get(f"/api/trials/{first}/recording.mcap").content
        for _, channel, _ in make_reader(io.BytesIO(mcap)).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        assert counts["/video/cam_1"] == 12 and counts["/scene"] == counts["/sample"]

        z = zipfile.ZipFile(io.BytesIO(c.get(f"/api/sessions/{s['id']}/export").content))
        assert z.read(f"trials/trial_01_asme_{first}.cam_1.mp4") == mp4.content

        assert c.post(f"/api/trials/{first}/discard").json()["status"] == "pending"
        assert c.get(f"/api/trials/{first}/video").json() == []  # gone with its samples

        assert c.post(f"/api/trials/{second}/start").status_code == 200
        _record(live_server, c, second, 3)
        assert c.post(f"/api/trials/{second}/abort").json()["status"] == "aborted"
        (kept,) = c.get(f"/api/trials/{second}/video").json()  # kept, as its samples are
        assert len(kept["times"]) == 3
        assert c.get("/api/trials/12345/video").status_code == 404
