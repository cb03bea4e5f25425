"""The experimenter page creates a session that asks for live paradigm switches."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import httpx
import pytest
from playwright.sync_api import Browser, expect

if TYPE_CHECKING:
    from conftest import LiveServer  # the fixture's type (tests/conftest.py)


@pytest.mark.browser
def test_the_new_session_form_asks_for_live_switches(
    live_server_factory: Callable[..., LiveServer], browser: Browser
) -> None:
    server = live_server_factory()
    with httpx.Client(base_url=server.url, headers=server.experimenter_headers) as c:
        c.post("/api/participants", json={"code": "W1", "expertise": "naive"})
        c.post("/api/participants", json={"code": "W2", "expertise": "naive"})
    page = browser.new_page()
    page.goto(f"{server.url}/experimenter.html?token={server.experimenter_token}")
    expect(page.locator("#participant-select option")).to_have_count(2)
    page.fill("#session-form [name=trials_per_paradigm]", "1")
    page.click("#session-form button[type=submit]")  # unchecked: the default
    sessions = page.locator("#session-select option:not([value=''])")  # past the "—" one
    expect(sessions).to_have_count(1)
    page.check("#session-form [name=allow_paradigm_switch]")
    page.click("#session-form button[type=submit]")
    expect(sessions).to_have_count(2)
    with httpx.Client(base_url=server.url, headers=server.experimenter_headers) as c:
        flags = [s["allow_paradigm_switch"] for s in c.get("/api/sessions").json()]
    assert flags == [False, True]
