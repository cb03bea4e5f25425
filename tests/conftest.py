"""Shared fixtures: ``live_server``, the real console app under uvicorn on a free port.

``live_server`` starts the app (simulated robot, temp SQLite path, known tokens, no 3D view) in a
background thread and yields a :class:`LiveServer`; ``live_server_factory(**settings)`` starts
one with other settings (e.g. ``viser_port=free_port()``) and stops it at teardown.

Hypothesis runs under one of two profiles (``HYPOTHESIS_PROFILE=NAME`` picks one explicitly):

* ``ci`` when the ``CI`` environment variable is set (CI sets ``CI=true``; ``0``/``false`` do
  not count): derandomized, so every run tries the same examples and a failure reproduces
  from the commit alone; no example database (nothing carries over between runs); the failing
  example's ``@reproduce_failure`` blob printed.
* ``dev``, the default locally: random search, so every run explores new examples, with the
  default database in ``.hypothesis/`` replaying earlier failures first.

Neither has a deadline or the too-slow health check: both are timed assertions, which this
suite does not make (shared 2-core machines and CI runners are slow at random moments).
"""

from __future__ import annotations

import json
import os

# the suite tests the pure code (what a fresh edit runs); tests/test_accel.py and the claims'
# trials use the compiled core explicitly. Set before `import app`, which activates a build.
os.environ.setdefault("SGM_ACCEL", "0")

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
from hypothesis import HealthCheck
from hypothesis import settings as hypothesis_settings
from ports import free_port

from app.api.app import create_app, server_config
from app.api.runtime_start import spawn_runtime
from app.config import Settings
from app.core.scene import Scene
from app.live.surface import LiveRuntime


@pytest.fixture
def compiled_kernels(monkeypatch: pytest.MonkeyPatch) -> None:
    """A batch's kernels compile each pattern of operands the first time they meet it: a
    kernel's test then checks the compiled loop against each run alone, not the Python
    stand-in that runs a pattern met only once or twice (app.core.kernels.COMPILE_AFTER)."""
    from app.core import kernels

    monkeypatch.setattr(kernels, "COMPILE_AFTER", 1)


EXPERIMENTER_TOKEN = "test-experimenter-token"
OPERATOR_TOKEN = "test-operator-token"

# both from Hypothesis's built-in defaults, not from whatever it loaded on its own CI detection
_untimed = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow]}
_defaults = hypothesis_settings.get_profile("default")
hypothesis_settings.register_profile(
    "ci", _defaults, derandomize=True, database=None, print_blob=True, **_untimed
)
hypothesis_settings.register_profile("dev", _defaults, **_untimed)
_ci = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")
hypothesis_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if _ci else "dev"))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Tests marked ``slow`` or ``browser`` first: with one worker per test file (``make test``)
    the long files start at once instead of trailing at the end (longest first)."""
    long = ("slow", "browser")
    items.sort(key=lambda item: not any(item.get_closest_marker(m) for m in long))


@dataclass
class LiveServer:
    url: str  # http://127.0.0.1:PORT
    ws_url: str  # ws://127.0.0.1:PORT
    experimenter_token: str
    operator_token: str
    settings: Settings
    app: FastAPI
    runtime: LiveRuntime  # a Runtime here, or sgm serve's RemoteRuntime (runtime_process=True)
    database_url: str
    server: uvicorn.Server
    thread: threading.Thread

    @property
    def operator_ws_url(self) -> str:
        """ws://127.0.0.1:LINK_PORT/ws/operator: the operator's socket on its own listener."""
        return f"ws://127.0.0.1:{self.app.state.link.port}/ws/operator"

    @property
    def experimenter_headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.experimenter_token}"}

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)


def start_live_server(tmp_path: Path, **overrides: Any) -> LiveServer:
    # bound here and handed to uvicorn: a port only looked up as free is the kernel's to give
    # again (to another worker's connection, say) in the seconds before the app is up to bind it
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.bind(("127.0.0.1", 0))
    port: int = listener.getsockname()[1]
    db = f"sqlite:///{tmp_path / 'sgm.sqlite'}"
    values: dict[str, Any] = {
        "host": "127.0.0.1",
        "port": port,
        "viser_port": 0,
        "experimenter_token": EXPERIMENTER_TOKEN,
        "operator_token": OPERATOR_TOKEN,
        "database_url": db,
        "unsaved_dir": str(tmp_path / "unsaved"),
        "video_dir": str(tmp_path / "video"),
        "server_nice": 0,  # the test process keeps its priority (other workers share the CPUs)
        # trials start without a consent response; the consent tests turn it on
        "require_consent": False,
        # builds in the server's thread pool: a worker at nice 19 starves behind the other test
        # workers on a loaded machine, and each server would spawn one; the worker process is
        # tested in tests/api/test_offload.py and by every subprocess `sgm serve`
        "work_processes": 0,
        # ticks on the event loop's timers alone (up to a millisecond late, which no test
        # checks): polling the clock for the last millisecond of each period was over a quarter
        # of an idle test server's CPU; the polling itself is tested in tests/live/test_timing.py
        "spin_ms": 0.0,
        # no camera unless a test asks (a simulated one renders 15 pictures a second)
        "cameras": {},
        # the tests' clients open connections as fast as they like (a fuzzer's, Hypothesis's);
        # the limit itself is tested in tests/api/test_operator_listener.py
        "connections_per_s": 1000.0,
        "connection_burst": 1000,
        "link_connections_per_s": 1000.0,
        "link_connection_burst": 1000,
        **overrides,
    }
    apart = bool(values.pop("runtime_process", False))  # sgm serve's two processes
    try:
        settings = Settings(**values)
        remote = spawn_runtime(settings, log_level="warning") if apart else None
        app = create_app(settings, runtime=remote)
        server = uvicorn.Server(server_config(app, settings, log_level="warning"))
        thread = threading.Thread(
            target=server.run, kwargs={"sockets": [listener]}, name=f"uvicorn-{port}", daemon=True
        )
        thread.start()
        deadline = time.monotonic() + 180  # a guard against a hang: a loaded machine is slow
        while not server.started:
            if not thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the test server did not start")
            time.sleep(0.01)
    except BaseException:
        listener.close()
        raise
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


@dataclass(frozen=True)
class SceneFile:
    path: Path  # for live_server_factory(scene_file=str(path)) or sgm serve --scene
    scene: Scene  # what the server loads from it


@pytest.fixture
def compact_scene(tmp_path: Path) -> SceneFile:
    """One cube next to its target, the tip starting just above: a whole trial of any paradigm
    takes a few seconds (for tests that run whole sessions through a server)."""
    raw = {
        "start_tip": [0.0, 0.0, 0.63],
        "items": [{"name": "item_1", "xy": [-0.03, -0.02], "color": "#d62728"}],
        "targets": [{"name": "target_1", "xy": [0.03, -0.02], "color": "#1f77b4"}],
    }
    path = tmp_path / "compact.json"
    path.write_text(json.dumps(raw))
    return SceneFile(path, Scene.model_validate(raw))


@pytest.fixture(name="free_port")
def free_port_fixture() -> Callable[[], int]:
    """``free_port()`` as a fixture: a port nobody listens on (e.g. for ``viser_port``)."""
    return free_port
