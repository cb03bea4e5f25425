"""Trials: start (reset + record), stop, abort, discard; status, metrics and recordings."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Response
from fastapi.concurrency import run_in_threadpool

from app.api.deps import ExperimenterDep, OperatorDep
from app.api.routes.participants import http_error
from app.api.routes.sessions import TrialBrief
from app.study.db import Trial
from app.study.mcap_export import write_mcap
from app.study.samples import Sample, to_csv
from app.study.service import StudyDep, StudyError, StudyService

router = APIRouter(prefix="/api/trials", tags=["study"])


class TrialOut(TrialBrief):
    metrics: dict[str, Any] | None
    scene: dict[str, Any] | None


def _do(fn: Any, *args: object) -> TrialOut:
    try:
        return TrialOut(**fn(*args))
    except StudyError as exc:
        raise http_error(exc) from None


@router.post("/{trial_id}/start")
def start(trial_id: int, study: StudyDep, _: ExperimenterDep) -> TrialOut:
    """Reset robot and scene, set the paradigm, record. 409 while another trial runs."""
    return _do(study.start_trial, trial_id)


@router.post("/{trial_id}/stop")
def stop(trial_id: int, study: StudyDep, _: ExperimenterDep) -> TrialOut:
    """End the running trial early; it is kept and scored (status ``stopped``)."""
    return _do(study.end_trial, trial_id, "stopped")


@router.post("/{trial_id}/abort")
def abort(trial_id: int, study: StudyDep, _: ExperimenterDep) -> TrialOut:
    """End the running trial and flag it ``aborted``: kept, but left out of the plots."""
    return _do(study.end_trial, trial_id, "aborted")


@router.post("/{trial_id}/discard")
def discard(trial_id: int, study: StudyDep, _: ExperimenterDep) -> TrialOut:
    """Delete an ended trial's recording and make it ``pending`` again, to be re-run."""
    return _do(study.discard_trial, trial_id)


@router.get("/{trial_id}")
def get_trial(trial_id: int, study: StudyDep, _: OperatorDep) -> TrialOut:
    """Status and metrics (``sgm simulate --json`` keys), live while the trial runs."""
    return _do(study.get_trial, trial_id)


def _samples(study: StudyService, trial_id: int) -> tuple[list[Sample], int, Trial]:
    try:
        return study.trial_samples(trial_id)
    except StudyError as exc:
        raise http_error(exc) from None


@router.get("/{trial_id}/samples.csv", responses={200: {"content": {"text/csv": {}}}})
async def samples_csv(trial_id: int, study: StudyDep, _: ExperimenterDep) -> Response:
    samples, n_items, _t = await run_in_threadpool(_samples, study, trial_id)
    return Response(
        to_csv(samples, n_items),
        media_type="text/csv",
        headers={"Content-Disposition": f'inline; filename="trial_{trial_id}.csv"'},
    )


@router.get(
    "/{trial_id}/recording.mcap",
    responses={200: {"content": {"application/octet-stream": {}}, "description": "for Foxglove"}},
)
async def recording_mcap(trial_id: int, study: StudyDep, _: ExperimenterDep) -> Response:
    samples, _n, t = await run_in_threadpool(_samples, study, trial_id)
    start_ns = int(t.started_at.timestamp() * 1e9) if t.started_at else 0
    meta = {"trial_id": str(trial_id), "paradigm": t.paradigm, "status": t.status}
    data = await run_in_threadpool(lambda: write_mcap(samples, start_ns=start_ns, metadata=meta))
    return Response(
        data,
        media_type="application/octet-stream",
        headers={"Content-Disposition": f'attachment; filename="trial_{trial_id}.mcap"'},
    )
