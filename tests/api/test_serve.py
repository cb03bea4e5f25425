"""``sgm serve`` as processes: one server per data folder, a busy port refused before any token,
the URLs printed once it serves (with the ports as bound), unknown ``SGM_*`` variables named."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from queue import Empty, Queue

import httpx
import pytest
from ports import free_port

from app.config import unknown_env

TOKEN_E, TOKEN_O = "serve-experimenter", "serve-operator"
ROOT = Path(__file__).resolve().parents[2]


def _env(db: str, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SGM_")}
    return {
        **env,
        "SGM_DATABASE_URL": db,
        "SGM_EXPERIMENTER_TOKEN": TOKEN_E,
        "SGM_OPERATOR_TOKEN": TOKEN_O,
        "SGM_VISER_PORT": "0",
        "SGM_REQUIRE_CONSENT": "0",  # trials start without a consent form here
        **extra,
    }


def _serve_cmd(port: int) -> list[str]:
    return [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]


class Server:
    """``sgm serve`` in a child process; its stdout lines arrive on a queue."""

    def __init__(self, db: str, port: int) -> None:
        self.port = port
        self.proc = subprocess.Popen(
            _serve_cmd(port),
            env=_env(db),
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.lines: Queue[str | None] = Queue()
        self.stderr: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        threading.Thread(target=self._read_err, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))
        self.lines.put(None)

    def _read_err(self) -> None:
        assert self.proc.stderr is not None
        self.stderr.extend(self.proc.stderr)

    def announced(self, timeout_s: float = 90.0) -> list[str]:
        """The lines up to the one the URLs end with (the operator's), once it serves."""
        out: list[str] = []
        while True:
            try:
                line = self.lines.get(timeout=timeout_s)
            except Empty:
                raise AssertionError(f"no URLs: {out} {''.join(self.stderr)[-2000:]}") from None
            if line is None:
                raise AssertionError(f"server ended: {out} {''.join(self.stderr)[-2000:]}")
            out.append(line)
            if "operator:" in line:
                return out

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=30)


@pytest.fixture
def server(tmp_path: Path) -> Iterator[Server]:
    s = Server(f"sqlite:///{tmp_path / 'data' / 'sgm.sqlite'}", free_port())
    yield s
    s.stop()


def test_a_second_server_on_the_same_data_refuses_and_touches_nothing(
    server: Server, tmp_path: Path
) -> None:
    lines = server.announced()
    url = f"http://127.0.0.1:{server.port}"
    # the experimenter's line opens the experimenter page, on the port as bound
    assert f"    experimenter: {url}/experimenter.html?token={TOKEN_E}" in lines
    assert f"    operator:     {url}/?token={TOKEN_O}" in lines
    headers = {"Authorization": f"Bearer {TOKEN_E}"}
    with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
        pid = c.post("/api/participants", json={"code": "D1", "expertise": "naive"}).json()["id"]
        s = c.post("/api/sessions", json={"participant_id": pid, "trials_per_paradigm": 1})
        trial = s.json()["schedule"][0]["id"]
        assert c.post(f"/api/trials/{trial}/start").json()["status"] == "running"

        db = f"sqlite:///{tmp_path / 'data' / 'sgm.sqlite'}"
        other = f"sqlite:///{tmp_path / 'other' / 'sgm.sqlite'}"
        # at once: the same data on a free port (and a typo in a token's name), and other data
        # on the first server's port
        same = subprocess.Popen(
            _serve_cmd(free_port()),
            env=_env(db, SGM_OPERATOR_TOKN="x"),
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        busy = subprocess.Popen(
            _serve_cmd(server.port),
            env=_env(other),
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        out, err = same.communicate(timeout=120)
        assert same.returncode == 2 and out == "", err
        *warnings, last = err.strip().splitlines()
        assert last.startswith("sgm serve: error: ") and "in use by another sgm serve" in last
        assert f"pid {server.proc.pid}" in last
        assert any("SGM_OPERATOR_TOKN" in w and "SGM_OPERATOR_TOKEN" in w for w in warnings)
        out, err = busy.communicate(timeout=120)
        assert busy.returncode == 2 and out == "", err  # no token printed
        assert err.strip().splitlines() == [
            f"sgm serve: error: port {server.port} on 127.0.0.1 is taken by another program "
            "(another sgm serve?): stop it, or choose another port with --port"
        ]
        assert not (tmp_path / "other" / "sgm.sqlite").exists()  # it opened no database
        assert not (tmp_path / "other" / "sgm.sqlite.lock").exists()  # and left no lock file

        # the first server's trial runs on, and its experimenter can end it
        assert c.get(f"/api/trials/{trial}").json()["status"] == "running"
        r = c.post(f"/api/trials/{trial}/stop")
        assert r.status_code == 200 and r.json()["status"] == "stopped", r.text


def test_unknown_sgm_variables_are_named_with_the_nearest_setting() -> None:
    env = {
        "SGM_EXPERIMENTER_TOKN": "x",  # a typo
        "SGM_FROBNICATE": "1",  # nothing near
        "SGM_PORT": "1",  # real settings, any case
        "sgm_viser_port": "0",
        "DATABASE_URL": "sqlite://",
        "SGM_ACCEL": "0",  # read by the compiled core, not the settings
        "HOME": "/",
    }
    assert unknown_env(env) == [
        "SGM_EXPERIMENTER_TOKN is not a setting and is ignored "
        "(did you mean SGM_EXPERIMENTER_TOKEN?)",
        "SGM_FROBNICATE is not a setting and is ignored",
    ]


def test_health_gives_the_port_viser_bound_when_the_asked_one_is_busy(
    live_server_factory,  # type: ignore[no-untyped-def]
) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        busy = int(taken.getsockname()[1])
        srv = live_server_factory(viser_port=busy)
        got = httpx.get(f"{srv.url}/api/health").json()["viser_port"]
        assert got == srv.app.state.scene_view.server.get_port()
        assert got != busy  # viser moved on, and says where
        with socket.create_connection(("127.0.0.1", got), timeout=10):
            pass


def test_urls_for_a_wildcard_bind_name_a_reachable_host() -> None:
    from app.api.auth import console_urls, reachable_host
    from app.config import Settings

    s = Settings(host="0.0.0.0", experimenter_token="e", operator_token="o")
    host = reachable_host("0.0.0.0")
    assert host not in ("0.0.0.0", "") and reachable_host("::") == host
    assert console_urls(s, port=8123) == {
        "experimenter": f"http://{host}:8123/experimenter.html?token=e",
        "operator": f"http://{host}:8123/?token=o",
    }
    assert reachable_host("::1") == "[::1]" and reachable_host("10.1.2.3") == "10.1.2.3"
