"""The console in Debian's Chromium (Playwright): load, drive with keys, switch paradigm."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from app.api.view import view_path

pytestmark = pytest.mark.browser


def _state(page: Any, key: str) -> Any:
    return page.evaluate(f"window.sgm.state && window.sgm.state[{key!r}]")


def test_drive_switch_and_look(
    browser: Any, live_server_factory: Callable[..., Any], free_port: Callable[[], int],
    tmp_path: Path,
) -> None:  # fmt: skip
    server = live_server_factory(viser_port=free_port())
    page = browser.new_page(viewport={"width": 1400, "height": 860})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{server.url}/?token={server.experimenter_token}")
    page.wait_for_function("window.sgm && window.sgm.connected && window.sgm.role === 'operator'")
    assert "token=" not in page.url  # kept in the tab's storage, not in the address bar
    # the experimenter's token: a link to the experimenter page (same tab, same stored token)
    assert page.locator("#experimenter-link").is_visible()
    assert page.locator("#experimenter-link").get_attribute("href") == "experimenter.html"
    page.wait_for_function("window.sgm.state && window.sgm.state.watchdog === false")
    assert page.locator("#conn").inner_text() == "driving"

    # hold D: the tip goes +x; hold F: it grows (z down)
    x0 = _state(page, "desired")[0]
    page.keyboard.down("d")
    page.wait_for_function(f"window.sgm.state.desired[0] > {x0 + 0.01}")
    page.keyboard.up("d")
    tip_x = _state(page, "tip")[0]
    page.wait_for_function(f"window.sgm.state.tip[0] > {tip_x}")
    z0 = _state(page, "desired")[2]
    page.keyboard.down("f")
    page.wait_for_function(f"window.sgm.state.desired[2] > {z0 + 0.01}")
    page.keyboard.up("f")

    # the gripper button is a level, toggled by G
    page.keyboard.press("g")
    page.wait_for_function("window.sgm.state.gripper === true")
    assert page.locator("#gripper").get_attribute("aria-pressed") == "true"

    # paradigm switcher: a preset, then blended weights
    page.select_option("#preset", "asme")
    page.wait_for_function("window.sgm.state.paradigm === 'asme'")
    page.locator("#az").fill("0.5")
    page.click("#apply")
    page.wait_for_function("window.sgm.state.paradigm === 'blended'")
    assert server.runtime.paradigm.alpha == (1.0, 1.0, 0.5)

    # readouts are live
    page.wait_for_function("document.getElementById('rtt').textContent !== '—'")
    assert page.locator("#phase").inner_text() in ("grasping", "placing")
    # the view on the console's own port, behind the token (viser is on loopback only), from
    # the other name of the loopback
    src = f"http://localhost:{server.settings.port}{view_path(server.experimenter_token)}"
    assert page.locator("#viser").get_attribute("src") == src
    page.wait_for_timeout(1500)  # let the embedded 3D view draw before the screenshot
    page.screenshot(path=str(tmp_path / "console.png"))
    page.keyboard.press("?")
    assert page.locator("#help").is_visible()
    page.screenshot(path=str(tmp_path / "console-help.png"))
    page.keyboard.press("Escape")
    assert not page.locator("#help").is_visible()
    assert not errors, errors
    shot = os.environ.get("SGM_SCREENSHOT_DIR")
    if shot:  # to look at the page: SGM_SCREENSHOT_DIR=/tmp/shots pytest -m browser
        Path(shot).mkdir(parents=True, exist_ok=True)
        for name in ("console.png", "console-help.png"):
            (Path(shot) / name).write_bytes((tmp_path / name).read_bytes())


def test_operator_token_cannot_switch_and_wrong_token_is_explained(
    browser: Any, live_server: Any
) -> None:
    page = browser.new_page()
    page.goto(f"{live_server.url}/?token={live_server.operator_token}")
    page.wait_for_function("window.sgm && window.sgm.connected")
    assert page.locator("#preset").is_disabled()
    assert not page.locator("#experimenter-link").is_visible()  # that page would answer 403
    assert "experimenter" in page.locator("#paradigm-hint").inner_text()
    other = browser.new_page()
    other.goto(f"{live_server.url}/?token=not-the-token")
    other.wait_for_function("document.getElementById('conn').dataset.state === 'bad'")
    assert "token" in other.locator("#conn").inner_text()
