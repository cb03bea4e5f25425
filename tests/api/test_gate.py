"""Hostile requests against a real server: refused from their headers, before the body is read;
flood limits shared across connections; tokens kept out of the real access log (issue 34).

The refusals "before reading" send the headers of a large body and then nothing: the answer
can only come if the server did not wait for the body. A socket timeout bounds a broken
server's wait; no test measures a time.
"""

from __future__ import annotations

import json
import logging
import socket
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

import httpx
import pytest
import websockets

from app.api.uploads import MAX_UPLOAD_BYTES
from app.client import ConsoleClient
from app.live.protocol import CLOSE_RATE_LIMITED

if TYPE_CHECKING:
    from conftest import LiveServer  # the fixture's type (tests/conftest.py)


def _headers_only(server: LiveServer, head: str) -> tuple[int, Any]:
    """Send ``head`` (a request line and headers) and no body; the status and body (JSON, or
    text) of the answer, which must come while the client still owes every byte of its body."""
    url = urlsplit(server.url)
    with socket.create_connection((url.hostname, url.port), timeout=30) as s:
        s.sendall(head.replace("\n", "\r\n").encode() + b"\r\n")
        data = b""
        while b"\r\n\r\n" not in data:
            data += s.recv(65536)
        top, _, rest = data.partition(b"\r\n\r\n")
        lines = top.decode("latin-1").split("\r\n")
        length = next(
            int(h.split(":", 1)[1]) for h in lines if h.lower().startswith("content-length:")
        )
        while len(rest) < length:
            rest += s.recv(65536)
    status = int(lines[0].split()[1])
    try:
        return status, json.loads(rest[:length])
    except ValueError:
        return status, rest[:length].decode()


def _post(path: str, *extra: str, length: int = 16 << 20) -> str:
    lines = [f"POST {path} HTTP/1.1", "Host: test", f"Content-Length: {length}", *extra]
    return "\n".join(lines) + "\n"


def test_unknown_path_with_a_body_is_answered_unread(live_server: LiveServer) -> None:
    """No route takes it: the console's static files answer (405: they take GET only)."""
    for path in ("/no/such/path", "/api/no-such-route"):
        status, body = _headers_only(live_server, _post(path, length=1 << 20))
        assert status == 405 and body == {"detail": "Method Not Allowed"}, path


def test_unknown_path_of_the_api_is_404_unread(live_server_factory: Any, tmp_path: Any) -> None:
    """Without the console's files (an API-only server), the router's own 404."""
    server = live_server_factory(static_dir=str(tmp_path / "none"))
    status, body = _headers_only(server, _post("/no/such/path", length=1 << 20))
    assert status == 404 and body == {"detail": "Not Found"}


def test_route_without_a_body_answers_unread(live_server: LiveServer) -> None:
    """POST /api/trials/{id}/stop takes no body: its own 401, then its own 404."""
    status, body = _headers_only(live_server, _post("/api/trials/1/stop"))
    assert status == 401 and "detail" in body
    auth = f"Authorization: Bearer {live_server.experimenter_token}"
    status, body = _headers_only(live_server, _post("/api/trials/999/stop", auth))
    assert status == 404 and "999" in body["detail"]


def test_wrong_method_is_405_unread(live_server: LiveServer) -> None:
    status, body = _headers_only(live_server, _post("/api/health"))
    assert status == 405 and "GET" in body["detail"]  # the methods the path takes


def test_body_route_without_a_known_token_is_401_unread(live_server: LiveServer) -> None:
    json_ = "Content-Type: application/json"
    status, body = _headers_only(live_server, _post("/api/estop", json_))
    assert status == 401 and "Bearer" in body["detail"]
    status, body = _headers_only(
        live_server, _post("/api/estop", json_, "Authorization: Bearer not-a-token")
    )
    assert status == 401 and "wrong token" in body["detail"]


def test_oversized_content_length_is_413_unread(live_server: LiveServer) -> None:
    auth = f"Authorization: Bearer {live_server.operator_token}"
    status, body = _headers_only(
        live_server, _post("/api/estop", "Content-Type: application/json", auth)
    )
    assert status == 413 and "1048576" in body["detail"]  # the route's own limit
    # more than any route takes: refused from the header alone, token or not, any path
    for path in ("/api/workspace/scan", "/no/such/path"):
        status, body = _headers_only(live_server, _post(path, length=MAX_UPLOAD_BYTES + 1))
        assert status == 413 and str(MAX_UPLOAD_BYTES) in body["detail"]


