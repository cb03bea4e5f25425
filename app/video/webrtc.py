"""The cameras to the browsers over WebRTC (aiortc), on an event loop of their own.

The console posts an SDP offer to ``POST /api/video/offer`` (its own token, over the same
HTTP and TLS as every request); :meth:`VideoPeers.answer` makes a peer connection that sends
one camera and returns the answer. Every peer lives on the thread ``sgm-video`` and its loop:
RTP, DTLS and ICE never run on the server's loop (the operator's socket) nor on the
requests' loop. aiortc encodes each frame in a worker thread (libvpx or libx264, without the
GIL).

Caps (``Settings.video_*``): a frame wider or taller than the cap is scaled down; frames come
at most ``fps`` a second; the encoder's bit rate stays under ``kbps`` whatever the receiver's
estimate. When the link or the encoder falls behind, the track hands the newest frame, never
a queue: the frame rate drops, the latency does not grow.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import threading
import time
from collections.abc import Awaitable
from fractions import Fraction
from typing import Any, TypeVar

import cv2
import numpy as np
from aiortc import MediaStreamTrack, RTCPeerConnection, RTCSessionDescription
from aiortc.codecs import h264, vpx
from av import VideoFrame
from numpy.typing import NDArray

from app.video import stamp
from app.video.frames import Frame
from app.video.hub import CameraHub
from app.video.sources import Caps

log = logging.getLogger("sgm.video")

CLOCK_HZ = 90_000  # RTP's video clock
MAX_PEERS = 8  # viewers at once: each has its own encoder, which costs a core's fraction
T = TypeVar("T")


def fit(image: NDArray[np.uint8], caps: Caps) -> NDArray[np.uint8]:
    """``image`` scaled down (never up) to fit the caps, with even sides (for 4:2:0)."""
    h, w = image.shape[:2]
    scale = min(1.0, caps.width / w, caps.height / h)
    nw, nh = max(2, int(w * scale) // 2 * 2), max(2, int(h * scale) // 2 * 2)
    if (nw, nh) == (w, h):
        return image.copy()
    return np.asarray(cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA), dtype=np.uint8)


def cap_bitrate(kbps: int) -> None:
    """Keep aiortc's encoders under ``kbps`` (their limits are module constants, which the
    receiver's estimate (REMB) is clamped to; aiortc has no per-sender setting)."""
    bps = kbps * 1000
    for codec in (vpx, h264):
        codec.MAX_BITRATE = bps  # type: ignore[attr-defined]
        for name in ("DEFAULT_BITRATE", "MIN_BITRATE"):
            setattr(codec, name, min(int(getattr(codec, name)), bps))


class CameraTrack(MediaStreamTrack):
    """One camera's frames as a WebRTC video track: the newest one, stamped, at the rate cap.

    A sink of the hub (its ``push`` runs in a thread of the hub's), read by aiortc's sender on
    the video loop.
    """

    kind = "video"

    def __init__(self, camera: str, caps: Caps, loop: asyncio.AbstractEventLoop) -> None:
        super().__init__()
        self.camera = camera
        self.caps = caps
        self._video_loop = loop
        self._latest: Frame | None = None
        self._ready = asyncio.Event()
        self._sent: int | None = None  # the index of the frame sent last
        self._next = 0.0  # no frame before this (time.monotonic)
        self._t0: float | None = None
        self.sent = 0

    def push(self, frame: Frame) -> None:
        if frame.camera != self.camera:
            return
        self._latest = frame
        self._video_loop.call_soon_threadsafe(self._ready.set)

    async def recv(self) -> VideoFrame:
        wait = self._next - time.monotonic()
        if wait > 0:
            await asyncio.sleep(wait)
        while True:
            frame = self._latest
            if frame is not None and frame.index != self._sent:
                break
            self._ready.clear()
            await self._ready.wait()
        now = time.monotonic()
        self._next = max(self._next + 1.0 / self.caps.fps, now) if self._sent is not None else now
        self._sent = frame.index
        image = fit(frame.image, self.caps)
        stamp.draw(image, frame.capture_s)
        out = VideoFrame.from_ndarray(image, format="rgb24")
        if self._t0 is None:
            self._t0 = frame.capture_s
        out.pts = round((frame.capture_s - self._t0) * CLOCK_HZ)
        out.time_base = Fraction(1, CLOCK_HZ)
        self.sent += 1
        return out


