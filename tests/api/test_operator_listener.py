"""The operator's socket on a listener, a thread and a loop of its own (app/api/link.py): the
console's port tells clients where it is, and nothing the console's port does can hold it."""

from __future__ import annotations

import asyncio
import json
import socket
import threading
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

import httpx
import pytest
import websockets

from app.client import ConsoleClient

if TYPE_CHECKING:
    from conftest import LiveServer  # the fixture's type (tests/conftest.py)


def _handshake(port: int, path: str) -> tuple[int, dict[str, str], bytes]:
    """A WebSocket upgrade request; the status, the headers and the body of the answer."""
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
        s.sendall(
            (
                f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                "Connection: Upgrade\r\nSec-WebSocket-Version: 13\r\n"
                "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n"
            ).encode()
        )
        data = b""
        while b"\r\n\r\n" not in data:
            got = s.recv(65536)
            if not got:
                raise ConnectionError("closed before an answer")
            data += got
        top, _, rest = data.partition(b"\r\n\r\n")
        lines = top.decode("latin-1").split("\r\n")
        headers = {k.lower(): v.strip() for k, v in (h.split(":", 1) for h in lines[1:])}
        while len(rest) < int(headers.get("content-length", 0)):
            rest += s.recv(65536)
    return int(lines[0].split()[1]), headers, rest


def test_the_console_port_tells_where_the_operators_socket_is(live_server: LiveServer) -> None:
    console = urlsplit(live_server.url).port
    assert console is not None
    info = httpx.get(f"{live_server.url}/api/link").json()  # public, as /api/health
    port = info["operator_port"]
    assert port not in (None, console) and info["operator_path"] == "/ws/operator"
    status, headers, body = _handshake(console, "/ws/operator?token=x&takeover=1")
    want = f"ws://127.0.0.1:{port}/ws/operator?token=x&takeover=1"
    assert status == 307 and headers["location"] == want
    assert json.loads(body)["url"] == want
    # the link's port serves the operator's socket and nothing else, unread
    assert httpx.get(f"http://127.0.0.1:{port}/api/health").status_code == 404
    # but for a browser that must accept the link's certificate, its root says what it is
    page = httpx.get(f"http://127.0.0.1:{port}/")
    assert page.status_code == 200 and "operator link" in page.text
    assert httpx.post(f"http://127.0.0.1:{port}/").status_code == 404
    assert _handshake(port, "/ws/observer")[0] == 404
    status, _, body = _handshake(port, "/ws/operator")  # no token: the socket's own refusal
    assert status == 101


async def test_the_operator_is_served_while_the_console_loop_is_held(
    live_server: LiveServer,
) -> None:
    """The server's loop (every HTTP connection, the observers' sockets, every handshake on
    the console's port) held outright, as a flood would: the operator's commands are still
    acknowledged and its state frames still come, on the link's own thread. (The client came
    through the console's port and followed its redirect.)"""
    port = httpx.get(f"{live_server.url}/api/link").json()["operator_port"]
    console_loop = live_server.server.servers[0].get_loop()
    held, release = threading.Event(), threading.Event()

    def hold() -> None:
        held.set()
        release.wait(60)  # holds the server's loop itself (and lets go of the GIL)

    async with ConsoleClient(live_server.url, live_server.operator_token) as op:
        assert op.ws is not None and op.ws.request is not None
        assert urlsplit(op.ws.request.path).path == "/ws/operator"
        console_loop.call_soon_threadsafe(hold)
        await asyncio.to_thread(held.wait, 30)
        try:
            for _ in range(3):
                seq = await op.command((0.0, 0.0, 0.0), device="keyboard")
                state = await op.wait_state(lambda s, seq=seq: (s["seq_ack"] or 0) >= seq)
                assert not state["watchdog"]
            assert any(t.name == "sgm-link" for t in threading.enumerate())
        finally:
            release.set()
    with pytest.raises(websockets.InvalidStatus):  # and the link's port is the link's only
        async with websockets.connect(f"ws://127.0.0.1:{port}/ws/observer"):
            pass


def test_connections_past_an_addresses_bucket_are_reset_unread(live_server_factory: Any) -> None:
    """Each port counts an address's connections as they are accepted: past its bucket a
    connection is reset, and the request it sent gets no answer at all (a refused handshake
    would get a 429)."""
    server = live_server_factory(
        connection_burst=2, connections_per_s=0.001, link_connection_burst=1,
        link_connections_per_s=0.001,
    )  # fmt: skip
    console = urlsplit(server.url).port
    assert console is not None
    assert httpx.get(f"{server.url}/api/link").status_code == 200  # the console's first
    assert _handshake(console, "/ws/observer")[0] == 101  # its second: read (then refused)
    port = server.app.state.link.port
    assert _handshake(port, "/ws/observer")[0] == 404  # the link's one: read and answered
    for target in (console, port):
        with pytest.raises((ConnectionError, ValueError)):  # reset, or closed before a line
            _handshake(target, "/ws/observer")
