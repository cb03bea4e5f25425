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
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Literal
from urllib.parse import urlencode, urlsplit, urlunsplit

import websockets
from websockets.asyncio.client import ClientConnection

from app.core.messages import OperatorCommand, OperatorView
from app.core.vectors import Vec3

Role = Literal["operator", "observer"]


def ws_url(base: str, role: Role, token: str, **query: str) -> str:
    """``http://host:port`` (or ``ws://...``) to the role's WebSocket URL with the token."""
    parts = urlsplit(base)
    scheme = {"http": "ws", "https": "wss"}.get(parts.scheme, parts.scheme)
    q = urlencode({"token": token, **query})
    return urlunsplit((scheme, parts.netloc, f"/ws/{role}", q, ""))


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
    ) -> None:
        query: dict[str, str] = {}
        if takeover:
            query["takeover"] = "1"
        if hz is not None:
            query["hz"] = str(hz)
        self.url = ws_url(base_url, role, token, **query)
        self.ws: ClientConnection | None = None
        self.welcome: dict[str, Any] = {}
        self.seq = 0

    async def __aenter__(self) -> ConsoleClient:
        await self.connect()
        return self

    async def __aexit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    async def connect(self) -> dict[str, Any]:
        """Open the socket and return the ``welcome`` (or raise with the server's error)."""
        self.ws = await websockets.connect(self.url, max_size=1 << 20)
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
        frame: dict[str, Any] = {
            "type": "command",
            "seq": self.seq,
            "t": time.monotonic(),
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

    async def recv(self, timeout: float | None = 5.0) -> dict[str, Any]:
        assert self.ws is not None, "connect first"
        raw = await asyncio.wait_for(self.ws.recv(), timeout)
        msg: dict[str, Any] = json.loads(raw)
        return msg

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


def view_from_state(state: dict[str, Any]) -> OperatorView:
    """What a simulated operator perceives, from one ``state`` frame."""
    tip = state["tip_true"] if state["tip_true"][0] is not None else state["tip"]
    holding = state["holding"]
    return OperatorView(
        t=state["t"],
        tip=tuple(tip),
        items=tuple(tuple(p) for p in state["items"]),
        holding=None if holding is None else holding - 1,
        controls=tuple(a < 1.0 for a in state["alpha_target"]),
        force_device=tuple(state["force_device"]),
    )


async def run_simulated_operator(
    base_url: str,
    token: str,
    *,
    operator: str = "expert",
    seed: int = 0,
    until_done: bool = True,
    max_time_s: float = 300.0,
    takeover: bool = False,
) -> dict[str, Any]:
    """Drive :class:`~app.operators.human.SimulatedOperator` through the socket; the last state.

    It answers every state frame with one command, so it runs at the control rate. Stops when
    the state says ``done`` (with ``until_done``) or after ``max_time_s`` of trial time.
    """
    from app.core.scene import Scene
    from app.operators.human import PROFILES, SimulatedOperator
    from app.study.trial import OPERATOR_SEED_OFFSET

    async with ConsoleClient(base_url, token, takeover=takeover) as c:
        scene = Scene.model_validate(c.welcome["scene"])
        human = SimulatedOperator(PROFILES[operator], scene=scene)
        human.reset(seed=seed + OPERATOR_SEED_OFFSET)  # as run_trial seeds it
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
            cmd: OperatorCommand = human.act(view_from_state(state), step)
            await c.command(
                cmd.vector,
                device=cmd.device,
                mode=cmd.mode,
                gripper=cmd.gripper,
                grasped=cmd.grasped,
            )
            if (until_done and state["done"]) or state["t"] - t_start >= max_time_s:
                return state
