"""The JSON body guard: what no request model can be trusted to refuse, refused before any route.

Python's ``json`` reads ``NaN``, ``Infinity``, ``1e400`` (as infinity), integers of any size
and lone surrogates (``"\\ud800"``). A route that stores such a value and then fails to answer
it (SQLite cannot hold 2**70, a lone surrogate cannot be encoded as UTF-8) leaves the row
stored and the client a 500: the session is then unreadable. So every JSON body is read here
first, once, and refused whole (422 naming the field, as FastAPI's own errors do) when it holds
any of them, or 413 past :data:`MAX_JSON_BYTES`. A body without a bearer token gets 401 first
(who is asking goes before what they sent); a wrong token's is refused by the route's own
check once the body is fine.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

MAX_JSON_BYTES = 1 << 20  # a scene or a questionnaire answer is a few kB
INT_MIN, INT_MAX = -(1 << 63), (1 << 63) - 1  # what SQLite and PostgreSQL's bigint hold
_SURROGATE = re.compile("[\ud800-\udfff]")


class _Bad:
    """A value json read that no field may hold; ``why`` is the message for its field."""

    def __init__(self, why: str, shown: str) -> None:
        self.why = why
        self.shown = shown


def _constant(name: str) -> _Bad:
    return _Bad("must be a finite number (JSON has no NaN or Infinity)", name)


def _float(text: str) -> float | _Bad:
    value = float(text)
    if not math.isfinite(value):
        return _Bad("number too large (beyond a double)", text[:40])
    return value


def _int(text: str) -> int | _Bad:
    if len(text) > 20:  # cheap: never build a 4000-digit int to compare it
        return _Bad("integer out of range (beyond 64 bits)", text[:40] + "...")
    value = int(text)
    if not INT_MIN <= value <= INT_MAX:
        return _Bad("integer out of range (beyond 64 bits)", text)
    return value


def _safe_text(s: str) -> str:
    """``s`` with lone surrogates shown as ``\\udXXX`` (so an error can quote it)."""
    return s.encode("utf-8", "backslashreplace").decode("utf-8")


def problems(value: object, loc: tuple[str | int, ...] = ("body",)) -> list[dict[str, Any]]:
    """FastAPI-shaped errors (``loc``, ``msg``, ``type``, ``input``) for every bad value."""
    out: list[dict[str, Any]] = []
    if isinstance(value, _Bad):
        out.append(
            {"type": "value_error", "loc": list(loc), "msg": value.why, "input": value.shown}
        )
    elif isinstance(value, str):
        if _SURROGATE.search(value):
            out.append(
                {
                    "type": "string_unicode",
                    "loc": list(loc),
                    "msg": "invalid Unicode: a lone surrogate (a character cut in half)",
                    "input": _safe_text(value)[:80],
                }
            )
    elif isinstance(value, dict):
        for key, item in value.items():
            if _SURROGATE.search(key):
                out.append(
                    {
                        "type": "string_unicode",
                        "loc": [*loc, _safe_text(key)],
                        "msg": "invalid Unicode in a key: a lone surrogate",
                        "input": _safe_text(key)[:80],
                    }
                )
            else:
                out.extend(problems(item, (*loc, key)))
    elif isinstance(value, list):
        for i, item in enumerate(value):
            out.extend(problems(item, (*loc, i)))
    return out


def check_json(body: bytes) -> list[dict[str, Any]]:
    """The problems of a JSON body (empty: fine)."""
    try:
        obj = json.loads(body, parse_constant=_constant, parse_float=_float, parse_int=_int)
    except json.JSONDecodeError as exc:  # FastAPI's own shape, but after the token check
        return [
            {
                "type": "json_invalid",
                "loc": ["body", exc.pos],
                "msg": f"JSON decode error: {exc.msg}",
                "input": {},
            }
        ]
    except (ValueError, RecursionError):  # not UTF-8, or nested too deep
        return [
            {
                "type": "json_invalid",
                "loc": ["body"],
                "msg": "not JSON (UTF-8, nested at most 1000 deep)",
                "input": {},
            }
        ]
    return problems(obj)


class JsonGuard:
    """ASGI middleware: check every JSON request body (see the module's docstring)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in ("POST", "PUT", "PATCH"):
            await self.app(scope, receive, send)
            return
        headers = {k.lower(): v for k, v in scope.get("headers", [])}
        ctype = headers.get(b"content-type", b"").split(b";")[0].strip().lower()
        if not (ctype == b"application/json" or ctype.endswith(b"+json")):
            await self.app(scope, receive, send)
            return
        chunks: list[bytes] = []
        size = 0
        more = True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > MAX_JSON_BYTES:
                await _answer(send, 413, f"JSON body over {MAX_JSON_BYTES} bytes")
                return
            chunks.append(chunk)
            more = bool(message.get("more_body", False))
        body = b"".join(chunks)
        found = check_json(body) if body else []
        if found:
            auth = headers.get(b"authorization", b"").decode("latin-1")
            token = auth[7:].strip() if auth[:7].lower() == "bearer " else None
            if not token:  # a token of any kind (a participant link's too) gets the 422
                await _answer(
                    send, 401, "send 'Authorization: Bearer <token>' (printed by sgm serve)"
                )
            else:
                await _answer(send, 422, found)
            return
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


async def _answer(send: Send, status: int, detail: object) -> None:
    payload = json.dumps({"detail": detail}, ensure_ascii=True).encode()
    headers = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(payload)).encode()),
    ]
    if status == 401:
        headers.append((b"www-authenticate", b"Bearer"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": payload})
