"""The replay page plays the trial's camera video in step with its slider: a seek shows the
frame recorded at the slider's time (each frame is stamped with its number as a grey level)."""

from __future__ import annotations

import bisect
import time

import httpx
import numpy as np
import pytest
from playwright.sync_api import Browser, Page
from video_stamps import frame, stamp_of
from waiting import wait_until

GREY = """(v) => { const c = document.createElement('canvas'); c.width = v.videoWidth;
  c.height = v.videoHeight; const g = c.getContext('2d'); g.drawImage(v, 0, 0);
  return Array.from(g.getImageData(0, 0, c.width, c.height).data); }"""


def _slide(page: Page, sample: int) -> None:
    """Move the slider to ``sample`` as a hand would (the page hears an ``input``)."""
    page.locator("#time").fill(str(sample))
    page.locator("#time").dispatch_event("input")


@pytest.mark.browser
def test_a_seek_shows_the_frame_recorded_at_the_sliders_time(
    live_server_factory,
    browser: Browser,  # type: ignore[no-untyped-def]
) -> None:
    server = live_server_factory()
    video = server.app.state.study.video
    with httpx.Client(base_url=server.url, headers=server.experimenter_headers, timeout=30) as c:
        pid = c.post("/api/participants", json={"code": "RV", "expertise": "naive"}).json()["id"]
        body = {"participant_id": pid, "paradigms": ["asme"], "trials_per_paradigm": 1}
        trial = c.post("/api/sessions", json=body).json()["schedule"][0]["id"]
        c.post(f"/api/trials/{trial}/start")
        written = lambda: c.get("/api/health").json()["recording"]["written"]  # noqa: E731
        wait_until(lambda: written() > 5, "the trial's first samples", timeout_s=60)
        base = time.monotonic()
        # frames 50 ms apart from 0.2 s on: a page that took the first frame's time for the
        # video's start (not its pts) would show one four frames later
        for k in range(12):
            video.push(frame(k, base + 0.2 + 0.05 * k))
        wait_until(lambda: written() > 5 + 90, "0.9 s more of samples", timeout_s=90)
        c.post(f"/api/trials/{trial}/stop")
        (cam,) = c.get(f"/api/trials/{trial}/video").json()
        times = cam["times"]
        sample_t = [
            float(line.split(",", 1)[0])
            for line in c.get(f"/api/trials/{trial}/samples.csv").text.splitlines()[1:]
        ]
    assert len(times) == 12 and times[0] > 0.2

    def sample_between(k: int) -> int:
        """A sample halfway between frame k and the next: frame k is the one on show."""
        i = bisect.bisect_right(sample_t, (times[k] + times[k + 1]) / 2) - 1
        assert bisect.bisect_right(times, sample_t[i] - sample_t[0]) - 1 == k
        return i

    page = browser.new_page(viewport={"width": 1300, "height": 1200})
    page.goto(f"{server.url}/replay.html?trial={trial}&token={server.experimenter_token}")
    v = page.locator("video[data-camera=cam_1]")
    v.wait_for(state="attached")

    for k in (7, 2, 9):  # forwards, back, forwards again
        _slide(page, sample_between(k))
        page.wait_for_function(
            f"document.querySelector('video[data-camera=cam_1]').dataset.shown === '{k}'"
        )
        pixels = np.array(v.evaluate(GREY), dtype=np.uint8).reshape(-1, 4)[:, :3]
        assert stamp_of(pixels) == k
