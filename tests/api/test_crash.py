"""SIGKILL the server mid-trial: at most the last second of samples is lost, and on restart the
trial is ``interrupted`` with what it recorded kept."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from ports import free_port

from app.client import ConsoleClient, view_from_state
from app.core.scene import Scene
from app.episode.samples import from_csv
from app.operators.human import PROFILES, SimulatedOperator

TOKEN_E, TOKEN_O = "crash-experimenter", "crash-operator"


def _serve(db: str, port: int, log: Path) -> subprocess.Popen[bytes]:
    env = {
        **os.environ,
        "SGM_DATABASE_URL": db,
        "SGM_EXPERIMENTER_TOKEN": TOKEN_E,
        "SGM_OPERATOR_TOKEN": TOKEN_O,
        "SGM_VISER_PORT": "0",
        "SGM_REQUIRE_CONSENT": "0",  # this test is about the recording, not the consent form
        # and not the build worker (tests/api/test_offload.py): a nice-19 worker spawned beside
        # the other test workers took over 10 s to import the app in a CI run (ReadTimeout)
        "SGM_WORK_PROCESSES": "0",
    }
    cmd = [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    proc = subprocess.Popen(cmd, env=env, stdout=log.open("ab"), stderr=subprocess.STDOUT)
    for _ in range(300):
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).status_code == 200:
                return proc
        except httpx.TransportError:
            pass
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(f"server did not start: {log.read_text()[-2000:]}")


@pytest.mark.slow
async def test_sigkill_mid_trial_loses_at_most_a_second(tmp_path: Path) -> None:
    db = f"sqlite:///{tmp_path / 'crash.sqlite'}"
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    headers = {"Authorization": f"Bearer {TOKEN_E}"}
    proc = _serve(db, port, tmp_path / "server.log")
    try:
        with httpx.Client(base_url=url, headers=headers, timeout=10) as c:
            pid = c.post("/api/participants", json={"code": "K1", "expertise": "naive"}).json()[
                "id"
            ]
            s = c.post(
                "/api/sessions", json={"participant_id": pid, "trials_per_paradigm": 1}
            ).json()
            trial = s["schedule"][0]["id"]
            assert c.post(f"/api/trials/{trial}/start").json()["status"] == "running"
        last_t = -1.0
        async with ConsoleClient(url, TOKEN_O) as client:
            human = SimulatedOperator(
                PROFILES["naive"], scene=Scene.model_validate(client.welcome["scene"])
            )
            human.reset(seed=1)
            dt = 1.0 / float(client.welcome["rate_hz"])
            while last_t < 2.5:  # mid-trial: the naive operator needs far longer than this
                state = await client.recv_type("state", timeout=10.0)
                last_t = float(state["t"])
                cmd = human.act(view_from_state(state), dt)
                await client.command(cmd.vector, gripper=cmd.gripper, grasped=cmd.grasped)
            # the last state frame received before the kill: the server had reached this time
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
        assert not state["done"]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

    proc = _serve(db, port, tmp_path / "server.log")
    try:
        with httpx.Client(base_url=url, headers=headers, timeout=10) as c:
            t = c.get(f"/api/trials/{trial}").json()
            assert t["status"] == "interrupted"
            samples = from_csv(c.get(f"/api/trials/{trial}/samples.csv").text)
            assert samples and samples[0].t == 0.0
            lost = last_t - samples[-1].t
            assert lost <= 1.0, f"lost {lost:.3f} s of samples"
            assert t["metrics"]["execution_time_s"] == pytest.approx(samples[-1].t, rel=1e-9)
            # an interrupted trial does not block the next one
            nxt = s["schedule"][1]["id"]
            assert c.post(f"/api/trials/{nxt}/start").json()["status"] == "running"
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
