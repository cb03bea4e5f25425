"""REST routers, one module per resource; create_app includes every router in ROUTERS."""

from __future__ import annotations

from fastapi import APIRouter

from app.api.routes import health, paradigm, scene

ROUTERS: list[APIRouter] = [health.router, scene.router, paradigm.router]

from app.api.routes import participants, questionnaires, sessions, trials  # noqa: E402

ROUTERS += [participants.router, sessions.router, trials.router, questionnaires.router]

from app.api.routes import replay, studies, workspace  # noqa: E402

ROUTERS += [studies.router, workspace.router, replay.router]
