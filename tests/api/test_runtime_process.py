"""``sgm serve``'s runtime process: the API process frozen outright (SIGSTOP) holds neither the
ticks nor the operator's link, and every sample of the frozen stretch is recorded once it thaws.

Frozen, the API runs no Python at all: nothing it could parse, upload or export can then reach
the operator, which is what issue 34 asks of every request, by construction. No timing is
checked: the operator's commands are acknowledged while the API cannot run, and the recording
has every tick (docs/architecture.md, "Two processes").
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from ports import free_port

from app.client import ConsoleClient
from app.episode.samples import from_csv

TOKEN_E, TOKEN_O = "split-experimenter", "split-operator"
FROZEN_TICKS = 100  # state frames received while the API process is stopped


def _serve(tmp_path: Path, port: int) -> subprocess.Popen[bytes]:
    env = {
        **os.environ,
        "SGM_DATABASE_URL": f"sqlite:///{tmp_path / 'split.sqlite'}",
        "SGM_UNSAVED_DIR": str(tmp_path / "unsaved"),
        "SGM_VIDEO_DIR": str(tmp_path / "video"),
        "SGM_EXPERIMENTER_TOKEN": TOKEN_E,
        "SGM_OPERATOR_TOKEN": TOKEN_O,
        "SGM_VISER_PORT": "0",
        "SGM_CAMERAS": "{}",
        "SGM_REQUIRE_CONSENT": "0",
        "SGM_WORK_PROCESSES": "0",
    }
    cmd = [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    log = (tmp_path / "server.log").open("ab")
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 180  # a hang guard: a loaded machine starts slowly
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).status_code == 200:
                return proc
        except httpx.TransportError:
            time.sleep(0.05)
    proc.kill()
    raise AssertionError((tmp_path / "server.log").read_text()[-2000:])


def _stop(proc: subprocess.Popen[bytes]) -> None:
    os.kill(proc.pid, signal.SIGCONT)
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@pytest.mark.slow
async def test_a_frozen_api_holds_no_tick_and_loses_no_sample(tmp_path: Path) -> None:
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = _serve(tmp_path, port)
    try:
        with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN_E}"}) as c:
            link = c.get("/api/link").json()["operator_port"]
            assert link not in (None, port)  # the operator's socket is served apart
            pid = c.post("/api/participants", json={"code": "F1", "expertise": "naive"}).json()
            s = c.post(
                "/api/sessions", json={"participant_id": pid["id"], "trials_per_paradigm": 1}
            ).json()
            trial = s["schedule"][0]["id"]
            assert c.post(f"/api/trials/{trial}/start").json()["status"] == "running"
            async with ConsoleClient(url, TOKEN_O) as client:  # follows the 307 to the link
                for _ in range(10):
                    await client.recv_type("state", timeout=30.0)
                    await client.command((0.0, 0.0, 0.0))
                os.kill(proc.pid, signal.SIGSTOP)  # the API runs nothing from here
                try:
                    seen: list[dict[str, object]] = []
                    while len(seen) < FROZEN_TICKS:
                        seq = await client.command((0.01, 0.0, 0.0))
                        seen.append(await client.recv_type("state", timeout=30.0))
                    while seen[-1]["seq_ack"] != seq:  # applied while the API is stopped
                        seen.append(await client.recv_type("state", timeout=30.0))
                    frozen_t = float(seen[-1]["t"])  # type: ignore[arg-type]
                finally:
                    os.kill(proc.pid, signal.SIGCONT)
                # the API thawed: the e-stop goes through it and the stream to the operator
                assert c.post("/api/estop", json={"reason": "test"}).json()["estop"] is True
                await client.wait_state(lambda st: st["estop"] is True, timeout=30.0)
                assert c.delete("/api/estop").status_code == 200
                await client.wait_state(lambda st: st["estop"] is False, timeout=30.0)
            assert c.post(f"/api/trials/{trial}/stop").json()["status"] == "stopped"
            samples = from_csv(c.get(f"/api/trials/{trial}/samples.csv").text)
    finally:
        _stop(proc)
    assert samples[0].t == 0.0
    assert samples[-1].t >= frozen_t  # the frozen stretch reached the recording
    period = 0.01
    steps = [round((b.t - a.t) / period) for a, b in itertools.pairwise(samples)]
    assert set(steps) == {1}, "a tick is missing from the recording"


@pytest.mark.slow
async def test_the_sockets_switch_asks_the_api_and_a_lost_runtime_says_so(tmp_path: Path) -> None:
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = _serve(tmp_path, port)
    try:
        with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN_E}"}) as c:
            # the experimenter's socket may switch: the runtime asks the API's study lock
            async with ConsoleClient(url, TOKEN_E) as client:
                await client.set_paradigm("msae")
                await client.wait_state(lambda st: st["paradigm"] == "msae", timeout=30)
            assert c.get("/api/paradigm").json()["name"] == "msae"
            # an observer, on the console's port in the API's process, follows the ticks
            async with ConsoleClient(url, TOKEN_E, role="observer") as watcher:
                first = await watcher.recv_type("state", timeout=30.0)
                later = await watcher.wait_state(
                    lambda st: st["tick"] > first["tick"] + 10, timeout=30.0
                )
                assert later["paradigm"] == "msae" and later["t"] > first["t"]
            events = c.get("/api/health").json()
            where = events["loop"]["runtime_process"]
            assert where["alive"] is True and where["pid"] != proc.pid
            os.kill(int(where["pid"]), signal.SIGKILL)  # the runtime's process is lost
            deadline = time.monotonic() + 60  # a hang guard
            while c.get("/api/health").json()["status"] != "stopped":
                assert time.monotonic() < deadline, "the API did not notice"
                time.sleep(0.05)
            r = c.post("/api/estop", json={"reason": "after the loss"})
            assert r.status_code == 503
            assert "restart sgm serve" in r.json()["detail"]
    finally:
        _stop(proc)
