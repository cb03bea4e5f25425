"""Workspace scan: locate the cubes and targets with the cameras and set the scene from them.

As in the paper, this runs once before a trial: real camera files and images (multipart), or the
simulator's four synthetic RGB-D cameras. The annotated images are kept for the experimenter page.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, File, HTTPException, Request, Response, UploadFile

from app.api.deps import ExperimenterDep, RuntimeDep, StudyDep
from app.live.runtime import Runtime
from app.study.service import StudyService
from app.vision.errors import VisionError
from app.vision.scan import (
    CameraInput,
    ScanResult,
    annotate,
    apply_to_scene,
    locate,
    scan_simulated,
)

router = APIRouter(prefix="/api/workspace", tags=["workspace"])


def _refuse_during_trial(study: StudyService) -> None:
    running = study.running_trial_id
    if running is not None:
        raise HTTPException(409, f"trial {running} is running; stop or abort it before scanning")


def _apply(
    request: Request, runtime: Runtime, result: ScanResult, images: list[bytes]
) -> dict[str, Any]:
    scene = apply_to_scene(runtime.scene, result)
    runtime.reset(paradigm=runtime.paradigm, scene=scene)
    request.app.state.scan_images = [
        annotate(img, result, camera=i) for i, img in enumerate(images)
    ]
    return {
        **result.to_json(),
        "scene": scene.model_dump(),
        "images": [f"/api/workspace/scan/images/{i}.png" for i in range(len(images))],
    }


@router.post("/scan")
async def scan(
    request: Request,
    runtime: RuntimeDep,
    study: StudyDep,
    _: ExperimenterDep,
    cameras: Annotated[list[UploadFile], File(description="one camera file (JSON) per camera")],
    images: Annotated[list[UploadFile], File(description="the colour image of each camera")],
    depths: Annotated[list[UploadFile] | None, File(description="aligned depth PNGs")] = None,
) -> dict[str, Any]:
    """Locate the objects in real images and move the scene's items and targets there."""
    _refuse_during_trial(study)
    if len(cameras) != len(images) or (depths and len(depths) != len(cameras)):
        raise HTTPException(422, "send one image (and, if any, one depth) per camera file")
    raw = [await f.read() for f in images]
    try:
        inputs = [
            CameraInput.from_bytes(
                await cam.read(),
                raw[i],
                await depths[i].read() if depths else None,
                name=images[i].filename or f"camera {i + 1}",
            )
            for i, cam in enumerate(cameras)
        ]
        result = locate(inputs)
    except VisionError as exc:
        raise HTTPException(422, str(exc)) from None
    return _apply(request, runtime, result, raw)


@router.post("/scan/simulated")
def scan_sim(
    request: Request, runtime: RuntimeDep, study: StudyDep, _: ExperimenterDep, seed: int = 0
) -> dict[str, Any]:
    """Render the simulator's four cameras of the current scene and scan them."""
    _refuse_during_trial(study)
    try:
        result, views = scan_simulated(runtime.scene, seed=seed)
    except VisionError as exc:
        raise HTTPException(422, str(exc)) from None
    return _apply(request, runtime, result, [v.image_png() for v in views])


@router.get("/scan/images/{index}.png")
def scan_image(request: Request, index: int) -> Response:
    images: list[bytes] = getattr(request.app.state, "scan_images", [])
    if not 0 <= index < len(images):
        raise HTTPException(404, "no such scan image: run a scan first")
    return Response(images[index], media_type="image/png")
