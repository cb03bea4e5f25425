"""Workspace scan: locate the cubes and targets with the cameras and set the scene from them.

As in the paper, this runs once before a trial: real camera files and images (multipart), or the
simulator's four synthetic RGB-D cameras. The annotated images are kept for the experimenter page.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, File, HTTPException, Query, Request, Response, UploadFile

from app.api.deps import ExperimenterDep, RuntimeDep, StudyDep
from app.api.uploads import (
    MAX_CAMERA_FILE_BYTES,
    MAX_CAMERAS,
    MAX_IMAGE_BYTES,
    UploadRejected,
    check_image,
)
from app.core.fields import SEED_MAX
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
    try:
        scene = apply_to_scene(runtime.scene, result)
    except ValueError as exc:  # a located object outside the workspace
        raise HTTPException(422, f"the scan put an object outside the workspace: {exc}") from None
    runtime.reset(paradigm=runtime.paradigm, scene=scene)
    request.app.state.scan_images = [
        annotate(img, result, camera=i) for i, img in enumerate(images)
    ]
    return {
        **result.to_json(),
        "scene": scene.model_dump(),
        "images": [f"/api/workspace/scan/images/{i}.png" for i in range(len(images))],
    }


async def _read(f: UploadFile, limit: int, name: str) -> bytes:
    """The file's bytes, or 413 past ``limit`` (read no further than one byte over)."""
    data = await f.read(limit + 1)
    if len(data) > limit:
        raise UploadRejected(f"{name}: over {limit} bytes", status=413)
    return data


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
    if len(cameras) > MAX_CAMERAS:
        raise HTTPException(413, f"{len(cameras)} cameras; the limit is {MAX_CAMERAS}")
    try:
        cams = [
            await _read(f, MAX_CAMERA_FILE_BYTES, f"cameras[{i}]") for i, f in enumerate(cameras)
        ]
        raw = [await _read(f, MAX_IMAGE_BYTES, f"images[{i}]") for i, f in enumerate(images)]
        deps = [await _read(f, MAX_IMAGE_BYTES, f"depths[{i}]") for i, f in enumerate(depths or [])]
        for i, data in enumerate(raw):
            check_image(data, name=f"images[{i}]")
        for i, data in enumerate(deps):
            check_image(data, name=f"depths[{i}]")
    except UploadRejected as exc:
        raise HTTPException(exc.status, str(exc)) from None
    try:
        inputs = [
            CameraInput.from_bytes(
                cams[i],
                raw[i],
                deps[i] if deps else None,
                name=images[i].filename or f"camera {i + 1}",
            )
            for i in range(len(cams))
        ]
        result = locate(inputs)
    except VisionError as exc:
        raise HTTPException(422, str(exc)) from None
    return _apply(request, runtime, result, raw)


@router.post("/scan/simulated")
def scan_sim(
    request: Request,
    runtime: RuntimeDep,
    study: StudyDep,
    _: ExperimenterDep,
    seed: Annotated[int, Query(ge=0, le=SEED_MAX)] = 0,
) -> dict[str, Any]:
    """Render the simulator's four cameras of the current scene and scan them."""
    _refuse_during_trial(study)
    try:
        result, views = scan_simulated(runtime.scene, seed=seed)
    except VisionError as exc:
        raise HTTPException(422, str(exc)) from None
    return _apply(request, runtime, result, [v.image_png() for v in views])


@router.get("/scan/images/{index}.png")
def scan_image(request: Request, index: int, _: ExperimenterDep) -> Response:
    """The last scan's annotated camera image: the real lab, so the experimenter's token."""
    images: list[bytes] = getattr(request.app.state, "scan_images", [])
    if not 0 <= index < len(images):
        raise HTTPException(404, "no such scan image: run a scan first")
    return Response(images[index], media_type="image/png")
