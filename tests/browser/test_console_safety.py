"""The emergency stop and the rumble in Debian's Chromium, checked on the server.

The console raises the stop from its button and from its key (Space), and cannot clear it; the
experimenter page raises it, shows it and clears it. The rumble is a stand-in gamepad's
vibration actuator (an init script replaces ``navigator.getGamepads``) whose ``playEffect``
calls are recorded beside the state the page had then."""

from __future__ import annotations

import math
import re
import threading
from typing import TYPE_CHECKING, Any

import httpx
import pytest
from holding import hold_resets
from playwright.sync_api import Browser, Page, expect
from waiting import wait_until

if TYPE_CHECKING:
    from conftest import LiveServer

pytestmark = pytest.mark.browser

FAKE_GAMEPAD = """
(() => {
  const calls = [];
  window.__rumble = calls;
  const actuator = {
    type: "dual-rumble",
    playEffect(kind, params) {
      const s = window.sgm && window.sgm.state;
      calls.push({ kind, ...params, force_device: s ? s.force_device : null,
                   watchdog: s ? s.watchdog : null, estop: s ? s.estop : null });
      return Promise.resolve("complete");
    },
    reset() { calls.push({ kind: "reset" }); return Promise.resolve("complete"); },
  };
  const pad = { id: "stand-in pad", index: 0, connected: true, mapping: "standard",
    timestamp: 0, axes: [0, 0, 0, 0],
    buttons: Array.from({ length: 17 }, () => ({ pressed: false, touched: false, value: 0 })),
    vibrationActuator: actuator };
  navigator.getGamepads = () => [pad, null, null, null];
})();
"""


def _estop(server: LiveServer) -> dict[str, Any]:
    r = httpx.get(f"{server.url}/api/estop", headers=server.experimenter_headers)
    r.raise_for_status()
    out: dict[str, Any] = r.json()
    return out


def _clear(server: LiveServer) -> None:
    httpx.delete(f"{server.url}/api/estop", headers=server.experimenter_headers).raise_for_status()


def _console(browser: Browser, server: LiveServer, token: str, *, init: str = "") -> Page:
    page = browser.new_page(viewport={"width": 1400, "height": 860})
    if init:
        page.add_init_script(init)
    page.goto(f"{server.url}/?token={token}")
    page.wait_for_function("window.sgm && window.sgm.connected && window.sgm.role === 'operator'")
    page.wait_for_function("window.sgm.state && window.sgm.state.watchdog === false")
    return page


