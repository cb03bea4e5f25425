"""The cameras of one server: each source read in its own thread, every frame handed to the sinks.

Why a thread per source and a thread per sink: a camera's ``read`` blocks until its next
picture (an RTSP socket, a USB driver), and a sink may take long (a VP8 encode, a file write).
Neither may delay the other, nor the other cameras. So a reader thread only reads and offers;
each sink has a one-frame slot per camera that the newest frame replaces (the one it replaced
is counted as lost) and its own thread that empties it. The control loop's thread never
touches any of it: it reads :meth:`CameraHub.last_capture` (one attribute) to know how old the
video is.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from app.video.frames import Frame, FrameSink, VideoSource

log = logging.getLogger("sgm.video")

IDLE_S = 0.005  # a source with no frame ready is asked again this much later
VIDEO_NICE = 10  # the cameras' CPU priority: after the control loop's and the browser's
RETRY_S = 5.0  # a source that failed after opening is opened again this much later


def below_the_loop(nice: int | None) -> None:
    """Run the calling thread (and the threads it starts) at CPU priority ``nice``, never
    higher than it runs now: when the CPUs are short a camera's frames come later, the
    control loop does not wait. Only for threads that spend their time in C calls without the
    GIL (a capture's read, a wait on the renderer's pipe): one preempted while it holds the
    GIL would hold up the loop instead. Raising nice needs no privilege; Linux keeps it per
    thread."""
    if nice is None or not hasattr(os, "setpriority"):
        return
    tid = threading.get_native_id()
    try:
        if os.getpriority(os.PRIO_PROCESS, tid) < nice:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
    except OSError:  # pragma: no cover - a platform without per-thread priorities
        pass


@dataclass(frozen=True, slots=True)
class CameraStatus:
    """What the console's card and ``GET /api/video`` say about one camera."""

    name: str
    state: str  # "opening", "live", "failed", "stopped"
    error: str | None  # the one line a failed open gave
    frames: int  # read since the start
    fps: float  # over the last second
    last_capture_s: float | None  # on time.monotonic
    size: tuple[int, int] | None  # (width, height) of the latest frame

    def to_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "state": self.state,
            "error": self.error,
            "frames": self.frames,
            "fps": round(self.fps, 1),
            "size": list(self.size) if self.size else None,
        }


class _Camera:
    """One source, its reader thread and what it last read."""

    def __init__(
        self, source: VideoSource, offer: Callable[[Frame], None], nice: int | None
    ) -> None:
        self.source = source
        self._nice = nice
        self.name = source.name
        self._offer = offer
        self.state = "opening"
        self.error: str | None = None
        self.frames = 0
        self.latest: Frame | None = None
        self._times: list[float] = []  # capture times in the last second (the reader's only)
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._run, name=f"sgm-camera-{self.name}", daemon=True
        )

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def join(self, timeout: float) -> None:
        if self._thread.is_alive():
            self._thread.join(timeout)

    def fps(self, now: float) -> float:
        times = list(self._times)
        return float(sum(1 for t in times if now - t <= 1.0))

    def _open(self) -> bool:
        try:
            self.source.open()
        except OSError as exc:
            first = self.error is None
            self.state, self.error = "failed", str(exc) or type(exc).__name__
            if first:  # one line, once: the console's card says the rest
                log.error("camera %s cannot be opened: %s", self.name, self.error)
            return False
        self.state, self.error = "live", None
        return True

    def _run(self) -> None:
        below_the_loop(self._nice)
        while not self._stop.is_set():
            if not self._open():
                self._stop.wait(RETRY_S)
                continue
            try:
                self._read_until_stopped()
            except OSError as exc:
                self.state, self.error = "failed", str(exc) or type(exc).__name__
                log.error("camera %s stopped delivering: %s", self.name, self.error)
            finally:
                self.source.close()
            if not self._stop.is_set():
                self._stop.wait(RETRY_S)
        self.state = "stopped"

    def _read_until_stopped(self) -> None:
        while not self._stop.is_set():
            frame = self.source.read()
            if frame is None:
                self._stop.wait(IDLE_S)
                continue
            self.frames += 1
            self.latest = frame
            self._times = [t for t in self._times if frame.capture_s - t <= 1.0] + [frame.capture_s]
            self._offer(frame)


