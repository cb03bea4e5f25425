"""Participants of a study: a code (no names), expert or naive, free notes."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from fastapi import APIRouter, HTTPException, status
from pydantic import BaseModel, ConfigDict, Field

from app.api.deps import ExperimenterDep
from app.study.service import StudyDep, StudyError

router = APIRouter(prefix="/api", tags=["study"])


class ParticipantIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    code: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$", examples=["P01"])
    expertise: Literal["expert", "naive"]
    notes: str = Field(default="", max_length=4000)


class ParticipantOut(ParticipantIn):
    id: int
    created_at: datetime


def http_error(exc: StudyError) -> HTTPException:
    return HTTPException(status_code=exc.status, detail=str(exc))


@router.post("/participants", status_code=status.HTTP_201_CREATED)
def create_participant(body: ParticipantIn, study: StudyDep, _: ExperimenterDep) -> ParticipantOut:
    try:
        return ParticipantOut(**study.create_participant(**body.model_dump()))
    except StudyError as exc:
        raise http_error(exc) from None


@router.get("/participants")
def list_participants(study: StudyDep, _: ExperimenterDep) -> list[ParticipantOut]:
    return [ParticipantOut(**p) for p in study.list_participants()]
