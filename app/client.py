"""Reference client of the console's WebSocket protocol (docs/protocol.md), in asyncio.

Copy it to bridge a real device: :func:`bridge` streams a device's readings at a steady rate
and hands each state's forces (``force`` in the robot base frame, ``force_device`` in the
device frame) back to the device. :func:`run_simulated_operator` drives the simulated operator
of :mod:`app.operators.human` through the socket, so a whole trial can run over the network.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import ssl
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal
from urllib.parse import urlencode, urlsplit, urlunsplit

import websockets
from websockets.asyncio.client import ClientConnection

from app.core.messages import OperatorCommand, OperatorView
from app.core.vectors import Vec3

if TYPE_CHECKING:
    from app.operators.human import OperatorProfile

Role = Literal["operator", "observer"]


def ws_url(base: str, role: Role, token: str, **query: str) -> str:
    """``http://host:port`` (or ``ws://...``) to the role's WebSocket URL with the token."""
    parts = urlsplit(base)
    scheme = {"http": "ws", "https": "wss"}.get(parts.scheme, parts.scheme)
    q = urlencode({"token": token, **query})
    return urlunsplit((scheme, parts.netloc, f"/ws/{role}", q, ""))


@dataclass
class ClockSync:
    """The offset between this machine's clock and the server's, NTP-style, from ping/pong.

    A sample is a ping's send time, the server's time in its pong and the pong's arrival (both
    ends in seconds of their own monotonic clocks): offset = server_t - (sent + received) / 2,
    exact when the way there and back take as long, and off by at most half the round trip in
    any case. The sample with the shortest round trip among the last ``window`` wins: queueing
    only ever lengthens a trip, so the shortest is the least lopsided. With the offset, a state
    frame's ``server_t`` gives the downlink delay and the tick that acknowledges a command the
    uplink delay, apart, where the round trip alone cannot.
    """

    window: int = 16
    samples: deque[tuple[float, float]] = field(default_factory=deque)  # (rtt, offset), s

    def add(self, *, sent: float, server_t: float, received: float) -> None:
        rtt = received - sent
        if rtt < 0:  # not a pong of this clock's pings
            return
        self.samples.append((rtt, server_t - (sent + received) / 2.0))
        while len(self.samples) > self.window:
            self.samples.popleft()

    @property
    def offset_s(self) -> float | None:
        """Server clock minus this clock (s), or None before the first pong."""
        return min(self.samples)[1] if self.samples else None

    @property
    def error_bound_s(self) -> float | None:
        """How far the offset can be from the truth at most: half the best round trip."""
        return min(self.samples)[0] / 2.0 if self.samples else None

    def downlink_s(self, *, server_t: float, received: float) -> float | None:
        """A frame stamped ``server_t`` on the server, received at ``received`` here."""
        off = self.offset_s
        return None if off is None else received - (server_t - off)

    def uplink_s(self, *, sent: float, server_t: float) -> float | None:
        """A message sent at ``sent`` here, taken in by the server at ``server_t``."""
        off = self.offset_s
        return None if off is None else (server_t - off) - sent


