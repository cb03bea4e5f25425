"""Camera video: the cameras' state, the WebRTC offer/answer, the console's own figures.

Signalling is plain HTTP behind the tokens (either role: the operator and the observers all
watch); the media then flows over WebRTC from ``app.video.webrtc``'s own loop.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, HTTPException, Request, status
from pydantic import BaseModel, ConfigDict, Field

from app.api.deps import OperatorDep, RuntimeDep, SettingsDep
from app.api.responses import errors
from app.live.video import Seen
from app.video.hub import CameraHub
from app.video.webrtc import VideoPeers

router = APIRouter(prefix="/api/video", tags=["video"])

SDP_MAX = 32_000  # a browser's offer is 3-6 kB


def get_cameras(request: Request) -> CameraHub:
    hub: CameraHub = request.app.state.cameras
    return hub


def get_peers(request: Request) -> VideoPeers:
    peers: VideoPeers = request.app.state.video
    return peers


CamerasDep = Annotated[CameraHub, Depends(get_cameras)]
PeersDep = Annotated[VideoPeers, Depends(get_peers)]


class Offer(BaseModel):
    """A browser's SDP offer (gathered whole: no trickle) for one camera."""

    model_config = ConfigDict(extra="forbid")

    camera: str = Field(max_length=64)
    type: Literal["offer"] = "offer"
    sdp: str = Field(min_length=10, max_length=SDP_MAX)


class SeenReport(BaseModel):
    """What the console measured over its last second (recorded in ``video_link``)."""

    model_config = ConfigDict(extra="forbid")

    glass_p50_ms: float | None = Field(default=None, ge=-10_000, le=600_000, allow_inf_nan=False)
    glass_max_ms: float | None = Field(default=None, ge=-10_000, le=600_000, allow_inf_nan=False)
    shown_fps: float = Field(ge=0, le=1000, allow_inf_nan=False)


@router.get("")
def video_status(
    hub: CamerasDep, peers: PeersDep, settings: SettingsDep, runtime: RuntimeDep, _: OperatorDep
) -> dict[str, object]:
    """The cameras (live, opening or failed, with the reason), the caps, the stale setting."""
    return {
        "cameras": [s.to_dict() for s in hub.status()],
        "caps": {
            "width": peers.caps.width,
            "height": peers.caps.height,
            "fps": peers.caps.fps,
            "kbps": peers.caps.kbps,
        },
        "stale_ms": settings.video_stale_ms,
        "hold": runtime.video.hold,
        "viewers": peers.count,
    }


@router.post("/offer", responses=errors(404, 422, 503))
async def offer(body: Offer, peers: PeersDep, _: OperatorDep) -> dict[str, str]:
    """The answer that starts ``camera``'s stream to this browser."""
    try:
        return await peers.answer(camera=body.camera, sdp=body.sdp)
    except LookupError:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no camera {body.camera!r}") from None
    except OverflowError:
        raise HTTPException(
            status.HTTP_503_SERVICE_UNAVAILABLE,
            f"{peers.max_peers} viewers already watch; close one first",
        ) from None
    except ValueError as exc:
        raise HTTPException(422, str(exc)) from None


@router.post("/seen", status_code=status.HTTP_204_NO_CONTENT)
def seen(body: SeenReport, runtime: RuntimeDep, _: OperatorDep) -> None:
    """The operator's console's glass-to-glass figures (the console that drives sends them),
    recorded with the next ``video_link`` event."""
    report = Seen(body.glass_p50_ms, body.glass_max_ms, body.shown_fps)
    runtime.video.seen(report, runtime.clock())