class _Pump:
    """One sink's slot per camera (newest wins) and the thread that pushes from it."""

    def __init__(self, sink: FrameSink) -> None:
        self.sink = sink
        self.lost = 0  # frames replaced in the slot before the sink took them
        self.errors = 0
        self._slots: dict[str, Frame] = {}
        self._cond = threading.Condition()
        self._running = True
        self._thread = threading.Thread(target=self._run, name="sgm-frame-sink", daemon=True)
        self._thread.start()

    def offer(self, frame: Frame) -> None:
        with self._cond:
            if frame.camera in self._slots:
                self.lost += 1
            self._slots[frame.camera] = frame
            self._cond.notify()

    def stop(self) -> None:
        with self._cond:
            self._running = False
            self._cond.notify()

    def join(self, timeout: float) -> None:
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._running and not self._slots:
                    self._cond.wait()
                if not self._running:
                    return
                frames = list(self._slots.values())
                self._slots.clear()
            for frame in frames:
                try:
                    self.sink.push(frame)
                except Exception:
                    self.errors += 1
                    if self.errors == 1:
                        log.exception("frame sink %r failed; it stays registered", self.sink)


class CameraHub:
    """The server's cameras (``app.state.cameras``): sources in, sinks out, never blocking."""

    def __init__(
        self,
        sources: Iterable[VideoSource] = (),
        *,
        clock: Callable[[], float] = time.monotonic,
        nice: int | None = VIDEO_NICE,
    ) -> None:
        self.clock = clock
        self.nice = nice  # the readers' threads (None: as started); a sink's runs as started
        self._cameras: dict[str, _Camera] = {}
        self._pumps: tuple[_Pump, ...] = ()  # replaced whole: readers iterate without a lock
        self._lock = threading.Lock()
        self._started = False
        for source in sources:
            self.add_source(source)

    # -- sources ----------------------------------------------------------------------------
    def add_source(self, source: VideoSource) -> None:
        """A camera more; read at once when the hub runs. ValueError for a name in use."""
        with self._lock:
            if source.name in self._cameras:
                raise ValueError(f"camera {source.name!r} is named twice")
            cam = _Camera(source, self._offer, self.nice)
            self._cameras[source.name] = cam
            started = self._started
        if started:
            cam.start()

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._cameras)

    def start(self) -> None:
        with self._lock:
            if self._started:
                return
            self._started = True
            cams = list(self._cameras.values())
        for cam in cams:
            cam.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop reading (each source closed by its own thread) and stop the sinks' threads."""
        with self._lock:
            cams, pumps = list(self._cameras.values()), self._pumps
            self._pumps = ()
        for cam in cams:
            cam.stop()
        for pump in pumps:
            pump.stop()
        for cam in cams:
            cam.join(timeout)
        for pump in pumps:
            pump.join(timeout)

    # -- sinks ------------------------------------------------------------------------------
    def add_sink(self, sink: FrameSink) -> None:
        """Every frame from now on goes to ``sink.push`` (from a thread of its own)."""
        with self._lock:
            if any(p.sink is sink for p in self._pumps):
                return
            self._pumps = (*self._pumps, _Pump(sink))

    def remove_sink(self, sink: FrameSink) -> None:
        with self._lock:
            gone = [p for p in self._pumps if p.sink is sink]
            self._pumps = tuple(p for p in self._pumps if p.sink is not sink)
        for pump in gone:
            pump.stop()
            pump.join(1.0)

    def lost(self, sink: FrameSink) -> int:
        """Frames ``sink`` did not get because it was still busy with an earlier one."""
        return next((p.lost for p in self._pumps if p.sink is sink), 0)

    def _offer(self, frame: Frame) -> None:
        for pump in self._pumps:
            pump.offer(frame)

    # -- what the rest of the server reads --------------------------------------------------
    def latest(self, camera: str) -> Frame | None:
        cam = self._cameras.get(camera)
        return None if cam is None else cam.latest

    def last_capture(self, camera: str) -> float:
        """The capture time of ``camera``'s latest frame; -inf before the first (or unknown)."""
        cam = self._cameras.get(camera)
        frame = None if cam is None else cam.latest
        return -math.inf if frame is None else frame.capture_s

    def oldest_capture(self) -> float:
        """The latest capture time of the camera that is most behind (-inf: one has none yet;
        +inf: there are no cameras). What the stale hold compares with the clock."""
        if not self._cameras:
            return math.inf
        return min(self.last_capture(name) for name in self._cameras)

    def status(self) -> list[CameraStatus]:
        now = self.clock()
        out = []
        for cam in list(self._cameras.values()):
            frame = cam.latest
            out.append(
                CameraStatus(
                    name=cam.name,
                    state=cam.state,
                    error=cam.error,
                    frames=cam.frames,
                    fps=cam.fps(now),
                    last_capture_s=None if frame is None else frame.capture_s,
                    size=None if frame is None else (frame.image.shape[1], frame.image.shape[0]),
                )
            )
        return out
