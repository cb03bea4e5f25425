"""The camera video in Debian's Chromium, from a real server on loopback: the simulated camera's
WebRTC stream, its stamps read off the page's canvas, the stale indicator with a camera the test
controls, and the card of a camera that cannot be opened. One server and one page for all.

Chromium hides host ICE candidates behind mDNS names by default; the page runs with Chromium's
defaults, and the connection forms from the browser's connectivity checks whether or not aioice
resolves those names (docs/console.md, "Camera video").
No timed assertions: stamps compared to each other and to the server's clock.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import pytest
from accessibility import assert_accessible
from playwright.sync_api import Browser, Page, expect
from video_sources import Feeder, GivenSource
from waiting import wait_until

from app.video import stamp

if TYPE_CHECKING:
    from conftest import LiveServer

pytestmark = pytest.mark.browser

EVENTS: list[tuple[str, dict[str, object]]] = []  # the module's server's, as they come


@pytest.fixture(scope="module")
def served(module_server_factory: Callable[..., LiveServer]) -> tuple[LiveServer, GivenSource]:
    server = module_server_factory(
        cameras={"scene": "sim:cam_1", "broken": "/dev/video-missing"}, video_fps=10.0
    )
    given = GivenSource("given")
    server.app.state.cameras.add_source(given)
    server.runtime.event_sinks.append(lambda kind, data: EVENTS.append((kind, data)))
    return server, given


@pytest.fixture(scope="module")
def page(served: tuple[LiveServer, GivenSource], browser: Browser) -> Iterator[Page]:
    server, _ = served
    # a context of its own (the autouse fixture closes contexts after each test: this one is
    # the module's, opened before any test)
    ctx = browser.new_context()
    p = ctx.new_page()
    p.goto(f"{server.url}/?token={server.operator_token}")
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


def test_the_simulated_camera_streams_fresh_advancing_frames(
    served: tuple[LiveServer, GivenSource], page: Page
) -> None:
    server, _ = served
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
    assert server.app.state.video.count >= 1
    # the operator's console reports its glass-to-glass figures: recorded in video_link
    wait_until(
        lambda: any(k == "video_link" and d.get("glass_p50_ms") is not None for k, d in EVENTS),
        "a video_link event with the console's glass-to-glass age",
    )


def test_a_camera_that_cannot_be_opened_has_a_card_and_the_rest_runs(
    served: tuple[LiveServer, GivenSource], page: Page
) -> None:
    card = page.locator("#cameras")
    expect(card).to_contain_text("broken: cannot be opened")
    expect(card).to_contain_text("/dev/video-missing")
    expect(page.locator("#conn")).to_have_attribute("data-state", "ok")  # driving
    assert_accessible(page, "the console with its video and a failed camera")


def test_stale_video_is_shown_and_clears_when_frames_come(
    served: tuple[LiveServer, GivenSource], page: Page
) -> None:
    _, given = served
    feeder = Feeder(given)
    try:
        feeder.on.set()
        page.select_option("#camera-select", "given")
        _wait_stamps(page, "given", 3)
        expect(page.locator("#video-stale")).to_be_hidden()
        feeder.on.clear()  # the camera stops: no new picture
        expect(page.locator("#video-stale")).to_be_visible()  # after 500 ms of none
        expect(page.locator("#video-pill")).to_have_text("video stale")
        shown = len(_feed(page)["stamps"])
        feeder.on.set()  # and comes back
        _wait_stamps(page, "given", shown + 2)
        expect(page.locator("#video-stale")).to_be_hidden()
        expect(page.locator("#video-pill")).to_have_text("video")
    finally:
        feeder.close()
