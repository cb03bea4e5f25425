"""What uvicorn serves on the console's port: the observers' sockets here, every other request
on a thread and event loop of its own, the operator's socket redirected to its own listener.

uvicorn runs one event loop. Before this front, that loop parsed every request body, checked
every JSON, parsed every multipart upload and ran every async route, beside the operator's
socket: a 1 MiB body to an unknown path held it for 235-524 ms, and the watchdog tripped
(issue 34). Here the server's loop runs only uvicorn's protocols (bytes off the sockets, parsed
in C by httptools), the observers' sockets (``app.api.ws``; the operator's has a listener and
loop of its own, ``app.api.link``, and this front redirects to it), the 3D view's redraws and
this ferry; each HTTP request (and the 3D view's proxied socket) runs in the same FastAPI app
on the *requests' loop*, in the thread ``sgm-requests``, and its ASGI messages are carried
across, one at a time, without being looked at. A route that blocks its loop then delays other
requests, never a state frame or a command. What still crosses is the GIL: CPU work in that
thread is kept short or moved to processes (``app.api.guard``, ``app.api.offload``;
docs/architecture.md).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import json
import logging
import threading
from collections.abc import Awaitable, Callable, Collection, Mapping, MutableMapping
from typing import Any, TypeVar

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]
T = TypeVar("T")

log = logging.getLogger("sgm.front")


def new_loop() -> asyncio.AbstractEventLoop:
    try:
        import uvloop
    except ImportError:  # pragma: no cover - uvicorn[standard] brings it on Linux and macOS
        return asyncio.new_event_loop()
    return uvloop.new_event_loop()


class RequestLoop:
    """An event loop running forever in a thread of its own, until :meth:`stop`."""

    def __init__(self, name: str = "sgm-requests") -> None:
        self.name = name
        self.loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> asyncio.AbstractEventLoop:
        if self.loop is not None:
            return self.loop
        loop = new_loop()
        self.loop = loop
        self._thread = threading.Thread(target=self._serve, name=self.name, daemon=True)
        self._thread.start()
        return loop

    def _serve(self) -> None:
        loop = self.loop
        assert loop is not None
        asyncio.set_event_loop(loop)
        loop.run_forever()

    def stop(self) -> None:
        """Cancel what still runs there, let it end, then stop the loop and its thread."""
        loop, thread = self.loop, self._thread
        if loop is None or thread is None:
            return
        if not loop.is_closed():
            with contextlib.suppress(concurrent.futures.TimeoutError, RuntimeError):
                asyncio.run_coroutine_threadsafe(_wind_down(), loop).result(timeout=10)
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(loop.stop)
        thread.join(timeout=10)
        if not thread.is_alive():
            loop.close()
        self.loop = self._thread = None


async def _wind_down() -> None:
    here = asyncio.current_task()
    tasks = [t for t in asyncio.all_tasks() if t is not here]
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    await asyncio.get_running_loop().shutdown_default_executor()


async def _on(loop: asyncio.AbstractEventLoop, coro: Awaitable[T]) -> T:
    """Await ``coro`` on ``loop`` (another thread's) from this one; cancelling this cancels it."""
    future: concurrent.futures.Future[T] = asyncio.run_coroutine_threadsafe(
        coro,  # type: ignore[arg-type]
        loop,
    )
    try:
        return await asyncio.wrap_future(future)
    except asyncio.CancelledError:
        future.cancel()
        raise


async def _redirect(url: str, receive: Receive, send: Send) -> None:
    """A WebSocket handshake answered 307 to ``url``, before any token or query is read."""
    body = json.dumps({"detail": "the operator's socket is served on its own port", "url": url})
    data = body.encode()
    headers = [
        (b"location", url.encode("latin-1")),
        (b"content-type", b"application/json"),
        (b"content-length", b"%d" % len(data)),
    ]
    await receive()  # websocket.connect
    await send({"type": "websocket.http.response.start", "status": 307, "headers": headers})
    await send({"type": "websocket.http.response.body", "body": data})


class Front:
    """The ASGI app uvicorn serves: ``link_paths`` sockets and the lifespan on the server's
    loop, everything else ferried to the requests' loop (see the module). A socket whose path
    is in ``moved`` is redirected (307) to the URL it gives: the operator's, served on a
    listener of its own (``app.api.link``)."""

    def __init__(
        self,
        app: ASGIApp,
        *,
        link_paths: Collection[str],
        moved: Mapping[str, Callable[[Scope], str]] | None = None,
    ) -> None:
        self.app = app
        self.link_paths = frozenset(link_paths)
        self.moved = dict(moved or {})
        self.requests = RequestLoop()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind == "lifespan":
            await self._lifespan(scope, receive, send)
        elif kind == "websocket" and scope["path"] in self.moved:
            await _redirect(self.moved[scope["path"]](scope), receive, send)
        elif kind == "websocket" and scope["path"] in self.link_paths:
            await self.app(scope, receive, send)
        else:
            await self._ferry(scope, receive, send)

    async def _lifespan(self, scope: Scope, receive: Receive, send: Send) -> None:
        """The app's own lifespan, here (the control loop publishes to this loop); the
        requests' loop starts before it and stops after it."""
        self.requests.start()
        try:
            await self.app(scope, receive, send)
        finally:
            await asyncio.to_thread(self.requests.stop)

    async def _ferry(self, scope: Scope, receive: Receive, send: Send) -> None:
        here = asyncio.get_running_loop()
        there = self.requests.start()

        async def receive_there() -> Message:
            return await _on(here, receive())

        async def send_there(message: Message) -> None:
            await _on(here, send(message))

        await _on(there, self.app(scope, receive_there, send_there))
