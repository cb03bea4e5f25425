"""The task layout: read it, replace it, and reset the trial."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field

from app.api.deps import ExperimenterDep, RuntimeDep
from app.control.paradigms import ParadigmError, blended, preset
from app.core.scene import Scene
from app.core.vectors import Vec3

router = APIRouter(prefix="/api", tags=["scene"])


class ResetRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    paradigm: str | None = Field(default=None, description="a slug; default: the current one")
    alpha: Vec3 | None = None
    guidance: str = "none"
    seed: int | None = None


@router.get("/scene")
def get_scene(runtime: RuntimeDep) -> Scene:
    return runtime.scene


@router.put("/scene")
def put_scene(scene: Scene, runtime: RuntimeDep, _: ExperimenterDep) -> Scene:
    """Replace the layout; this resets the robot and the controller (do it between trials)."""
    runtime.reset(paradigm=runtime.paradigm, scene=scene)
    return runtime.scene


@router.post("/reset")
def reset(body: ResetRequest, runtime: RuntimeDep, _: ExperimenterDep) -> dict[str, object]:
    """Start over: robot, cubes, controller and the operator's buttons."""
    try:
        if body.alpha is not None:
            par = blended(list(body.alpha), body.guidance)
        else:
            par = preset(body.paradigm) if body.paradigm else runtime.paradigm
    except ParadigmError as exc:
        raise HTTPException(status_code=400, detail=str(exc)) from None
    runtime.reset(paradigm=par, seed=body.seed)
    return runtime.snapshot()
