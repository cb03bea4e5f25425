"""The paradigm in force: read it, or switch it live (bumpless)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field

from app.api.deps import ExperimenterDep, RuntimeDep, StudyDep
from app.api.responses import errors
from app.control.paradigms import PRESETS, ParadigmError, blended, guidance_modes, preset
from app.core.fields import FRACTION_ITEMS, StrictVec3
from app.live.protocol import paradigm_dict

router = APIRouter(prefix="/api", tags=["paradigm"])


SLUG_ENUM: dict[str, Any] = {"enum": [*PRESETS, None]}
ONE_OF_PARADIGM_OR_ALPHA: dict[str, Any] = {
    "oneOf": [
        {"required": ["paradigm"], "properties": {"paradigm": {"type": "string"}}},
        {"required": ["alpha"], "properties": {"alpha": {"type": "array"}}},
    ]
}


class ParadigmRequest(BaseModel):
    """A preset slug, or explicit per-axis autonomy alpha with a guidance mode."""

    # (the schema says what the route checks: a slug or alpha, not both; enums, for clients)
    model_config = ConfigDict(extra="forbid", json_schema_extra=ONE_OF_PARADIGM_OR_ALPHA)

    paradigm: str | None = Field(default=None, max_length=64, json_schema_extra=SLUG_ENUM)
    alpha: StrictVec3 | None = Field(default=None, json_schema_extra=FRACTION_ITEMS)
    guidance: str | None = Field(default=None, max_length=64)
    via: str | None = Field(
        default=None,
        max_length=64,
        pattern=r"^[\w .,:()/-]*$",
        description="where the switch came from (e.g. 'experimenter page'): kept in the event",
    )


def _switch(study: StudyDep) -> dict[str, object]:
    """Whether a switch would be taken now: not while a trial runs under its own paradigm."""
    running = study.running_trial_id or study.recorder.paused_trial
    allowed = running is None or study.switch_allowed
    why = (
        ""
        if allowed
        else f"trial {running} runs under its own paradigm: its session does not ask for live "
        "switches (allow_paradigm_switch); stop or abort it to switch"
    )
    return {"allowed": allowed, "running_trial_id": running, "why": why}


def _current(runtime: RuntimeDep, study: StudyDep) -> dict[str, object]:
    return {
        **paradigm_dict(runtime.paradigm),
        "alpha_effective": list(runtime.state.alpha),
        "presets": {slug: paradigm_dict(p) for slug, p in PRESETS.items()},
        "guidance_modes": list(guidance_modes()),
        "switch": _switch(study),
    }


@router.get("/paradigm")
def get_paradigm(runtime: RuntimeDep, study: StudyDep) -> dict[str, object]:
    return _current(runtime, study)


@router.put("/paradigm", responses=errors(400, 409))
def put_paradigm(
    body: ParadigmRequest, runtime: RuntimeDep, study: StudyDep, _: ExperimenterDep
) -> dict[str, object]:
    """Switch live, bumpless. While a trial runs only if its session asks for it (409
    otherwise, and while a trial starts); the switch is then one of the trial's recorded
    ``paradigm`` events."""
    try:
        if body.paradigm is not None and body.alpha is not None:
            raise ParadigmError("give either paradigm or alpha, not both")
        if body.paradigm is not None:
            par = preset(body.paradigm)
            if body.guidance is not None:
                par = blended(par.alpha, body.guidance)
        elif body.alpha is not None:
            par = blended(list(body.alpha), body.guidance or "none")
        else:
            raise ParadigmError("give paradigm (a slug) or alpha")
    except ParadigmError as exc:
        raise HTTPException(status_code=400, detail=str(exc)) from None
    by = f"experimenter ({body.via or 'PUT /api/paradigm'})"
    study.switch_paradigm(lambda: runtime.set_paradigm(par, by=by))
    return _current(runtime, study)
