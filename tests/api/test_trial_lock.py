"""Issue 34, item 2: work that changes a trial (a scan, a reset, a new scene, a new network)
holds off a trial start for its whole length, and a start holds off that work: nothing resets
the robot under a running trial, whatever the timing.

Each interleaving is made with events, not sleeps: the work (or the start) is stopped inside at
a known point (the scan job, the robot's reset, the network's setter) until the test lets go.
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import httpx
import pytest
from waiting import wait_until

from app.api.routes import workspace

if TYPE_CHECKING:
    from conftest import LiveServer

WAIT_S = 60.0  # a bound on each wait, never reached unless the server hangs


class Gate:
    """A point a server thread stops at: ``entered`` once it is there, on until ``release``."""

    def __init__(self) -> None:
        self.entered = threading.Event()
        self.release = threading.Event()

    def wrap(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        def held(*args: Any, **kwargs: Any) -> Any:
            self.entered.set()
            assert self.release.wait(WAIT_S), "the test never released the gate"
            return fn(*args, **kwargs)

        return held


@contextmanager
def client(server: LiveServer) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, headers=server.experimenter_headers, timeout=60) as c:
        yield c


def pending_trial(c: httpx.Client, code: str) -> int:
    pid = c.post("/api/participants", json={"code": code, "expertise": "naive"}).json()["id"]
    s = c.post(
        "/api/sessions",
        json={"participant_id": pid, "paradigms": ["msae"], "trials_per_paradigm": 1},
    ).json()
    trial: int = s["schedule"][0]["id"]
    return trial


def stop_after_ticks(server: LiveServer, c: httpx.Client, trial: int) -> None:
    """Stop ``trial`` once its first ticks ran (a stop before them leaves nothing to check)."""
    wait_until(lambda: server.runtime.state.t > 0.05, f"trial {trial}'s first ticks")
    c.post(f"/api/trials/{trial}/stop").raise_for_status()


def recorded_t(c: httpx.Client, trial: int) -> list[float]:
    rows = c.get(f"/api/trials/{trial}/samples.csv").text.splitlines()
    col = rows[0].split(",").index("t")
    return [float(r.split(",")[col]) for r in rows[1:]]


# (what, the request, where it is held: "scan" job, the robot's "reset", or "network")
WORKS = [
    ("a workspace scan", ("POST", "/api/workspace/scan/simulated?seed=7", None), "scan"),
    ("a reset", ("POST", "/api/reset", {}), "reset"),
    ("a new scene", ("PUT", "/api/scene", "scene"), "reset"),
    ("a network change", ("PUT", "/api/network", {"command_delay_ms": 5.0}), "network"),
]


def hold(server: LiveServer, where: str, gate: Gate, monkeypatch: pytest.MonkeyPatch) -> None:
    rt = server.runtime
    if where == "scan":
        monkeypatch.setattr(workspace, "scan_rig", gate.wrap(workspace.scan_rig))
    elif where == "reset":
        monkeypatch.setattr(rt.world, "reset", gate.wrap(rt.world.reset))
    else:
        monkeypatch.setattr(rt, "set_network", gate.wrap(rt.set_network))


def send(c: httpx.Client, request: tuple[str, str, object]) -> httpx.Response:
    method, path, body = request
    if body == "scene":
        body = c.get("/api/scene").json()
    return c.request(method, path, json=body)


@pytest.mark.parametrize(("what", "request_", "where"), WORKS, ids=[w[0] for w in WORKS])
def test_a_start_during_the_work_is_held_off_until_it_ends(
    live_server: LiveServer,
    monkeypatch: pytest.MonkeyPatch,
    what: str,
    request_: tuple[str, str, object],
    where: str,
) -> None:
    server, gate = live_server, Gate()
    with client(server) as c, ThreadPoolExecutor(1) as pool:
        trial = pending_trial(c, "L1")
        hold(server, where, gate, monkeypatch)
        work: Future[httpx.Response] = pool.submit(send, c, request_)
        assert gate.entered.wait(WAIT_S), f"{what} never reached its held point"
        r = c.post(f"/api/trials/{trial}/start")  # mid-work
        assert r.status_code == 409, r.text
        assert r.json()["detail"] == (
            f"{what} is under way; start trial {trial} once it has ended (nothing was changed)"
        )
        assert c.get(f"/api/trials/{trial}").json()["status"] == "pending"
        gate.release.set()
        done = work.result(WAIT_S)
        assert done.status_code == 200, done.text
        monkeypatch.undo()  # the next reset (the start's) runs free
        r = c.post(f"/api/trials/{trial}/start")  # the work is over: the start goes ahead
        assert r.status_code == 200 and r.json()["status"] == "running", r.text
        stop_after_ticks(server, c, trial)
        t = recorded_t(c, trial)
    assert t[0] == 0.0 and all(a < b for a, b in itertools.pairwise(t))  # one run, no reset


@pytest.mark.parametrize(("what", "request_", "where"), WORKS, ids=[w[0] for w in WORKS])
def test_the_work_during_a_start_is_refused_and_changes_nothing(
    live_server: LiveServer,
    monkeypatch: pytest.MonkeyPatch,
    what: str,
    request_: tuple[str, str, object],
    where: str,
) -> None:
    """The start is held inside its own reset (the hardware returning to its start pose): the
    work asked for meanwhile is a 409 at once, and the trial records from t = 0 untouched."""
    server, gate = live_server, Gate()
    rt = server.runtime
    with client(server) as c, ThreadPoolExecutor(1) as pool:
        trial = pending_trial(c, "L2")
        scene, network = c.get("/api/scene").json(), c.get("/api/network").json()
        monkeypatch.setattr(rt.world, "reset", gate.wrap(rt.world.reset))
        start: Future[httpx.Response] = pool.submit(c.post, f"/api/trials/{trial}/start")
        assert gate.entered.wait(WAIT_S), "the start never reached its reset"
        r = send(c, request_)  # the robot's reset is held, but this never gets to it
        assert r.status_code == 409, r.text
        assert r.json()["detail"] == (
            f"trial {trial} is running; {what} would change it mid-trial: "
            "stop or abort the trial first"
        )
        gate.release.set()
        r = start.result(WAIT_S)
        assert r.status_code == 200 and r.json()["status"] == "running", r.text
        stop_after_ticks(server, c, trial)
        assert c.get("/api/scene").json() == scene
        assert c.get("/api/network").json()["active"] == network["active"] is False
        t = recorded_t(c, trial)
    assert t[0] == 0.0 and all(a < b for a, b in itertools.pairwise(t))


def test_a_paradigm_switch_during_a_start_is_refused_and_the_trial_keeps_its_own(
    live_server: LiveServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A switch is checked and applied with starts held off (``StudyService.switch_paradigm``),
    so none lands on a trial a start has just set up: during the start's reset it is a 409 at
    once, and the trial runs under its own paradigm."""
    server, gate = live_server, Gate()
    rt = server.runtime
    with client(server) as c, ThreadPoolExecutor(1) as pool:
        trial = pending_trial(c, "L3")  # an msae trial, in a session without live switches
        assert c.put("/api/paradigm", json={"paradigm": "asme"}).status_code == 200  # no trial
        monkeypatch.setattr(rt.world, "reset", gate.wrap(rt.world.reset))
        start: Future[httpx.Response] = pool.submit(c.post, f"/api/trials/{trial}/start")
        assert gate.entered.wait(WAIT_S), "the start never reached its reset"
        r = c.put("/api/paradigm", json={"paradigm": "full-teleoperation"})
        assert r.status_code == 409, r.text
        assert r.json()["detail"].startswith(f"trial {trial} is starting under its own paradigm")
        gate.release.set()
        assert start.result(WAIT_S).json()["status"] == "running"
        assert c.get("/api/paradigm").json()["name"] == "msae"
        r = c.put("/api/paradigm", json={"paradigm": "full-teleoperation"})  # it runs now
        assert r.status_code == 409 and "running under its own paradigm" in r.json()["detail"]
        c.post(f"/api/trials/{trial}/stop").raise_for_status()
