"""The study's request and response shapes, shared by the service and the REST routes.

The service returns these models and the routes declare them as their response models, so a
field is defined once and an answer is validated once. Field order is the JSON key order.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool

from app.control.paradigms import SLUGS
from app.core.fields import Count, Id, Seed, UtcTime
from app.episode.samples import Sample
from app.lab.schedule import Order


class ParticipantIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    code: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$", examples=["P01"])
    expertise: Literal["expert", "naive"]
    notes: str = Field(default="", max_length=4000)


class ParticipantOut(ParticipantIn):
    id: int
    created_at: UtcTime


class SessionIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    participant_id: Id
    # the slugs as the schema's enum; the service names an unknown one in its 422
    paradigms: list[
        Annotated[str, Field(max_length=64, json_schema_extra={"enum": list(SLUGS)})]
    ] = Field(default_factory=lambda: list(SLUGS), min_length=1, max_length=64)
    trials_per_paradigm: Count = Field(default=5, ge=1, le=100)
    order: Order = "random"
    seed: Seed | None = Field(default=None, description="random order and simulator seeds")
    questionnaires: list[Annotated[str, Field(max_length=64)]] | None = Field(
        default=None,
        max_length=64,
        description="instrument ids the participant answers (default: post-paradigm, nasa-tlx, "
        "nasa-tlx-weights, ranking; consent comes first when the server requires it)",
    )
    allow_paradigm_switch: StrictBool = Field(
        default=False,
        description="the study switches paradigms live inside its trials (PUT /api/paradigm, "
        "the socket's set_paradigm); each switch is recorded as a paradigm event of the trial. "
        "Otherwise a switch while a trial runs is refused with 409",
    )


class TrialBrief(BaseModel):
    id: int
    session_id: int
    index: int
    paradigm: str
    repetition: int
    status: str
    seed: int | None
    started_at: UtcTime | None
    ended_at: UtcTime | None


class TrialOut(TrialBrief):
    metrics: dict[str, Any] | None
    scene: dict[str, Any] | None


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
    questionnaires: list[str]
    allow_paradigm_switch: bool = False
    created_at: UtcTime
    schedule: list[TrialBrief]
    next_trial_id: int | None
    running_trial_id: int | None


class ResponseIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    paradigm: str | None = Field(
        default=None,
        max_length=64,
        description="the block: the paradigm just rated; null for a once-per-session, "
        "end-of-session or consent instrument",
    )
    questionnaire: str = Field(max_length=64, examples=["post-paradigm", "nasa-tlx"])
    answers: dict[Annotated[str, Field(max_length=64)], Any] = Field(max_length=256)
    replace: bool = Field(
        default=False,
        description="experimenter only: supersede the standing answer to this instrument and "
        "block (kept, marked replaced) instead of a 409",
    )


class ResponseOut(BaseModel):
    id: int
    session_id: int
    paradigm: str | None
    questionnaire: str
    answers: dict[str, Any]
    scores: dict[str, float] = Field(default_factory=dict, description="see docs/studies-api.md")
    version: str | None = Field(default=None, description="the instrument's, when answered")
    recorded_by: str | None = Field(default=None, description="experimenter or participant")
    created_at: UtcTime


class EventOut(BaseModel):
    """A recorded runtime event: ``kind`` (button, watchdog, paradigm, connection, estop,
    device_link, task_done, start_failed, out_of_order) and its data as the runtime emitted it
    (``t``: trial time, s)."""

    id: int
    trial_id: int | None
    at: UtcTime = Field(description="when it was recorded (UTC)")
    kind: str
    data: dict[str, Any]


class WithdrawalOut(BaseModel):
    """What is kept of a withdrawn participant: the id and the time, nothing else."""

    participant_id: int
    withdrawn_at: UtcTime


@dataclass(frozen=True, slots=True)
class TrialRecording:
    """A trial's recorded samples and what the file exports need of the trial (not an API body)."""

    trial_id: int
    paradigm: str
    status: str
    started_at: datetime | None
    n_items: int
    samples: list[Sample] = field(repr=False)


class CameraVideoOut(BaseModel):
    """One camera's recording of a trial, for the replay page (app/video/files.py)."""

    camera: str
    mime: str = Field(examples=["video/mp4"])
    format: str = Field(description="foxglove.CompressedVideo's: h264 or vp9")
    # the trial time of each frame in the file, in order: the pts, so frame k plays at times[k]
    times: list[float]
    dropped: int = Field(description="frames not written: the encoder could not keep up")
