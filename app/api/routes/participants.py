"""Participants of a study: a code (no names), expert or naive, free notes."""

from __future__ import annotations

from fastapi import APIRouter, status

from app.api.deps import ExperimenterDep, StudyDep
from app.study.schemas import ParticipantIn, ParticipantOut

router = APIRouter(prefix="/api", tags=["study"])


@router.post("/participants", status_code=status.HTTP_201_CREATED)
def create_participant(body: ParticipantIn, study: StudyDep, _: ExperimenterDep) -> ParticipantOut:
    return study.create_participant(**body.model_dump())


@router.get("/participants")
def list_participants(study: StudyDep, _: ExperimenterDep) -> list[ParticipantOut]:
    return study.list_participants()
