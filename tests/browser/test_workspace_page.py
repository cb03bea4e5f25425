"""The experimenter page's workspace scan and simulation-study cards, in Debian's Chromium."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Browser, expect

if TYPE_CHECKING:
    from conftest import LiveServer


@pytest.mark.browser
def test_scan_shows_detections_and_studies_show_reports(
    live_server_factory, browser: Browser, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    studies = tmp_path / "studies"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "app.cli",
            "study",
            "compare",
            "--trials",
            "1",
            "--operators",
            "expert",
            "--workers",
            "1",
            "--out",
            str(studies / "cmp"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    server: LiveServer = live_server_factory(studies_dir=str(studies))
    page = browser.new_page(viewport={"width": 1400, "height": 1800})
    page.goto(f"{server.url}/experimenter.html?token={server.experimenter_token}")
    page.click("#scan-sim")
    expect(page.locator("#scan-objects tbody tr")).to_have_count(4, timeout=60_000)
    expect(page.locator("#scan-missing")).to_have_text("every object located")
    expect(page.locator("#scan-images-out img")).to_have_count(4)
    page.wait_for_function(
        "[...document.querySelectorAll('#scan-images-out img')].every(i => i.naturalWidth > 0)"
    )
    page.locator("#workspace-card").screenshot(path=str(tmp_path / "scan.png"))

    page.click("#study-refresh")
    page.select_option("#study-select", "cmp")
    expect(page.locator("#study-report")).to_contain_text("mostly-autonomous")
    expect(page.locator("#study-plots img").first).to_be_visible()
    page.wait_for_function(
        "[...document.querySelectorAll('#study-plots img')].every(i => i.naturalWidth > 0)"
    )
