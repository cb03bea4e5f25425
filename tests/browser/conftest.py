"""Debian's Chromium driven by Playwright (its own browser download does not work here)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import pytest
from playwright.sync_api import Browser, BrowserContext, Page, expect, sync_playwright

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


# bounds on how long an expectation waits, not on the system's speed: Playwright's 5 s default
# runs out now and then on a loaded 2-core machine rendering WebGL in software
expect.set_options(timeout=30_000)
ACTION_TIMEOUT_MS = 90_000


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    if not os.path.exists(CHROMIUM):
        message = f"{CHROMIUM} is missing: run `make system-deps` (apt-get install chromium)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    with sync_playwright() as pw, pytest.MonkeyPatch.context() as mp:
        _patient_pages(mp)
        b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            yield b
        finally:
            b.close()


def _patient_pages(mp: pytest.MonkeyPatch) -> None:
    """Every page and context waits up to ACTION_TIMEOUT_MS for an action (a click, a
    screenshot): a bound on the wait, not on speed. With three test workers on two cores, a
    renderer drawing the 3D view in software WebGL once took over 30 s (Playwright's default)
    to take a screenshot or hit-test a click."""
    new_page, new_context = Browser.new_page, Browser.new_context

    def page(self: Browser, *args: Any, **kwargs: Any) -> Page:
        p = new_page(self, *args, **kwargs)
        p.set_default_timeout(ACTION_TIMEOUT_MS)
        return p

    def context(self: Browser, *args: Any, **kwargs: Any) -> BrowserContext:
        c = new_context(self, *args, **kwargs)
        c.set_default_timeout(ACTION_TIMEOUT_MS)
        return c

    mp.setattr(Browser, "new_page", page)
    mp.setattr(Browser, "new_context", context)


@pytest.fixture(autouse=True)
def _close_pages(request: pytest.FixtureRequest) -> Iterator[None]:
    """Close every page a test opened when it ends. A page left open keeps drawing its 3D view
    in software WebGL through the file's later tests: test_console_link.py took 210 CPU s and
    105 s alone with its pages left open (2026-12-17), 97 CPU s for its tests run one by one."""
    yield
    if "browser" in request.fixturenames:
        browser: Browser = request.getfixturevalue("browser")
        for context in list(browser.contexts):
            context.close()
