"""Fan-out of the state stream: serialise once per tick, bounded per-client queues.

The control loop only calls :meth:`Hub.notify`; the hub's own task serialises the latest
snapshot once and appends the same text to every subscriber's queue. Each queue is bounded and
drops its oldest state frame when a client reads too slowly, so one slow observer never delays
the loop or the others. Control frames (pong, error, reset) have their own small queue and go
first.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Callable


class Subscriber:
    """One client's outgoing frames."""

    def __init__(self, *, maxlen: int, every: int = 1) -> None:
        self.every = max(1, every)
        self.states: deque[str] = deque(maxlen=maxlen)
        self.control: deque[str] = deque(maxlen=64)
        self.event = asyncio.Event()
        self.dropped = 0
        self.close_code: int | None = None  # set: close after sending what is queued
        self.close_reason = ""

    def push_state(self, text: str) -> None:
        if len(self.states) == self.states.maxlen:
            self.dropped += 1
        self.states.append(text)
        self.event.set()

    def push_control(self, text: str) -> None:
        self.control.append(text)
        self.event.set()

    def close(self, code: int, reason: str) -> None:
        self.close_code, self.close_reason = code, reason
        self.event.set()

    async def next(self) -> list[str]:
        """Wait for frames; all of them, control frames first."""
        await self.event.wait()
        self.event.clear()
        out = [*self.control, *self.states]
        self.control.clear()
        self.states.clear()
        return out


class Hub:
    """Serialises the snapshot once per notified tick and queues it for every subscriber."""

    def __init__(self, source: Callable[[], tuple[int, str]]) -> None:
        self._source = source
        self._event = asyncio.Event()
        self.subscribers: set[Subscriber] = set()

    def notify(self) -> None:
        """Called by the loop after each tick: O(1)."""
        self._event.set()

    def subscribe(self, *, maxlen: int, every: int = 1) -> Subscriber:
        sub = Subscriber(maxlen=maxlen, every=every)
        self.subscribers.add(sub)
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        self.subscribers.discard(sub)

    def broadcast_control(self, text: str) -> None:
        for sub in tuple(self.subscribers):
            sub.push_control(text)

    async def run(self) -> None:
        while True:
            await self._event.wait()
            self._event.clear()
            if not self.subscribers:
                continue
            tick, text = self._source()
            for sub in tuple(self.subscribers):
                if tick % sub.every == 0:
                    sub.push_state(text)
