"""Trials: start (reset + record), stop, abort, discard; status, metrics and recordings.

The recordings (CSV, MCAP) are built in a worker process into a temporary file and streamed
from it (app.api.offload): a 10-minute trial never holds the control loop or the event loop.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Path
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, ConfigDict, Field

from app.api.deps import ExperimenterDep, IdPath, OperatorDep, StudyDep
from app.api.offload import OffloadDep, stream
from app.api.responses import errors
from app.lab import builds
from app.lab.schemas import CameraVideoOut, EventOut, TrialOut
from app.lab.service import StudyService

router = APIRouter(prefix="/api/trials", tags=["study"])


class StartIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    reason: str | None = Field(
        default=None,
        max_length=500,
        description="why the trial starts before the schedule's next one (its out_of_order event)",
    )


@router.post("/{trial_id}/start", responses=errors(404, 409, 503))
def start(
    trial_id: IdPath,
    study: StudyDep,
    _: ExperimenterDep,
    body: Annotated[StartIn | None, Body()] = None,
) -> TrialOut:
    """Reset robot and scene, set the paradigm, record. 409 while another trial runs."""
    return study.start_trial(trial_id, reason=None if body is None else body.reason)


@router.post("/{trial_id}/stop", responses=errors(404, 409, 503))
def stop(trial_id: IdPath, study: StudyDep, _: ExperimenterDep) -> TrialOut:
    """End the running trial early; it is kept and scored (status ``stopped``)."""
    return study.end_trial(trial_id, "stopped")


@router.post("/{trial_id}/abort", responses=errors(404, 409, 503))
def abort(trial_id: IdPath, study: StudyDep, _: ExperimenterDep) -> TrialOut:
    """End the running trial and flag it ``aborted``: kept, but left out of the plots."""
    return study.end_trial(trial_id, "aborted")


@router.post("/{trial_id}/discard", responses=errors(404, 409, 503))
def discard(trial_id: IdPath, study: StudyDep, _: ExperimenterDep) -> TrialOut:
    """Delete an ended trial's recording and make it ``pending`` again, to be re-run."""
    return study.discard_trial(trial_id)


@router.get("/{trial_id}", responses=errors(404))
def get_trial(trial_id: IdPath, study: StudyDep, _: OperatorDep) -> TrialOut:
    """Status and metrics (``sgm simulate --json`` keys), live while the trial runs."""
    return study.get_trial(trial_id)


@router.get("/{trial_id}/events", responses=errors(404))
def events(trial_id: IdPath, study: StudyDep, _: ExperimenterDep) -> list[EventOut]:
    """The trial's recorded events (buttons, watchdog, paradigm, connections, e-stops...)."""
    return study.trial_events(trial_id)


async def flushed(study: StudyService, trial_id: int) -> None:
    """The running trial's queued samples written first, so a worker reads them too."""
    if study.running_trial_id == trial_id:
        await run_in_threadpool(study.recorder.flush)


@router.get(
    "/{trial_id}/samples.csv", responses={200: {"content": {"text/csv": {}}}, **errors(404, 503)}
)
async def samples_csv(
    trial_id: IdPath, study: StudyDep, work: OffloadDep, _: ExperimenterDep
) -> StreamingResponse:
    await flushed(study, trial_id)
    f = await work.to_file(builds.trial_csv, trial_id, suffix=".csv")
    return stream(f, media_type="text/csv", filename=f"trial_{trial_id}.csv", disposition="inline")


@router.get(
    "/{trial_id}/recording.mcap",
    responses={
        200: {"content": {"application/octet-stream": {}}, "description": "for Foxglove"},
        **errors(404, 503),
    },
)
async def recording_mcap(
    trial_id: IdPath, study: StudyDep, work: OffloadDep, _: ExperimenterDep
) -> StreamingResponse:
    await flushed(study, trial_id)
    f = await work.to_file(builds.trial_mcap, trial_id, suffix=".mcap")
    return stream(f, media_type="application/octet-stream", filename=f"trial_{trial_id}.mcap")


CameraPath = Annotated[
    str, Path(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_-][A-Za-z0-9_.-]*$")
]


@router.get("/{trial_id}/video", responses=errors(404))
def video(trial_id: IdPath, study: StudyDep, _: ExperimenterDep) -> list[CameraVideoOut]:
    """The cameras recorded with the trial, each frame's trial time (for the replay page)."""
    return study.trial_video(trial_id)


@router.get(
    "/{trial_id}/video/{camera}",
    responses={
        200: {"content": {"video/mp4": {}, "video/webm": {}}, "description": "as recorded"},
        **errors(404, 409),
    },
)
async def camera_video(
    trial_id: IdPath, camera: CameraPath, study: StudyDep, _: ExperimenterDep
) -> StreamingResponse:
    """One camera's file of the trial (H.264 in MP4, or VP9 in WebM), its pts the trial times."""
    v = study.camera_video(trial_id, camera)
    f = await run_in_threadpool(v.path.open, "rb")
    return stream(f, media_type=v.mime, filename=f"trial_{trial_id}_{v.path.name}")
