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


def test_while_serving_every_thread_runs_at_server_nice() -> None:
    """In a child process (the test process keeps its priority): the lifespan sets every
    thread, the control loop's and viser's included, to ``server_nice`` and says so in
    /api/health. Raising the value, as here, needs no privilege; lowering it needs CAP_SYS_NICE."""
    import os
    import subprocess
    import sys

    if not os.path.isdir("/proc/self/task") or os.getpriority(os.PRIO_PROCESS, 0) > 7:
        pytest.skip("no nice values here, or this process runs above nice 7 already")
    script = """
import os
from fastapi.testclient import TestClient
from app.api.app import create_app
from app.config import Settings
with TestClient(create_app(Settings(database_url="sqlite://", viser_port=0, server_nice=7))) as c:
    said = c.get("/api/health").json()["loop"]["server_priority"]
    nices = {os.getpriority(os.PRIO_PROCESS, int(t)) for t in os.listdir("/proc/self/task")}
print(said.replace(" ", "_"), sorted(nices))
"""
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True
    ).stdout.split(maxsplit=1)
    assert out == ["nice_7", "[7]\n"], out
