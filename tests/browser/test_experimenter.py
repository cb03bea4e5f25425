"""The experimenter and participant pages in Debian's Chromium against a live server."""

from __future__ import annotations

from typing import TYPE_CHECKING

import httpx
import pytest
from playwright.sync_api import Browser, expect

if TYPE_CHECKING:
    from conftest import LiveServer  # the fixture's type (tests/conftest.py)


@pytest.mark.browser
def test_experimenter_runs_a_trial_and_the_participant_rates_it(
    live_server: LiveServer, browser: Browser
) -> None:
    page = browser.new_page()
    page.goto(f"{live_server.url}/experimenter.html?token={live_server.experimenter_token}")
    page.fill("#participant-form [name=code]", "B01")
    page.select_option("#participant-form [name=expertise]", "expert")
    page.click("#participant-form button[type=submit]")
    expect(page.locator("#participants tbody tr")).to_have_count(1)
    page.fill("#session-form [name=trials_per_paradigm]", "1")
    page.select_option("#session-form [name=order]", "fixed")
    page.click("#session-form button[type=submit]")
    rows = page.locator("#schedule tbody tr")
    expect(rows).to_have_count(6)
    expect(rows.nth(0)).to_have_class("next")
    rows.nth(0).locator("[data-action=start]").click()
    expect(rows.nth(0)).to_have_class("running")
    expect(page.locator("#live-paradigm")).to_have_text("full-teleoperation")
    expect(page.locator("#live-time")).not_to_have_text("0.0 s", timeout=5000)
    page.locator("#schedule tbody tr.running [data-action=stop]").click()
    expect(rows.nth(0).locator(".status")).to_have_text("stopped")
    expect(rows.nth(1)).to_have_class("next")
    page.click("#plot-refresh")
    expect(page.locator("#plots img")).to_have_count(5)
    page.wait_for_function(
        "[...document.querySelectorAll('#plots img')].every(i => i.naturalWidth > 300)"
    )
    participant_url = page.locator("#participant-link").get_attribute("href")
    assert participant_url is not None and "paradigm=full-teleoperation" in participant_url

    # the participant's tablet: operator token, big buttons, TLX sliders
    tablet = browser.new_page(viewport={"width": 1024, "height": 768}, has_touch=True)
    tablet.goto(f"{live_server.url}/{participant_url}&token={live_server.operator_token}")
    tablet.click("button[type=submit]")
    expect(tablet.locator(".question.invalid")).to_have_count(5)  # nothing answered yet
    box = tablet.locator(".scale button").first.bounding_box()
    assert box is not None and box["height"] >= 44  # touch-sized
    for item, v in [
        ("difficulty", 6),
        ("perceived_control", 3),
        ("engagement", 5),
        ("interactivity", 4),
        ("enjoyment", 2),
    ]:
        tablet.locator(f'[data-item="{item}"] button[data-value="{v}"]').click()
    for slider in tablet.locator("input[type=range]").all():
        slider.fill("70")
    tablet.click("button[type=submit]")
    expect(tablet.locator("#msg")).to_contain_text("Thank you")

    headers = live_server.experimenter_headers
    session_id = participant_url.split("session=")[1].split("&")[0]
    stored = httpx.get(
        f"{live_server.url}/api/sessions/{session_id}/responses", headers=headers
    ).json()
    by = {r["questionnaire"]: r["answers"] for r in stored}
    assert by["post-paradigm"] == {
        "difficulty": 6,
        "perceived_control": 3,
        "engagement": 5,
        "interactivity": 4,
        "enjoyment": 2,
    }
    assert set(by["nasa-tlx"].values()) == {70.0}

    replay = browser.new_page()
    trial_id = rows.nth(0).get_attribute("data-trial")
    replay.goto(
        f"{live_server.url}/replay.html?trial={trial_id}&token={live_server.experimenter_token}"
    )
    expect(replay.locator("#title")).to_contain_text("full-teleoperation")
    replay.locator("#time").fill("10")
    expect(replay.locator("#readout")).to_contain_text("grasping")
