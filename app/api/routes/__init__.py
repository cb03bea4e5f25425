"""REST routers, one module per resource; create_app includes every router in ROUTERS."""

from __future__ import annotations

from fastapi import APIRouter

from app.api.responses import document, method_fallbacks
from app.api.routes import (
    estop,
    forms,
    health,
    network,
    paradigm,
    participants,
    questionnaires,
    replay,
    scene,
    sessions,
    studies,
    trials,
    video,
    workspace,
)

# the order routes are matched in
ROUTERS: list[APIRouter] = [
    document(r)
    for r in [
        health.router,
        estop.router,
        scene.router,
        paradigm.router,
        network.router,
        participants.router,
        forms.router,
        sessions.router,
        trials.router,
        questionnaires.router,
        studies.router,
        workspace.router,
        replay.router,
        video.router,
    ]
]
ROUTERS.append(method_fallbacks(ROUTERS))  # last: the 405s of the paths above
