"""The app's start-up: everything lazy is done before the control loop's first deadline."""

from __future__ import annotations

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
