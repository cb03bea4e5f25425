"""Flood limits shared by every connection: connections and handshakes per client address,
messages per token.

A limit per connection is no limit: ten observers (or a client that reconnects) each got a
fresh bucket, and ten of them sending 5000 frames each held the operator's loop for 46-92 ms
(issue 34). Here a token's observers share one bucket (the operator's connection has its own,
shared with whoever takes over with the same token), and every client address one bucket of
WebSocket handshakes, whatever the endpoint and whether or not its token is right.

Below those, every client address has a bucket of TCP connections, taken as a connection is
accepted, before a byte of it is read (:func:`admitting`): a connection past it is reset at
once. A refused handshake still cost the server's loop its parsing, its 429 and its log line
(a flood of 1000 held it for seconds); a reset connection costs it a few microseconds.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from typing import Any, Literal

from app.config import Settings
from app.live.protocol import TokenBucket

Kind = Literal["operator", "observer"]
MAX_ADDRESSES = 4096  # buckets kept for distinct addresses; full (idle) ones go first


class Limits:
    """The buckets of one app (``app.state.limits``, made by ``create_app``)."""

    def __init__(self, settings: Settings, *, clock: Callable[[], float] = time.monotonic) -> None:
        self.settings = settings
        self.clock = clock
        self._messages: dict[tuple[Kind, str], TokenBucket] = {}
        self._handshakes: dict[str, TokenBucket] = {}
        self._connections: dict[str, TokenBucket] = {}
        self._link_connections: dict[str, TokenBucket] = {}
        self._lock = threading.Lock()

    def messages(self, kind: Kind, token: str) -> TokenBucket:
        """The bucket every ``kind`` connection with ``token`` takes its frames from."""
        key = (kind, token)
        with self._lock:
            bucket = self._messages.get(key)
            if bucket is None:
                s = self.settings
                bucket = TokenBucket(rate=s.max_msgs_per_s, burst=s.burst_msgs, clock=self.clock)
                self._messages[key] = bucket
            return bucket

    def handshake(self, address: str) -> bool:
        """Whether a WebSocket handshake from ``address`` may go on (one taken if so)."""
        s = self.settings
        return self._take(self._handshakes, address, s.handshakes_per_s, s.handshake_burst)

    def connection(self, address: str, *, link: bool = False) -> bool:
        """Whether a TCP connection from ``address`` may be read (one taken if so); ``link``:
        to the operator's own port, where one client connects and reconnects now and then,
        so its bucket is far smaller (every connection read there is read on the link's loop)."""
        s = self.settings
        if link:
            rate, burst = s.link_connections_per_s, s.link_connection_burst
            return self._take(self._link_connections, address, rate, burst)
        return self._take(self._connections, address, s.connections_per_s, s.connection_burst)

    def _take(self, buckets: dict[str, TokenBucket], address: str, rate: float, burst: int) -> bool:
        with self._lock:
            bucket = buckets.get(address)
            if bucket is None:
                if len(buckets) >= MAX_ADDRESSES:
                    self._forget_idle(buckets)
                bucket = TokenBucket(rate=rate, burst=burst, clock=self.clock)
                buckets[address] = bucket
            return bucket.take()

    def _forget_idle(self, buckets: dict[str, TokenBucket]) -> None:
        """Drop the buckets that have filled up again (their address is quiet), or else the
        oldest half: a flood from many addresses cannot grow this without bound."""
        now = self.clock()
        idle = [a for a, b in buckets.items() if b.tokens + (now - b.last) * b.rate >= b.burst]
        for a in idle or list(buckets)[: MAX_ADDRESSES // 2]:
            del buckets[a]


def admitting(limits: Limits, *, link: bool = False) -> type[asyncio.Protocol]:
    """uvicorn's HTTP protocol, which resets a connection past its address's bucket as it is
    accepted, before reading it (``uvicorn.Config(http=...)``); ``link``: the link's bucket."""
    from uvicorn.protocols.http.auto import AutoHTTPProtocol

    class Admitting(AutoHTTPProtocol):  # type: ignore[misc,valid-type]
        def connection_made(self, transport: Any) -> None:
            super().connection_made(transport)
            peer = transport.get_extra_info("peername")
            address = str(peer[0]) if isinstance(peer, tuple) and peer else ""
            if not limits.connection(address, link=link):
                transport.abort()

    return Admitting
