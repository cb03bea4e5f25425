"""Fan-out of the state stream: serialise once per tick, bounded per-client queues.

The control loop only calls :meth:`Hub.notify` (from its own thread); on the server's event
loop the hub then serialises the latest snapshot once and appends the same text to every
subscriber's queue. :meth:`Hub.publish` queues it for the operator at once and leaves the
observers for later (the runtime lets them follow by a couple of milliseconds, so that the
operator's frame, and the operator's client reading it, have the CPUs to themselves). Each
queue is bounded and drops its oldest state frame when a client reads too slowly, so one slow
observer never delays the loop or the others. Control frames (pong, error, reset) have their
own small queue and go first.
"""

from __future__ import annotations

import asyncio
import threading
from collections import deque
from collections.abc import Callable


def _nothing() -> None:
    pass


class Subscriber:
    """One client's outgoing frames."""

    def __init__(self, *, maxlen: int, every: int = 1, first: bool = False) -> None:
        self.every = max(1, every)
        self.first = first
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
    """Serialises the snapshot once per tick and queues it for every subscriber."""

    def __init__(self, source: Callable[[], tuple[int, str]]) -> None:
        self._source = source
        self.subscribers: set[Subscriber] = set()
        self._first: tuple[Subscriber, ...] = ()  # the operator: queued as the tick comes
        self._rest: tuple[Subscriber, ...] = ()  # observers: when the publisher says
        self._sent_tick: int | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: int | None = None

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """The event loop the subscribers live on; calls from other threads are handed to it."""
        self._loop, self._thread = loop, threading.get_ident()

    def _on_loop(self, fn: Callable[..., None], *args: object) -> None:
        loop = self._loop
        if loop is None or threading.get_ident() == self._thread:
            fn(*args)
        elif not loop.is_closed():
            loop.call_soon_threadsafe(fn, *args)

    def notify(self) -> None:
        """After each tick, from any thread: every subscriber due gets the tick's frame."""
        self._on_loop(lambda: self.publish()())

    def publish(self) -> Callable[[], None]:
        """On the hub's loop, after a tick: the ``first`` subscribers get its frame now; the
        call returned gives it to the others (those subscribed then) when it is made."""
        if not self.subscribers:
            return _nothing
        tick, text = self._source()
        if tick == self._sent_tick:  # notifications that queued up while the loop was busy
            return _nothing
        self._sent_tick = tick
        for sub in self._first:
            if tick % sub.every == 0:
                sub.push_state(text)

        def rest() -> None:
            for sub in self._rest:
                if tick % sub.every == 0:
                    sub.push_state(text)

        return rest

    def subscribe(self, *, maxlen: int, every: int = 1, first: bool = False) -> Subscriber:
        """``first``: queued (and so sent) as soon as the tick comes, the others when the
        publisher lets them; the operator's frame carries the acknowledgement whose latency
        counts, the observers' can wait."""
        sub = Subscriber(maxlen=maxlen, every=every, first=first)
        self.subscribers.add(sub)
        self._reorder()
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        self.subscribers.discard(sub)
        self._reorder()

    def _reorder(self) -> None:
        self._first = tuple(s for s in self.subscribers if s.first)
        self._rest = tuple(s for s in self.subscribers if not s.first)

    def broadcast_control(self, text: str) -> None:
        """A control frame to everyone; callable from any thread (a REST worker resets)."""
        self._on_loop(self._push_control, text)

    def _push_control(self, text: str) -> None:
        for sub in tuple(self.subscribers):
            sub.push_control(text)