@pytest.mark.parametrize(
    "headers",
    [
        [("Content-Type", "application/json"), ("Content-Type", "text/plain")],
        [("Content-Type", "text/plain"), ("Content-Type", "application/json")],
        [("Content-Type", "application/json"), ("content-type", "application/json")],
    ],
)
def test_two_content_types_are_400(live_server: LiveServer, headers: list[tuple[str, str]]) -> None:
    """Whichever comes first: the check and the route would read different ones."""
    auth = ("Authorization", f"Bearer {live_server.operator_token}")
    r = httpx.post(
        live_server.url + "/api/estop", content=b'{"reason": "x"}', headers=[*headers, auth]
    )
    assert r.status_code == 400
    assert r.json() == {"detail": "2 content-type headers: send one"}
    assert not live_server.runtime.estop.on  # nothing changed


def test_two_lengths_or_length_and_chunked_are_400(live_server: LiveServer) -> None:
    auth = f"Authorization: Bearer {live_server.operator_token}"
    for extra in (["Content-Length: 2"], ["Transfer-Encoding: chunked"]):
        head = _post("/api/estop", "Content-Type: application/json", auth, *extra, length=2)
        status, _ = _headers_only(live_server, head)
        assert status == 400, extra  # uvicorn's parser refuses these before the app
    assert not live_server.runtime.estop.on


def test_a_json_body_of_too_many_values_is_413(live_server: LiveServer) -> None:
    """Parsing it would hold the GIL for its whole length: refused from a count of bytes."""
    big = b"[" + b"0," * 30_000 + b"0]"
    r = httpx.post(
        live_server.url + "/api/estop",
        content=big,
        headers={
            "Content-Type": "application/json",
            "Authorization": f"Bearer {live_server.operator_token}",
        },
    )
    assert r.status_code == 413 and "20000" in r.json()["detail"]


def test_chunked_body_past_the_limit_is_413(live_server: LiveServer) -> None:
    def chunks() -> Iterator[bytes]:
        yield b'{"reason": "'
        for _ in range(20):
            yield b"x" * 65536
        yield b'"}'

    r = httpx.post(
        live_server.url + "/api/estop",
        content=chunks(),
        headers={
            "Content-Type": "application/json",
            "Authorization": f"Bearer {live_server.operator_token}",
        },
    )
    assert r.status_code == 413
    assert not live_server.runtime.estop.on


def test_a_good_body_still_goes_through(live_server: LiveServer) -> None:
    headers = {"Authorization": f"Bearer {live_server.operator_token}"}
    r = httpx.post(live_server.url + "/api/estop", json={"reason": "gate"}, headers=headers)
    assert r.status_code == 200 and live_server.runtime.estop.on


async def _closed(c: ConsoleClient) -> tuple[int | None, list[dict[str, Any]]]:
    """Read until the server closes: its close code and the frames that came (not states)."""
    frames: list[dict[str, Any]] = []
    try:
        while True:
            msg = json.loads(await c.ws.recv())
            if msg.get("type") != "state":
                frames.append(msg)
    except websockets.ConnectionClosed as exc:
        return (exc.rcvd.code if exc.rcvd else None), frames


async def test_observers_of_one_token_share_one_bucket(live_server_factory: Any) -> None:
    """Five frames for all of a token's observers: the sixth, on a second connection, closes
    that connection with 4429; the other token's observers have their own bucket."""
    server = live_server_factory(burst_msgs=5, max_msgs_per_s=0.001)
    tok = server.operator_token
    async with (
        ConsoleClient(server.url, tok, role="observer") as a,
        ConsoleClient(server.url, tok, role="observer") as b,
        ConsoleClient(server.url, server.experimenter_token, role="observer") as other,
    ):
        for _ in range(3):
            await a.ping()
            await a.recv_type("pong")
        for _ in range(2):
            await b.ping()
            await b.recv_type("pong")
        await b.ping()  # the sixth of this token
        code, frames = await _closed(b)
        assert code == CLOSE_RATE_LIMITED
        assert frames[-1]["code"] == "rate_limited"
        await other.ping()
        assert (await other.recv_type("pong"))["type"] == "pong"


async def test_operator_bucket_survives_a_takeover(live_server_factory: Any) -> None:
    """Reconnecting (a takeover) gets no fresh bucket: frames past it are dropped, with an
    error frame, and the operator's connection stays open."""
    server = live_server_factory(burst_msgs=4, max_msgs_per_s=0.001)
    async with ConsoleClient(server.url, server.operator_token) as a:
        for _ in range(3):
            await a.ping()
            await a.recv_type("pong")
    async with ConsoleClient(server.url, server.operator_token, takeover=True) as b:
        await b.ping()
        await b.recv_type("pong")
        await b.ping()  # the fifth
        err = await b.recv_type("error")
        assert err["code"] == "rate_limited"
        await b.command((0.0, 0.0, 0.0), device="keyboard")  # still open, still dropped
        assert (await b.recv_type("state"))["type"] == "state"