class ConsoleClient:
    """One connection: ``async with ConsoleClient(url, token) as c: await c.command(...)``."""

    def __init__(
        self,
        base_url: str,
        token: str,
        *,
        role: Role = "operator",
        takeover: bool = False,
        hz: float | None = None,
        ssl_context: ssl.SSLContext | None = None,
    ) -> None:
        """``ssl_context``: for ``https``/``wss`` with a certificate the system does not trust
        (``ssl.create_default_context(cafile="cert.pem")``)."""
        query: dict[str, str] = {}
        if takeover:
            query["takeover"] = "1"
        if hz is not None:
            query["hz"] = str(hz)
        self.url = ws_url(base_url, role, token, **query)
        self.ws: ClientConnection | None = None
        self.welcome: dict[str, Any] = {}
        self.seq = 0
        self.ssl_context = ssl_context
        self.clock = ClockSync()
        self._sent: dict[int, float] = {}  # seq -> send time, until a state acknowledges it
        self._acked = -1
        self.uplink_s: float | None = None  # the newest figures (s), once the clock is synced
        self.downlink_s: float | None = None

    async def __aenter__(self) -> ConsoleClient:
        await self.connect()
        return self

    async def __aexit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    async def connect(self) -> dict[str, Any]:
        """Open the socket and return the ``welcome`` (or raise with the server's error)."""
        kw: dict[str, Any] = {"ssl": self.ssl_context} if self.ssl_context is not None else {}
        self.ws = await websockets.connect(self.url, max_size=1 << 20, **kw)
        first = json.loads(await self.ws.recv())
        if first.get("type") != "welcome":
            await self.close()
            raise ConnectionError(f"{first.get('code')}: {first.get('message')}")
        self.welcome = first
        return first

    async def close(self) -> None:
        if self.ws is not None:
            await self.ws.close()

    async def send(self, frame: dict[str, Any] | str) -> None:
        assert self.ws is not None, "connect first"
        await self.ws.send(frame if isinstance(frame, str) else json.dumps(frame))

    async def command(
        self,
        vector: Vec3,
        *,
        device: str = "haptic",
        mode: str = "rate",
        gripper: bool | None = None,
        grasped: bool | None = None,
        link: dict[str, float] | None = None,
    ) -> int:
        """Send one command; its ``seq`` (the state's ``seq_ack`` reaches it once applied).
        ``link``: a bridge's ``device_hz`` and ``state_age_ms``, shown and recorded."""
        self.seq += 1
        now = time.monotonic()
        self._sent[self.seq] = now
        if len(self._sent) > 500:  # never acknowledged (lost, or sent while held)
            del self._sent[next(iter(self._sent))]
        frame: dict[str, Any] = {
            "type": "command",
            "seq": self.seq,
            "t": now,
            "device": device,
            "mode": mode,
            "vector": list(vector),
        }
        if gripper is not None or grasped is not None:
            frame["buttons"] = {"gripper": bool(gripper), "grasped": bool(grasped)}
        if link is not None:
            frame["link"] = link
        await self.send(frame)
        return self.seq

    async def set_paradigm(
        self,
        paradigm: str | None = None,
        *,
        alpha: Vec3 | None = None,
        guidance: str | None = None,
    ) -> None:
        frame: dict[str, Any] = {"type": "set_paradigm"}
        if paradigm is not None:
            frame["paradigm"] = paradigm
        if alpha is not None:
            frame["alpha"] = list(alpha)
        if guidance is not None:
            frame["guidance"] = guidance
        await self.send(frame)

    async def ping(self) -> None:
        await self.send({"type": "ping", "t": time.monotonic()})

    async def sync_clock(self, *, pings: int = 8, timeout: float = 5.0) -> float:
        """Ping ``pings`` times (one at a time) and return the clock offset (server - here)."""
        for _ in range(pings):
            await self.ping()
            await self.recv_type("pong", timeout=timeout)
        off = self.clock.offset_s
        assert off is not None
        return off

    async def recv(self, timeout: float | None = 5.0) -> dict[str, Any]:
        """The next frame; pongs feed :attr:`clock`, state frames the one-way delays."""
        assert self.ws is not None, "connect first"
        raw = await asyncio.wait_for(self.ws.recv(), timeout)
        received = time.monotonic()
        msg: dict[str, Any] = json.loads(raw)
        kind = msg.get("type")
        if kind == "pong" and isinstance(msg.get("t"), float | int):
            self.clock.add(sent=msg["t"], server_t=msg["server_t"], received=received)
        elif kind == "state":
            self._one_way(msg, received)
        return msg

    def _one_way(self, state: dict[str, Any], received: float) -> None:
        server_t = float(state["server_t"])
        down = self.clock.downlink_s(server_t=server_t, received=received)
        if down is not None:
            self.downlink_s = down
        ack = state.get("seq_ack")
        # beyond our own seq it is another connection's (a frame from before ours, delayed)
        if isinstance(ack, int) and self._acked < ack <= self.seq:
            self._acked = ack
            sent = self._sent.pop(ack, None)
            for seq in [q for q in self._sent if q < ack]:
                del self._sent[seq]
            if sent is not None:
                up = self.clock.uplink_s(sent=sent, server_t=server_t)
                if up is not None:
                    self.uplink_s = up

    async def recv_type(self, kind: str, *, timeout: float = 5.0) -> dict[str, Any]:
        """The next frame of one type (others are skipped)."""
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout
        while True:
            msg = await self.recv(timeout=max(0.0, end - loop.time()))
            if msg.get("type") == kind:
                return msg

    async def wait_state(
        self, pred: Callable[[dict[str, Any]], bool], *, timeout: float = 5.0
    ) -> dict[str, Any]:
        """The first state frame that satisfies ``pred``."""
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout
        while True:
            msg = await self.recv_type("state", timeout=max(0.0, end - loop.time()))
            if pred(msg):
                return msg


@dataclass(frozen=True, slots=True)
class DeviceReading:
    """What a device bridge reads each period."""

    vector: Vec3
    gripper: bool = False
    grasped: bool = False


async def bridge(
    base_url: str,
    token: str,
    *,
    read: Callable[[], DeviceReading],
    render: Callable[[Vec3, Vec3], Awaitable[None] | None],
    device: str = "haptic",
    mode: str = "position",
    rate_hz: float = 100.0,
    stop: asyncio.Event | None = None,
) -> None:
    """Stream ``read()`` at ``rate_hz`` (absolute deadlines) and ``render(force, force_device)``
    for every state frame, until ``stop`` is set or the connection closes."""
    stop = stop or asyncio.Event()
    async with ConsoleClient(base_url, token) as c:

        async def receive() -> None:
            while not stop.is_set():
                msg = await c.recv(timeout=None)
                if msg.get("type") == "state":
                    r = render(tuple(msg["force"]), tuple(msg["force_device"]))
                    if r is not None:
                        await r

        rx = asyncio.create_task(receive())
        loop = asyncio.get_running_loop()
        period, t0, k = 1.0 / rate_hz, loop.time(), 0
        try:
            while not stop.is_set() and not rx.done():
                reading = read()
                await c.command(
                    reading.vector,
                    device=device,
                    mode=mode,
                    gripper=reading.gripper,
                    grasped=reading.grasped,
                )
                k += 1
                await asyncio.sleep(max(0.0, t0 + k * period - loop.time()))
        finally:
            rx.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await rx


