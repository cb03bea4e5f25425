"""The camera video in Debian's Chromium, from ``sgm serve`` in its own process on loopback: the
simulated camera's WebRTC stream, its stamps read off the page's canvas; the stale indicator
with an IP camera the test serves (MJPEG over HTTP, read by OpenCV) and stops; the one line and
the card of a camera that cannot be opened. One server and one page for all.

Chromium hides host ICE candidates behind mDNS names by default; the page runs with Chromium's
defaults, and the connection forms from the browser's connectivity checks whether or not aioice
resolves those names (docs/console.md, "Camera video").
No timed assertions: stamps compared to each other and to the server's clock.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from accessibility import assert_accessible
from playwright.sync_api import Browser, Page, expect
from ports import free_port
from video_sources import MjpegCamera
from waiting import wait_until

from app.video import stamp

pytestmark = pytest.mark.browser

OPERATOR = "video-operator"
ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Served:
    """``sgm serve`` in its own process, with its log, and the IP camera the test controls."""

    url: str
    proc: subprocess.Popen[str]
    log: list[str]
    camera: MjpegCamera


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    camera = MjpegCamera()
    camera.on.set()
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("SGM_")}
    env |= {
        "SGM_DATABASE_URL": f"sqlite:///{tmp_path_factory.mktemp('video') / 'sgm.sqlite'}",
        "SGM_EXPERIMENTER_TOKEN": "video-experimenter",
        "SGM_OPERATOR_TOKEN": OPERATOR,
        "SGM_VISER_PORT": "0",
        "SGM_VIDEO_FPS": "10",
        "SGM_SERVER_NICE": "0",
        "SGM_WORK_PROCESSES": "0",
    }
    cameras = ["scene=sim:cam_1", f"given={camera.url}", "broken=/dev/video-missing"]
    cmd = [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    cmd += [arg for c in cameras for arg in ("--camera", c)]
    proc = subprocess.Popen(
        cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    log: list[str] = []

    def read() -> None:
        assert proc.stderr is not None
        log.extend(proc.stderr)

    threading.Thread(target=read, daemon=True).start()
    url = f"http://127.0.0.1:{port}"

    def up() -> bool:
        try:
            return httpx.get(f"{url}/api/health", timeout=1).status_code == 200
        except httpx.HTTPError:
            return proc.poll() is not None  # (an exit ends the wait: the test says why)

    wait_until(up, "sgm serve to answer", timeout_s=90)
    assert proc.poll() is None, "".join(log)
    try:
        yield Served(url, proc, log, camera)
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        camera.close()


@pytest.fixture(scope="module")
def page(served: Served, browser: Browser) -> Iterator[Page]:
    # a context of its own (the autouse fixture closes contexts after each test: this one is
    # the module's, opened before any test)
    ctx = browser.new_context()
    p = ctx.new_page()
    p.goto(f"{served.url}/?token={OPERATOR}")
    yield p
    ctx.close()


def _feed(page: Page) -> Any:
    return page.evaluate(
        "() => { const f = window.sgm.feed; return f && {camera: f.camera, stamps: f.stamps,"
        " stats: f.stats(), state: f.state}; }"
    )


def _wait_stamps(page: Page, camera: str, n: int) -> None:
    page.wait_for_function(
        "([cam, n]) => window.sgm.feed && window.sgm.feed.camera === cam"
        " && window.sgm.feed.stamps.length >= n",
        arg=[camera, n],
    )


@pytest.fixture(autouse=True)
def _close_pages() -> None:
    """This module's page lives for all its tests (shadows the browser conftest's)."""


def test_the_simulated_camera_streams_fresh_advancing_frames(served: Served, page: Page) -> None:
    _wait_stamps(page, "scene", 4)
    asked_ms = stamp.stamp_ms(time.monotonic())
    # a frame captured after this moment reaches the page: the stream is live, not a replay
    page.wait_for_function(
        "(t) => window.sgm.feed.stamps.some((s) => ((s - t) % 2 ** 32 + 2 ** 32) % 2 ** 32"
        " < 2 ** 31)",
        arg=asked_ms,
    )
    now_s = time.monotonic()
    stamps = _feed(page)["stamps"]
    # every frame shown is newer than the one before it (the page keeps only new stamps)
    steps = [stamp.age_ms(a, b / 1000) for a, b in itertools.pairwise(stamps)]
    assert all(s > 0 for s in steps), steps
    # and each was captured by this server before now (one machine: one monotonic clock)
    assert all(stamp.age_ms(s, now_s) >= 0 for s in stamps)
    # the console's age readout is on, from the same stamps
    expect(page.locator("#video-age")).not_to_have_text("—")
    expect(page.locator("#video-pill")).to_have_text("video")
    video = httpx.get(f"{served.url}/api/video", headers={"Authorization": f"Bearer {OPERATOR}"})
    assert video.json()["viewers"] >= 1
    health = httpx.get(f"{served.url}/api/health").json()["video"]  # public: states, no sources
    assert health["cameras"]["scene"] == "live" and health["cameras"]["broken"] == "failed"
    assert "/dev/video-missing" not in json.dumps(health)


def test_a_camera_that_cannot_be_opened_has_a_card_and_the_rest_runs(
    served: Served, page: Page
) -> None:
    said = [line for line in list(served.log) if "camera broken" in line]
    assert len(said) == 1 and "cannot be opened: /dev/video-missing does not open" in said[0]
    card = page.locator("#cameras")
    expect(card).to_contain_text("broken: cannot be opened")
    expect(card).to_contain_text("/dev/video-missing")
    expect(page.locator("#conn")).to_have_attribute("data-state", "ok")  # driving
    assert_accessible(page, "the console with its video and a failed camera")


def test_stale_video_is_shown_and_clears_when_frames_come(served: Served, page: Page) -> None:
    """The IP camera the test serves stops sending, then sends again."""
    page.select_option("#camera-select", "given")
    _wait_stamps(page, "given", 3)
    expect(page.locator("#video-stale")).to_be_hidden()
    served.camera.on.clear()  # the camera stops: no new picture
    expect(page.locator("#video-stale")).to_be_visible()  # after 500 ms of none
    expect(page.locator("#video-pill")).to_have_text("video stale")
    shown = len(_feed(page)["stamps"])
    served.camera.on.set()  # and comes back
    _wait_stamps(page, "given", shown + 2)
    expect(page.locator("#video-stale")).to_be_hidden()
    expect(page.locator("#video-pill")).to_have_text("video")
