"""The console under network injection (Chromium): the delay pill, and the Link card's uplink
and downlink delays from the clock offset, each at least the injected delay less the offset's
own error bound (half the best ping's round trip)."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from app.sim.network import NetworkSpec

pytestmark = pytest.mark.browser


def test_the_pill_and_the_one_way_delays(
    browser: Any, live_server_factory: Callable[..., Any], tmp_path: Path
) -> None:
    server = live_server_factory()
    server.runtime.set_network(NetworkSpec(command_delay_ms=80.0, state_delay_ms=40.0))
    page = browser.new_page(viewport={"width": 1400, "height": 860})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{server.url}/?token={server.operator_token}")
    page.wait_for_function("window.sgm && window.sgm.connected && window.sgm.role === 'operator'")
    page.wait_for_function("!document.getElementById('net').hidden")
    pill = page.locator("#net").inner_text()
    assert pill.startswith("delay 80↑ 40↓ ms"), pill
    page.wait_for_function("window.sgm.link && window.sgm.link.uplink_ms !== null")
    link = page.evaluate("window.sgm.link")
    assert link["clock_offset_ms"] is not None, link
    assert page.locator("#updown").inner_text() != "—", link
    # no frame beats the injected delay; the offset's error (half the best ping) and the
    # worker's own time stamps can shave it (pings are not delayed: they measure the link
    # itself). A loaded machine stamped 2 ms late beyond the offset's bound, so one tick
    # period (10 ms) of slack: without the injection the uplink reads under 10 ms
    bound = link["clock_error_ms"] + 10.0
    assert link["uplink_ms"] >= 80.0 - bound and link["downlink_ms"] >= 40.0 - bound, link
    page.screenshot(path=str(tmp_path / "console-network.png"))
    server.runtime.set_network(NetworkSpec())
    page.wait_for_function("document.getElementById('net').hidden")
    assert not errors, errors
    shot = os.environ.get("SGM_SCREENSHOT_DIR")
    if shot:
        Path(shot).mkdir(parents=True, exist_ok=True)
        (Path(shot) / "console-network.png").write_bytes(
            (tmp_path / "console-network.png").read_bytes()
        )