class VideoPeers:
    """The server's WebRTC peers (``app.state.video``): one loop, one track per viewer."""

    def __init__(self, hub: CameraHub, caps: Caps, *, max_peers: int = MAX_PEERS) -> None:
        self.hub = hub
        self.caps = caps
        self.max_peers = max_peers
        cap_bitrate(caps.kbps)
        self._peers: dict[RTCPeerConnection, CameraTrack] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    @property
    def count(self) -> int:
        return len(self._peers)

    def start(self) -> None:
        with self._lock:
            if self._loop is not None:
                return
            self._loop = asyncio.new_event_loop()
            self._thread = threading.Thread(target=self._serve, name="sgm-video", daemon=True)
            self._thread.start()

    def _serve(self) -> None:
        # at the server's priority: this thread and the encoders' run Python between their C
        # calls, and a thread preempted while it holds the GIL would hold up the control loop
        assert self._loop is not None
        self._loop.run_forever()

    def _run(self, coro: Awaitable[T]) -> concurrent.futures.Future[T]:
        if self._loop is None:
            raise RuntimeError("video peers are not started")

        async def wrapped() -> T:
            return await coro

        return asyncio.run_coroutine_threadsafe(wrapped(), self._loop)

    async def answer(self, *, camera: str, sdp: str) -> dict[str, str]:
        """The SDP answer to a browser's offer, sending ``camera``. LookupError for an unknown
        camera, OverflowError past ``max_peers``, ValueError for an offer aiortc refuses."""
        if camera not in self.hub.names:
            raise LookupError(camera)
        if self.count >= self.max_peers:
            raise OverflowError(self.max_peers)
        return await asyncio.wrap_future(self._run(self._answer(camera, sdp)))

    async def _answer(self, camera: str, sdp: str) -> dict[str, str]:
        loop = asyncio.get_running_loop()
        pc = RTCPeerConnection()
        track = CameraTrack(camera, self.caps, loop)
        self._peers[pc] = track

        @pc.on("connectionstatechange")
        async def _changed() -> None:
            if pc.connectionState in ("failed", "closed"):
                await self._close(pc)

        try:
            await pc.setRemoteDescription(RTCSessionDescription(sdp=sdp, type="offer"))
            pc.addTrack(track)
            await pc.setLocalDescription(await pc.createAnswer())
        except Exception as exc:
            await self._close(pc)
            raise ValueError(f"the offer was refused: {exc}") from exc
        await loop.run_in_executor(None, self.hub.add_sink, track)
        latest = self.hub.latest(camera)  # a new viewer sees the last picture at once
        if latest is not None:
            track.push(latest)
        desc = pc.localDescription
        return {"sdp": desc.sdp, "type": desc.type}

    async def _close(self, pc: RTCPeerConnection) -> None:
        track = self._peers.pop(pc, None)
        if track is not None:
            await asyncio.get_running_loop().run_in_executor(None, self.hub.remove_sink, track)
            track.stop()
        await pc.close()

    def stats(self) -> list[dict[str, Any]]:
        return [{"camera": t.camera, "sent": t.sent} for t in list(self._peers.values())]

    def stop(self, timeout: float = 5.0) -> None:
        """Close every peer, then the loop."""
        loop = self._loop
        if loop is None:
            return

        async def close_all() -> None:
            for pc in list(self._peers):
                await self._close(pc)

        try:
            self._run(close_all()).result(timeout)
        except (concurrent.futures.TimeoutError, RuntimeError):
            log.warning("video peers did not close in %.0f s", timeout)
        loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None:
            self._thread.join(timeout)
        self._loop = None
