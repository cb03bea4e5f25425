"""Sessions: a participant's counterbalanced schedule, its export, responses, events, plots;
the whole study's export."""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from typing import IO

from fastapi import APIRouter, Response, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from app.api.deps import ExperimenterDep, IdPath, OperatorDep, StudyDep
from app.study.figures import render_figure
from app.study.schemas import EventOut, ResponseOut, SessionIn, SessionOut
from app.study.service import StudyService

router = APIRouter(prefix="/api", tags=["study"])

PNG = {"content": {"image/png": {}}, "description": "the figure as PNG"}


@router.post("/sessions", status_code=status.HTTP_201_CREATED)
def create_session(body: SessionIn, study: StudyDep, _: ExperimenterDep) -> SessionOut:
    return study.create_session(**body.model_dump())


@router.get("/sessions")
def list_sessions(study: StudyDep, _: ExperimenterDep) -> list[SessionOut]:
    return study.list_sessions()


@router.get("/sessions/{session_id}")
def get_session(session_id: IdPath, study: StudyDep, _: OperatorDep) -> SessionOut:
    """Readable with the operator token too: the participant's tablet shows the schedule."""
    return study.get_session(session_id)


@router.get("/sessions/{session_id}/responses")
def list_responses(session_id: IdPath, study: StudyDep, _: ExperimenterDep) -> list[ResponseOut]:
    return study.list_responses(session_id)


@router.get(
    "/sessions/{session_id}/export",
    responses={200: {"content": {"application/zip": {}}, "description": "the session as a zip"}},
)
async def export_session(session_id: IdPath, study: StudyDep, _: ExperimenterDep) -> Response:
    data = await run_in_threadpool(study.export_session, session_id)
    return Response(
        data,
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="session_{session_id}.zip"'},
    )


@router.get("/sessions/{session_id}/events")
def list_events(session_id: IdPath, study: StudyDep, _: ExperimenterDep) -> list[EventOut]:
    """The recorded events of every trial of the session, in order."""
    return study.session_events(session_id)


SPOOL = 32 * 1024 * 1024  # a study zip past this goes to a temporary file, not memory
CHUNK = 1024 * 1024


def _chunks(f: IO[bytes]) -> Iterator[bytes]:
    """The finished zip in chunks; the temporary file goes when the last one is sent."""
    try:
        f.seek(0)
        while block := f.read(CHUNK):
            yield block
    finally:
        f.close()


@router.get(
    "/study/export",
    responses={200: {"content": {"application/zip": {}}, "description": "every session"}},
)
async def export_study(study: StudyDep, _: ExperimenterDep) -> StreamingResponse:
    """Built in the thread pool into a temporary file (never on the event loop, never whole
    in memory past 32 MiB), then streamed from it in 1 MiB chunks."""
    f = tempfile.SpooledTemporaryFile(max_size=SPOOL)  # noqa: SIM115 (_chunks closes it)
    try:
        await run_in_threadpool(study.export_study, f)
    except BaseException:
        f.close()
        raise
    size = f.tell()
    return StreamingResponse(
        _chunks(f),
        media_type="application/zip",
        headers={
            "Content-Disposition": 'attachment; filename="study.zip"',
            "Content-Length": str(size),
        },
    )


async def png(study: StudyService, kind: str, session_id: int | None) -> Response:
    data = await run_in_threadpool(render_figure, study, kind, session_id)
    return Response(data, media_type="image/png", headers={"Cache-Control": "no-store"})


@router.get("/sessions/{session_id}/plots/{kind}.png", responses={200: PNG})
async def session_plot(
    session_id: IdPath, kind: str, study: StudyDep, _: ExperimenterDep
) -> Response:
    """placement-error, execution-time, error-vs-time, assistance or ratings, for one session."""
    return await png(study, kind, session_id)


@router.get("/study/plots/{kind}.png", responses={200: PNG})
async def study_plot(kind: str, study: StudyDep, _: ExperimenterDep) -> Response:
    """The same figures over every session of the study (aborted trials left out)."""
    return await png(study, kind, None)