def view_from_state(state: dict[str, Any], *, tip: Vec3 | None = None) -> OperatorView:
    """What a simulated operator perceives, from one ``state`` frame; ``tip``: the tip as seen,
    if not the frame's own (the simulator's truth, else the tracker's: see :class:`Sight`)."""
    if tip is None:
        tip = state["tip_true"] if state["tip_true"][0] is not None else state["tip"]
    holding = state["holding"]
    return OperatorView(
        t=state["t"],
        tip=(float(tip[0]), float(tip[1]), float(tip[2])),
        items=tuple(tuple(p) for p in state["items"]),
        holding=None if holding is None else holding - 1,
        controls=tuple(a < 1.0 for a in state["alpha_target"]),
        force_device=tuple(state["force_device"]),
    )


MOTION_INTEGRATION_S = 0.1  # s: the eye's temporal summation, over which it judges motion


class Sight:
    """A simulated person's view of a live console, frame after frame.

    A person looks at the robot. The simulator sends its true tip, seen as it is. On hardware the
    console knows the tip only from the motion tracker, whose noise (a fresh draw of a fraction
    of a millimetre each sample) nobody watching the robot sees: differenced from one frame to
    the next it is a tip moving at several cm/s, and a simulated person who acts once the tip
    looks still waited half a minute on a tip at rest. There the tip seen is the tracker's,
    averaged over the eye's integration time, which takes the jitter's apparent speed down
    ``MOTION_INTEGRATION_S / dt`` times and lets a real movement through a tenth of a second late.
    """

    def __init__(self, integration_s: float = MOTION_INTEGRATION_S) -> None:
        self.integration_s = integration_s
        self._seen: Vec3 | None = None
        self._t = 0.0

    def __call__(self, state: dict[str, Any]) -> OperatorView:
        if state["tip_true"][0] is not None:
            self._seen = None
            return view_from_state(state)
        tip, t = state["tip"], float(state["t"])
        seen = self._seen
        if None in tip:  # not measured in this frame: the last look stands
            if seen is None:
                raise ValueError("a state frame with neither the true nor the tracked tip")
            return view_from_state(state, tip=seen)
        if seen is None or t < self._t:  # the first frame, or a new trial's clock
            seen = (float(tip[0]), float(tip[1]), float(tip[2]))
        else:
            a = 1.0 - math.exp(-(t - self._t) / self.integration_s)
            seen = (
                seen[0] + a * (tip[0] - seen[0]),
                seen[1] + a * (tip[1] - seen[1]),
                seen[2] + a * (tip[2] - seen[2]),
            )
        self._seen, self._t = seen, t
        return view_from_state(state, tip=seen)


async def run_simulated_operator(
    base_url: str,
    token: str,
    *,
    operator: str | OperatorProfile = "expert",
    seed: int = 0,
    until_done: bool = True,
    max_time_s: float = 300.0,
    takeover: bool = False,
) -> dict[str, Any]:
    """Drive :class:`~app.operators.human.SimulatedOperator` through the socket; the last state.

    ``operator`` is a built-in profile's name or a profile (a file's, see
    :func:`app.operators.profiles.load_profile`). It answers every state frame with one command,
    so it runs at the control rate. Stops when the state says ``done`` (with ``until_done``) or
    after ``max_time_s`` of trial time.
    """
    from app.core.scene import Scene
    from app.episode.trial import OPERATOR_SEED_OFFSET
    from app.operators.human import PROFILES, SimulatedOperator

    profile = PROFILES[operator] if isinstance(operator, str) else operator
    async with ConsoleClient(base_url, token, takeover=takeover) as c:
        scene = Scene.model_validate(c.welcome["scene"])
        human = SimulatedOperator(profile, scene=scene)
        human.reset(seed=seed + OPERATOR_SEED_OFFSET)  # as run_trial seeds it
        sight = Sight()
        dt = 1.0 / float(c.welcome["rate_hz"])
        last_t: float | None = None
        state: dict[str, Any] = {}
        t_start: float | None = None
        while True:
            state = await c.recv_type("state", timeout=10.0)
            if t_start is None:
                t_start = state["t"]
            step = dt if last_t is None else max(dt, state["t"] - last_t)
            last_t = state["t"]
            cmd: OperatorCommand = human.act(sight(state), step)
            await c.command(
                cmd.vector,
                device=cmd.device,
                mode=cmd.mode,
                gripper=cmd.gripper,
                grasped=cmd.grasped,
            )
            if (until_done and state["done"]) or state["t"] - t_start >= max_time_s:
                return state
