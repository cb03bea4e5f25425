"""The driving operator that the benches of load (bench_heavy, bench_hostile) run beside it.

One operator drives a real server over its WebSocket at 100 Hz from the bench's process (nice
-10, set by the bench: it stands in for a console on another machine) and notes every state
frame: when it arrived here, the server's missed deadlines, its stamp and its watchdog. A
window of those frames gives the figures each bench prints.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import time
from dataclasses import dataclass

from app.client import ConsoleClient

RATE_HZ = 100.0


@dataclass(frozen=True, slots=True)
class Frame:
    """One state frame as the operator got it."""

    arrival: float  # here, time.monotonic (CLOCK_MONOTONIC, as the server's stamps)
    missed: int  # the server's missed deadlines so far (loop.missed)
    server_t: float  # the server's stamp
    watchdog: bool  # whether the server's watchdog held the robot


@dataclass(frozen=True, slots=True)
class Window:
    """The frames of one phase."""

    gap_ms: float  # the largest gap between two frames' arrivals here
    stamp_gap_ms: float  # the largest gap between two frames' server stamps
    missed: int  # the server's missed deadlines within it
    trips: int  # the watchdog's trips within it (it turned on while the operator drove)
    frames: int


async def drive(
    url: str, token: str, stop: asyncio.Event, frames: list[Frame], *, rate_hz: float = RATE_HZ
) -> None:
    """The operator: a command every period until ``stop``; every state frame into ``frames``."""
    async with ConsoleClient(url, token) as op:

        async def receive() -> None:
            while not stop.is_set():
                msg = await op.recv(timeout=30)
                if msg.get("type") == "state":
                    frames.append(
                        Frame(
                            arrival=time.monotonic(),
                            missed=int(msg["loop"]["missed"]),
                            server_t=float(msg["server_t"]),
                            watchdog=bool(msg["watchdog"]),
                        )
                    )

        task = asyncio.create_task(receive())
        t0, k = time.monotonic(), 0
        while not stop.is_set():
            k += 1
            await asyncio.sleep(max(0.0, t0 + k / rate_hz - time.monotonic()))
            await op.command((0.01 if (k // 200) % 2 else -0.01, 0.0, 0.0), device="haptic")
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


def inside(frames: list[Frame], a: float, b: float) -> list[Frame]:
    return [f for f in frames if a <= f.arrival <= b]


def window(frames: list[Frame], a: float, b: float) -> Window:
    """The figures of the frames that arrived within [a, b]."""
    got = inside(frames, a, b)
    pairs = list(itertools.pairwise(got))
    trips = sum(1 for x, y in pairs if y.watchdog and not x.watchdog)
    return Window(
        gap_ms=max(((y.arrival - x.arrival) * 1e3 for x, y in pairs), default=math.nan),
        stamp_gap_ms=max(((y.server_t - x.server_t) * 1e3 for x, y in pairs), default=math.nan),
        missed=got[-1].missed - got[0].missed if got else 0,
        trips=trips + (1 if got and got[0].watchdog else 0),
        frames=len(got),
    )