def test_the_console_raises_the_stop_and_only_the_experimenter_page_clears_it(
    browser: Browser, live_server: LiveServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    page = _console(browser, live_server, live_server.operator_token)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    expect(page.locator("#estop")).to_be_visible()
    assert page.locator("#estop-banner").is_hidden()

    # the button
    page.click("#estop")
    page.wait_for_function("window.sgm.state.estop === true")
    assert _estop(live_server)["estop"] is True
    banner = page.locator("#estop-banner")
    expect(banner).to_be_visible()
    expect(banner).to_contain_text("Only the experimenter can clear it")
    # the operator's page has no way to clear it: no control, and its token is refused
    status = page.evaluate(
        """async () => (await fetch('/api/estop', { method: 'DELETE', headers: {
            Authorization: `Bearer ${sessionStorage.getItem('sgm-token')}` } })).status"""
    )
    assert status == 403
    assert _estop(live_server)["estop"] is True
    _clear(live_server)
    page.wait_for_function("window.sgm.state.estop === false")
    expect(banner).to_be_hidden()

    # the key (Space), also with a toggle button focused (it must not toggle the gripper)
    page.focus("#gripper")
    page.keyboard.press("Space")
    page.wait_for_function("window.sgm.state.estop === true")
    assert _estop(live_server)["estop"] is True
    assert page.locator("#gripper").get_attribute("aria-pressed") == "false"
    # while it is latched, a held key reaches the server and does not move the robot
    rt = live_server.runtime
    pushed: list[int] = []  # the tick at which each nonzero command arrived
    submit = rt.submit

    def recorded(msg: Any) -> None:
        if any(msg.vector):
            pushed.append(rt.state.tick)
        submit(msg)

    rt.submit = recorded  # type: ignore[method-assign]
    desired = rt.snapshot()["desired"]
    page.keyboard.down("d")
    page.wait_for_function("() => window.sgm.held.size > 0")
    wait_until(lambda: len(pushed) >= 10 and rt.state.tick > pushed[0] + 20, "held-key commands")
    page.keyboard.up("d")
    assert rt.snapshot()["desired"] == desired
    rt.submit = submit  # type: ignore[method-assign]

    # the experimenter page shows it and clears it
    exp = browser.new_page()
    exp.on("pageerror", lambda e: errors.append(str(e)))
    exp.goto(f"{live_server.url}/experimenter.html?token={live_server.experimenter_token}")
    expect(exp.locator("#estop-state")).to_have_text("EMERGENCY STOP")
    expect(exp.locator("#estop-banner")).to_contain_text("operator")
    exp.click("#estop-clear")
    expect(exp.locator("#estop-state")).to_have_text("e-stop clear")
    assert _estop(live_server)["estop"] is False
    page.wait_for_function("window.sgm.state.estop === false")
    # and raises it
    exp.click("#estop-raise")
    expect(exp.locator("#estop-clear")).to_be_visible()
    assert _estop(live_server)["estop"] is True
    page.wait_for_function("window.sgm.state.estop === true")
    exp.click("#estop-clear")
    expect(exp.locator("#estop-clear")).to_be_hidden()
    assert _estop(live_server)["estop"] is False

    # the loop's state stops advancing (as while a reset returns the hardware to its start
    # pose): the watchdog pill no longer says "live" over old readouts, until ticks go on
    wd = page.locator("#wd")
    expect(wd).to_have_text("live")
    with rt._lock:  # each tick takes it, so holding it stands the loop still
        expect(wd).to_have_text(re.compile(r"^no state for \d+ s$"))
        expect(wd).to_have_attribute("data-state", "bad")
    expect(wd).to_have_text("live")

    # a reset between trials stands it still too, while the hardware returns to its start pose
    # (here: a reset held until the test lets it go); the server says so, so the pill says
    # "resetting" rather than "no state", and the emergency stop still gets through
    gate = hold_resets(monkeypatch, rt.world)
    reset = threading.Thread(target=rt.reset, kwargs={"paradigm": rt.paradigm})
    reset.start()
    try:
        expect(wd).to_have_text(re.compile(r"^resetting, \d+ s$"))
        expect(wd).to_have_attribute("data-state", "warn")
        expect(page.locator("#message")).to_contain_text("start pose")
        page.click("#estop")
        wait_until(lambda: _estop(live_server)["estop"] is True, "the stop raised mid-reset")
    finally:
        gate.set()
        reset.join(30.0)
    expect(page.locator("#message")).to_have_text("trial reset")
    page.wait_for_function("window.sgm.state.estop === true")  # the state moves on, stopped
    expect(wd).not_to_have_text(re.compile("resetting|no state"))
    _clear(live_server)
    assert not errors, errors


def test_rumble_plays_the_guidance_force_and_the_toggle_silences_it(
    browser: Browser, live_server: LiveServer
) -> None:
    httpx.put(
        f"{live_server.url}/api/paradigm",
        json={"paradigm": "fixed-assistance"},
        headers=live_server.experimenter_headers,
    ).raise_for_status()
    page = _console(browser, live_server, live_server.operator_token, init=FAKE_GAMEPAD)
    page.evaluate("localStorage.removeItem('sgm-rumble')")
    f_max = page.evaluate("window.sgm.welcome.mappings.gamepad.f_max")
    page.wait_for_function("window.__rumble.filter(c => c.kind === 'dual-rumble').length >= 20")
    played = [c for c in page.evaluate("window.__rumble") if c["kind"] == "dual-rumble"]
    for c in played:
        force = math.hypot(*c["force_device"])
        assert c["strongMagnitude"] == pytest.approx(min(1.0, force / f_max), abs=1e-9), c
        assert c["weakMagnitude"] == c["strongMagnitude"]
        assert c["duration"] > 0 and not c["watchdog"] and not c["estop"]
    # the intensity follows the force: the force changes as the guidance pulls the tip
    assert len({round(c["strongMagnitude"], 6) for c in played}) > 1, played

    # off: it stops at once (one reset), nothing more is played, and the choice is remembered
    page.click("#rumble")
    assert page.locator("#rumble").get_attribute("aria-pressed") == "false"
    page.wait_for_function("window.__rumble.some(c => c.kind === 'reset')")
    # a state already on its way when the button was clicked may still land: count from ten
    # frames later (a loaded run saw one effect played after the reset)
    tick = live_server.runtime.snapshot()["tick"]
    page.wait_for_function(f"window.sgm.state.tick > {tick} + 10")
    n = page.evaluate("window.__rumble.length")
    tick = live_server.runtime.snapshot()["tick"]
    page.wait_for_function(f"window.sgm.state.tick > {tick} + 50")
    assert page.evaluate("window.__rumble.length") == n
    page.reload()  # (a new page: the stand-in's record starts empty)
    page.wait_for_function("window.sgm && window.sgm.connected && window.sgm.state")
    assert page.locator("#rumble").get_attribute("aria-pressed") == "false"

    # on again, then the emergency stop silences it
    page.click("#rumble")
    page.wait_for_function("window.__rumble.some(c => c.kind === 'dual-rumble')")
    page.keyboard.press("Space")
    page.wait_for_function("window.sgm.state.estop === true")
    page.wait_for_function("window.__rumble.at(-1).kind === 'reset'")
    assert all(not c.get("estop") for c in page.evaluate("window.__rumble"))
    _clear(live_server)


def test_the_experimenter_page_says_which_trial_saw_an_emergency_stop(
    browser: Browser, live_server: LiveServer
) -> None:
    url, headers = live_server.url, live_server.experimenter_headers
    who = httpx.post(
        f"{url}/api/participants", json={"code": "E01", "expertise": "naive"}, headers=headers
    )
    body = {"participant_id": who.json()["id"], "order": "fixed", "trials_per_paradigm": 1}
    session = httpx.post(f"{url}/api/sessions", json=body, headers=headers).json()
    trial = session["schedule"][0]["id"]
    httpx.post(f"{url}/api/trials/{trial}/start", headers=headers).raise_for_status()
    page = browser.new_page()
    page.goto(f"{url}/experimenter.html?token={live_server.experimenter_token}")
    page.select_option("#session-select", str(session["id"]))
    expect(page.locator("#live-estops")).to_have_text("0")
    page.click("#estop-raise")
    expect(page.locator("#estop-state")).to_have_text("EMERGENCY STOP")
    expect(page.locator("#live-estops")).to_have_text("1")
    page.click("#estop-clear")
    expect(page.locator("#estop-state")).to_have_text("e-stop clear")
    page.locator("#schedule tbody tr.running [data-action=stop]").click()
    row = page.locator(f'#schedule tbody tr[data-trial="{trial}"]')
    expect(row.locator(".status")).to_have_text("stopped")
    expect(row.locator(".estop-badge")).to_have_text("e-stop ×1")
    expect(page.locator("#schedule tbody tr").nth(1).locator(".estop-badge")).to_have_count(0)
