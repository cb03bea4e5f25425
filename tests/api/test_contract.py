"""Issue 34, item 3: the OpenAPI says what the routes answer, and the 500s the fuzzing found are
422s (each one a regression test here; tests/api/test_fuzz.py fuzzes the whole API).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import httpx
import pytest

from app.api.app import create_app
from app.config import Settings

if TYPE_CHECKING:
    from conftest import LiveServer

BIG = 1 << 63  # one past what SQLite's integer holds


@pytest.fixture(scope="module")
def openapi(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    folder = tmp_path_factory.mktemp("openapi")
    app = create_app(
        Settings(database_url=f"sqlite:///{folder / 's.sqlite'}", viser_port=0, work_processes=0)
    )
    try:
        spec: dict[str, Any] = app.openapi()
    finally:
        app.state.study.close()
    return spec


def _operations(spec: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    return [
        (method.upper(), path, op)
        for path, ops in spec["paths"].items()
        for method, op in ops.items()
    ]


def test_every_error_of_every_route_has_the_one_error_body(openapi: dict[str, Any]) -> None:
    ref = {"$ref": "#/components/schemas/ErrorBody"}
    for method, path, op in _operations(openapi):
        for code, doc in op["responses"].items():
            if int(code) >= 400:
                assert doc["content"] == {"application/json": {"schema": ref}}, (method, path)


def test_a_route_behind_a_token_documents_401_and_a_write_413(openapi: dict[str, Any]) -> None:
    public = {
        ("GET", path)
        for path in ("/api/health", "/api/link", "/api/scene", "/api/paradigm",
                     "/api/questionnaires", "/api/questionnaires/{questionnaire_id}")
    }  # fmt: skip
    for method, path, op in _operations(openapi):
        codes = set(op["responses"])
        if (method, path) not in public:
            assert "401" in codes, (method, path)
        if method in ("POST", "PUT", "DELETE"):
            assert {"413", "422"} <= codes, (method, path)


def test_an_id_beyond_64_bits_is_a_422_not_a_500(live_server: LiveServer) -> None:
    """The participant link's routes had no id check: SQLite raised OverflowError (a 500)."""
    for method, path, name in [
        ("GET", f"/api/sessions/{BIG}/due", "session_id"),
        ("GET", f"/api/sessions/{BIG}/link", "session_id"),
        ("POST", f"/api/sessions/{BIG}/responses", "session_id"),
        ("GET", f"/api/sessions/{BIG}", "session_id"),
        ("POST", f"/api/trials/{BIG}/start", "trial_id"),
    ]:
        body = {"questionnaire": "nasa-tlx", "answers": {}} if method == "POST" else None
        r = httpx.request(
            method, live_server.url + path, json=body, headers=live_server.experimenter_headers
        )
        assert r.status_code == 422, (path, r.text)
        assert r.json()["detail"][0]["loc"][:2] == ["path", name], r.text


def test_a_method_a_path_does_not_take_is_a_405_with_allow(live_server: LiveServer) -> None:
    h = live_server.experimenter_headers
    r = httpx.request("OPTIONS", live_server.url + "/api/estop", headers=h)
    assert r.status_code == 405 and r.headers["allow"] == "GET, POST, DELETE", r.headers
    assert r.json()["detail"] == "OPTIONS is not allowed here: /api/estop takes GET, POST, DELETE"
    # a path served by two routers: each method still reaches its own route
    r = httpx.get(live_server.url + "/api/sessions/1/responses", headers=h)
    assert r.status_code == 404 and r.json()["detail"] == "no session with id 1"
    r = httpx.delete(live_server.url + "/api/sessions/1/responses", headers=h)
    assert r.status_code == 405 and r.headers["allow"] == "GET, POST"
    assert httpx.get(live_server.url + "/").status_code == 200  # the console is still served


def test_times_carry_their_offset_and_a_whole_number_with_a_point_is_an_integer(
    live_server: LiveServer,
) -> None:
    """Times in bodies say they are UTC (RFC 3339). JSON has one kind of number: ``7.0`` is
    the integer 7 (the schema's integer), ``7.5``, ``"7"`` and ``true`` are not."""
    h = live_server.experimenter_headers
    p = httpx.post(
        live_server.url + "/api/participants", json={"code": "W1", "expertise": "naive"}, headers=h
    )
    assert p.status_code == 201 and p.json()["created_at"].endswith("+00:00"), p.text
    url, pid = live_server.url + "/api/sessions", p.json()["id"]
    r = httpx.post(url, json={"participant_id": float(pid), "seed": 7.0}, headers=h)
    assert r.status_code == 201 and r.json()["seed"] == 7, r.text
    for bad in (pid + 0.5, str(pid), True):
        assert httpx.post(url, json={"participant_id": bad}, headers=h).status_code == 422
