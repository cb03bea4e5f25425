"""The app's start-up: everything lazy is done before the control loop's first deadline."""

from __future__ import annotations

import pytest

from app.api.app import _warm_routes, create_app
from app.config import Settings


async def test_the_warm_up_request_walks_every_router_and_changes_nothing() -> None:
    app = create_app(Settings(viser_port=0, database_url="sqlite://"))
    rt = app.state.runtime
    events: list[tuple[str, dict[str, object]]] = []
    rt.event_sinks.append(lambda kind, data: events.append((kind, data)))
    tick = rt.snapshot()["tick"]
    assert await _warm_routes(app) == 404  # no route matches it: every router was tried
    assert await _warm_routes(app) == 404  # and again, as any later request would
    assert rt.snapshot()["tick"] == tick and not events and not rt.running
    # FastAPI >= 0.16x builds an included router's routes on the first request reaching it;
    # where it does, they are built now
    for route in app.router.routes:
        version = getattr(route, "_effective_candidates_version", "not lazy")
        assert version is not None, route


def test_while_serving_the_server_threads_run_at_server_nice(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The lifespan sets ``server_nice`` for the whole process (``use_nice``, tested on real
    threads in tests/live/test_timing.py), says what it got in /api/health, and goes back to
    the value it found at shutdown. Recorded here, not applied: this process keeps its priority."""
    import os

    from fastapi.testclient import TestClient

    from app.api import app as app_module

    calls: list[int] = []

    def fake_use_nice(nice: int) -> str:
        calls.append(nice)
        return f"nice {nice}"

    monkeypatch.setattr(app_module, "use_nice", fake_use_nice)
    monkeypatch.setattr(os, "getpriority", lambda which, who: 3)
    settings = Settings(viser_port=0, database_url="sqlite://", server_nice=-10)
    with TestClient(create_app(settings)) as c:
        assert c.get("/api/health").json()["loop"]["server_priority"] == "nice -10"
        assert calls == [-10]
    assert calls == [-10, 3]  # back to what it found
    off = Settings(viser_port=0, database_url="sqlite://", server_nice=0)
    with TestClient(create_app(off)) as c:
        assert "unchanged" in c.get("/api/health").json()["loop"]["server_priority"]
    assert calls == [-10, 3]


def test_starting_the_server_imports_no_plotting_or_statistics_library() -> None:
    """matplotlib, statsmodels and scipy.stats cost seconds of every start (each test server too);
    they are imported by the first figure or test a study asks for."""
    import subprocess
    import sys

    heavy = ("matplotlib", "statsmodels", "scipy.stats")
    code = f"import sys, app.api.app; print([m for m in {heavy!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
