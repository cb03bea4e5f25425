"""Trials: start (reset + record), stop, abort, discard; status, metrics and recordings."""

from __future__ import annotations

from fastapi import APIRouter, Response
from fastapi.concurrency import run_in_threadpool

from app.api.deps import ExperimenterDep, IdPath, OperatorDep, StudyDep
from app.study.mcap_export import write_mcap
from app.study.samples import to_csv
from app.study.schemas import EventOut, TrialOut

router = APIRouter(prefix="/api/trials", tags=["study"])


@router.post("/{trial_id}/start")
def start(trial_id: IdPath, study: StudyDep, _: ExperimenterDep) -> TrialOut:
    """Reset robot and scene, set the paradigm, record. 409 while another trial runs."""
    return study.start_trial(trial_id)


@router.post("/{trial_id}/stop")
def stop(trial_id: IdPath, study: StudyDep, _: ExperimenterDep) -> TrialOut:
    """End the running trial early; it is kept and scored (status ``stopped``)."""
    return study.end_trial(trial_id, "stopped")


@router.post("/{trial_id}/abort")
def abort(trial_id: IdPath, study: StudyDep, _: ExperimenterDep) -> TrialOut:
    """End the running trial and flag it ``aborted``: kept, but left out of the plots."""
    return study.end_trial(trial_id, "aborted")


@router.post("/{trial_id}/discard")
def discard(trial_id: IdPath, study: StudyDep, _: ExperimenterDep) -> TrialOut:
    """Delete an ended trial's recording and make it ``pending`` again, to be re-run."""
    return study.discard_trial(trial_id)


@router.get("/{trial_id}")
def get_trial(trial_id: IdPath, study: StudyDep, _: OperatorDep) -> TrialOut:
    """Status and metrics (``sgm simulate --json`` keys), live while the trial runs."""
    return study.get_trial(trial_id)


@router.get("/{trial_id}/events")
def events(trial_id: IdPath, study: StudyDep, _: ExperimenterDep) -> list[EventOut]:
    """The trial's recorded events (buttons, watchdog, paradigm, connections, e-stops...)."""
    return study.trial_events(trial_id)


@router.get("/{trial_id}/samples.csv", responses={200: {"content": {"text/csv": {}}}})
async def samples_csv(trial_id: IdPath, study: StudyDep, _: ExperimenterDep) -> Response:
    rec = await run_in_threadpool(study.trial_samples, trial_id)
    return Response(
        to_csv(rec.samples, rec.n_items),
        media_type="text/csv",
        headers={"Content-Disposition": f'inline; filename="trial_{trial_id}.csv"'},
    )


@router.get(
    "/{trial_id}/recording.mcap",
    responses={200: {"content": {"application/octet-stream": {}}, "description": "for Foxglove"}},
)
async def recording_mcap(trial_id: IdPath, study: StudyDep, _: ExperimenterDep) -> Response:
    rec = await run_in_threadpool(study.trial_samples, trial_id)
    start_ns = int(rec.started_at.timestamp() * 1e9) if rec.started_at else 0
    meta = {"trial_id": str(trial_id), "paradigm": rec.paradigm, "status": rec.status}
    data = await run_in_threadpool(
        lambda: write_mcap(rec.samples, start_ns=start_ns, metadata=meta)
    )
    return Response(
        data,
        media_type="application/octet-stream",
        headers={"Content-Disposition": f'attachment; filename="trial_{trial_id}.mcap"'},
    )
