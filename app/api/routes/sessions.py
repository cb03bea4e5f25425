"""Sessions: a participant's counterbalanced schedule, its export, responses and plots."""

from __future__ import annotations

from datetime import datetime
from typing import Any

import pandas as pd
from fastapi import APIRouter, HTTPException, Response, status
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from app.api.deps import ExperimenterDep, OperatorDep
from app.api.routes.participants import http_error
from app.control.paradigms import SLUGS
from app.study.questionnaires import AnswerError
from app.study.schedule import Order
from app.study.service import StudyDep, StudyError, StudyService

router = APIRouter(prefix="/api", tags=["study"])

PNG = {"content": {"image/png": {}}, "description": "the figure as PNG"}


class SessionIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    participant_id: int
    paradigms: list[str] = Field(default_factory=lambda: list(SLUGS), min_length=1)
    trials_per_paradigm: int = Field(default=5, ge=1, le=100)
    order: Order = "random"
    seed: int | None = Field(default=None, description="random order and simulator seeds")


class TrialBrief(BaseModel):
    id: int
    session_id: int
    index: int
    paradigm: str
    repetition: int
    status: str
    seed: int | None
    started_at: datetime | None
    ended_at: datetime | None


class SessionOut(BaseModel):
    id: int
    participant_id: int
    participant: str
    expertise: str
    paradigms: list[str]
    trials_per_paradigm: int
    order: str
    seed: int | None
    ordinal: int = Field(description="the participant's position in the study (Latin-square row)")
    created_at: datetime
    schedule: list[TrialBrief]
    next_trial_id: int | None
    running_trial_id: int | None


class ResponseIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    paradigm: str
    questionnaire: str = Field(examples=["post-paradigm", "nasa-tlx"])
    answers: dict[str, Any]


class ResponseOut(ResponseIn):
    id: int
    session_id: int
    created_at: datetime


@router.post("/sessions", status_code=status.HTTP_201_CREATED)
def create_session(body: SessionIn, study: StudyDep, _: ExperimenterDep) -> SessionOut:
    try:
        return SessionOut(**study.create_session(**body.model_dump()))
    except StudyError as exc:
        raise http_error(exc) from None


@router.get("/sessions")
def list_sessions(study: StudyDep, _: ExperimenterDep) -> list[SessionOut]:
    return [SessionOut(**s) for s in study.list_sessions()]


@router.get("/sessions/{session_id}")
def get_session(session_id: int, study: StudyDep, _: OperatorDep) -> SessionOut:
    """Readable with the operator token too: the participant's tablet shows the schedule."""
    try:
        return SessionOut(**study.get_session(session_id))
    except StudyError as exc:
        raise http_error(exc) from None


@router.post("/sessions/{session_id}/responses", status_code=status.HTTP_201_CREATED)
def add_response(session_id: int, body: ResponseIn, study: StudyDep, _: OperatorDep) -> ResponseOut:
    """The operator token may post: the participant fills the form on a tablet."""
    try:
        return ResponseOut(**study.add_response(session_id, **body.model_dump()))
    except AnswerError as exc:
        detail = [
            {"loc": ["body", "answers", f], "msg": m, "type": "value_error"} for f, m in exc.errors
        ]
        raise HTTPException(status_code=422, detail=detail) from None
    except StudyError as exc:
        raise http_error(exc) from None


@router.get("/sessions/{session_id}/responses")
def list_responses(session_id: int, study: StudyDep, _: ExperimenterDep) -> list[ResponseOut]:
    try:
        return [ResponseOut(**r) for r in study.list_responses(session_id)]
    except StudyError as exc:
        raise http_error(exc) from None


@router.get(
    "/sessions/{session_id}/export",
    responses={200: {"content": {"application/zip": {}}, "description": "the session as a zip"}},
)
async def export_session(session_id: int, study: StudyDep, _: ExperimenterDep) -> Response:
    try:
        data = await run_in_threadpool(study.export_session, session_id)
    except StudyError as exc:
        raise http_error(exc) from None
    return Response(
        data,
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="session_{session_id}.zip"'},
    )


def ratings_frame(responses: list[dict[str, Any]]) -> pd.DataFrame:
    """Numeric answers in long form: paradigm, questionnaire, item, value."""
    rows = [
        {"paradigm": r["paradigm"], "questionnaire": r["questionnaire"], "item": k, "value": v}
        for r in responses
        for k, v in r["answers"].items()
        if isinstance(v, int | float) and not isinstance(v, bool)
    ]
    return pd.DataFrame(rows, columns=["paradigm", "questionnaire", "item", "value"])


def render_plot(study: StudyService, kind: str, session_id: int | None) -> bytes:
    from app.study import plots

    if kind not in plots.KINDS:
        raise StudyError(
            f"unknown plot kind {kind!r}; choose one of {', '.join(plots.KINDS)}", status=404
        )
    if kind == "ratings":
        frame = ratings_frame(study.list_responses(session_id))
    else:
        frame = plots.metrics_frame(study.summaries(session_id))
    title = f"session {session_id}" if session_id is not None else "study"
    try:
        return plots.render(kind, frame, title=title)
    except ValueError as exc:
        raise StudyError(str(exc).splitlines()[0], status=422) from None


async def png(study: StudyService, kind: str, session_id: int | None) -> Response:
    try:
        data = await run_in_threadpool(render_plot, study, kind, session_id)
    except StudyError as exc:
        raise http_error(exc) from None
    return Response(data, media_type="image/png", headers={"Cache-Control": "no-store"})


@router.get("/sessions/{session_id}/plots/{kind}.png", responses={200: PNG})
async def session_plot(session_id: int, kind: str, study: StudyDep, _: ExperimenterDep) -> Response:
    """placement-error, execution-time, error-vs-time, assistance or ratings, for one session."""
    return await png(study, kind, session_id)


@router.get("/study/plots/{kind}.png", responses={200: PNG})
async def study_plot(kind: str, study: StudyDep, _: ExperimenterDep) -> Response:
    """The same figures over every session of the study (aborted trials left out)."""
    return await png(study, kind, None)