async def test_handshakes_are_limited_per_client_address(live_server_factory: Any) -> None:
    """Three handshakes from 127.0.0.1, of any kind (a wrong token counts too); the fourth is
    answered 429 before it is accepted."""
    server = live_server_factory(handshake_burst=3, handshakes_per_s=0.001)
    base = server.ws_url
    async with websockets.connect(f"{base}/ws/observer?token=wrong") as ws:
        assert json.loads(await ws.recv())["code"] == "unauthorized"
    async with (
        ConsoleClient(server.url, server.operator_token) as op,
        ConsoleClient(server.url, server.operator_token, role="observer"),
    ):
        with pytest.raises(websockets.InvalidStatus) as refused:
            async with websockets.connect(f"{base}/ws/observer?token={server.operator_token}"):
                pass
        response = refused.value.response
        assert response.status_code == 429
        assert "handshakes" in json.loads(response.body)["detail"]
        assert (await op.recv_type("state"))["type"] == "state"  # the open ones go on


class _Lines(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


async def test_no_spelling_of_a_token_reaches_the_access_log(live_server: LiveServer) -> None:
    """uvicorn's own access and WebSocket log lines, as it writes them: percent-encoded keys,
    other cases, ``+``, repeated keys; the token authenticates and never shows."""
    tok = live_server.operator_token
    access = logging.getLogger("uvicorn.access")
    errors = logging.getLogger("uvicorn.error")
    lines = _Lines()
    levels = access.level, errors.level
    for logger in (access, errors):
        logger.addHandler(lines)
        logger.setLevel(logging.INFO)
    queries = [
        f"%74oken={tok}",
        f"%74%6F%6B%65%6E={tok}",
        f"TOKEN={tok}",
        f"Token={tok}&token={tok}",
        f"a=1&token={tok}&token={tok}",
        f"token+={tok}",
        f"%54oken={tok};x=1",
    ]
    try:
        async with httpx.AsyncClient(base_url=live_server.url) as http:
            for q in queries:
                await http.get(f"/api/health?{q}")
        async with websockets.connect(f"{live_server.ws_url}/ws/observer?%74oken={tok}") as ws:
            welcome = json.loads(await ws.recv())
            assert welcome["type"] == "welcome"  # the encoded key authenticated
        async with websockets.connect(f"{live_server.ws_url}/ws/observer?TOKEN={tok}") as ws:
            assert json.loads(await ws.recv())["code"] == "unauthorized"  # keys are exact
    finally:
        for logger, level in zip((access, errors), levels, strict=True):
            logger.removeHandler(lines)
            logger.setLevel(level)
    health = [line for line in lines.lines if "/api/health?" in line]
    sockets = [line for line in lines.lines if "/ws/observer?" in line]
    assert len(health) == len(queries) and sockets
    for line in lines.lines:
        assert tok not in line, line
    assert "%74oken=***" in health[0] and "TOKEN=***" in health[2]
    assert health[3].count("=***") == 2


async def test_requests_run_on_their_own_loop(live_server_factory: Any, tmp_path: Any) -> None:
    """An async route runs on the requests' thread; while one blocks that loop outright, the
    operator's commands are still acknowledged and its state frames still come."""
    import asyncio
    import threading

    live_server = live_server_factory(static_dir=str(tmp_path / "none"))  # routes added last

    release = threading.Event()
    entered = threading.Event()

    async def where() -> dict[str, str]:
        return {"thread": threading.current_thread().name}

    async def block() -> dict[str, str]:
        entered.set()
        release.wait(30)  # holds the requests' loop itself, as a runaway route would
        return {"thread": threading.current_thread().name}

    live_server.app.add_api_route("/test/where", where)
    live_server.app.add_api_route("/test/block", block)
    async with httpx.AsyncClient(base_url=live_server.url, timeout=60) as http:
        assert (await http.get("/test/where")).json() == {"thread": "sgm-requests"}
        async with ConsoleClient(live_server.url, live_server.operator_token) as op:
            blocked = asyncio.create_task(http.get("/test/block"))
            await asyncio.to_thread(entered.wait, 30)
            try:
                for _ in range(3):
                    seq = await op.command((0.0, 0.0, 0.0), device="keyboard")
                    state = await op.wait_state(lambda s, seq=seq: (s["seq_ack"] or 0) >= seq)
                    assert not state["watchdog"]
            finally:
                release.set()
            assert (await blocked).json() == {"thread": "sgm-requests"}
