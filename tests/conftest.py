"""Shared fixtures: ``live_server``, the real console app under uvicorn on a free port.

``live_server`` starts the app (simulated robot, temp SQLite path, known tokens, no 3D view) in a
background thread and yields a :class:`LiveServer`; ``live_server_factory(**settings)`` starts
one with other settings (e.g. ``viser_port=free_port()``) and stops it at teardown.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import uvicorn
from fastapi import FastAPI

from app.api.app import create_app, server_config
from app.api.runtime import Runtime
from app.config import Settings

EXPERIMENTER_TOKEN = "test-experimenter-token"
OPERATOR_TOKEN = "test-operator-token"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@dataclass
class LiveServer:
    url: str  # http://127.0.0.1:PORT
    ws_url: str  # ws://127.0.0.1:PORT
    experimenter_token: str
    operator_token: str
    settings: Settings
    app: FastAPI
    runtime: Runtime
    database_url: str
    server: uvicorn.Server
    thread: threading.Thread

    @property
    def experimenter_headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.experimenter_token}"}

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)


def start_live_server(tmp_path: Path, **overrides: Any) -> LiveServer:
    port = free_port()
    db = f"sqlite:///{tmp_path / 'sgm.sqlite'}"
    values: dict[str, Any] = {
        "host": "127.0.0.1",
        "port": port,
        "viser_port": 0,
        "experimenter_token": EXPERIMENTER_TOKEN,
        "operator_token": OPERATOR_TOKEN,
        "database_url": db,
        **overrides,
    }
    settings = Settings(**values)
    app = create_app(settings)
    server = uvicorn.Server(server_config(app, settings, log_level="warning"))
    thread = threading.Thread(target=server.run, name=f"uvicorn-{port}", daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the test server did not start")
        time.sleep(0.01)
    return LiveServer(
        url=f"http://127.0.0.1:{port}",
        ws_url=f"ws://127.0.0.1:{port}",
        experimenter_token=settings.experimenter_token,
        operator_token=settings.operator_token,
        settings=app.state.settings,
        app=app,
        runtime=app.state.runtime,
        database_url=db,
        server=server,
        thread=thread,
    )


@pytest.fixture
def live_server_factory(tmp_path: Path) -> Iterator[Callable[..., LiveServer]]:
    started: list[LiveServer] = []

    def make(**overrides: Any) -> LiveServer:
        sub = tmp_path / f"server{len(started)}"
        sub.mkdir()
        s = start_live_server(sub, **overrides)
        started.append(s)
        return s

    yield make
    for s in started:
        s.stop()


@pytest.fixture
def live_server(live_server_factory: Callable[..., LiveServer]) -> LiveServer:
    return live_server_factory()


@pytest.fixture(name="free_port")
def free_port_fixture() -> Callable[[], int]:
    """``free_port()`` as a fixture: a port nobody listens on (e.g. for ``viser_port``)."""
    return free_port
