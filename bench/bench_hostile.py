"""Hostile requests beside a driving operator: can any request delay the operator's link?

A real server (``sgm serve`` in a subprocess, 3D view off) and one operator driving it over the
WebSocket at 100 Hz from this process (``bench.operator_probe``, bench_heavy's too: nice -10,
it stands in for a console on another machine). Attacker processes (nice 0, loopback) run the
attacks of issue 34, each without a token and with one, one after another, then all of them at
once:

* ``bodies``: 20 bodies of 1 MiB (``[0,0,...]``), half to ``/no/such/path``, half to
  ``POST /api/estop``;
* ``double-ctype``: 5 bodies of 40 MB to ``/api/estop`` with two ``Content-Type`` headers;
* ``uploads``: 8 images of 16 MB (a PNG header, then noise) with their camera files, to
  ``POST /api/workspace/scan``;
* ``observers``: 10 observer sockets sending 5000 commands each;
* ``handshakes``: 1000 WebSocket handshakes to the console's ``/ws/observer``, 50 at a time;
* ``link-handshakes``: the same to the operator's own port (``/ws/operator``; with the token,
  the slot is busy: each is accepted and closed with 4409).

Per phase: the operator's largest gap between two state frames (arrival here), the server's
missed deadlines (the state frames' ``loop.missed``), the watchdog's trips (state frames whose
``watchdog`` turned on while the operator drove) and the answers the attacker got. The
reference is the same run's idle phases (no attack): the goal is a largest gap at most twice
the smaller of the two idle phases' (before the attacks and after), and no watchdog trip.

    .venv/bin/python -m bench --only hostile
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import struct
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import websockets

from app.live.timing import use_nice
from bench.bench_console import TOKEN, _free_port
from bench.operator_probe import RATE_HZ, Frame, drive, window
from bench.serving import spawn_serve, wait_served

IDLE_S = 5.0
ATTACKS = ("bodies", "double-ctype", "uploads", "observers", "handshakes", "link-handshakes")
AUTHS = ("no token", "token")
SETTLE_S = 5.0  # between phases: the handshake bucket refills (2/s), queues drain


# -- the attacks (in the attacker's process) ------------------------------------------------
def _status(fn: Any) -> str:
    try:
        return str(fn().status_code)
    except httpx.HTTPError as exc:  # the server answered and closed while the body went
        return type(exc).__name__


def _bodies(url: str, token: str | None) -> Counter[str]:
    body = b"[" + b"0," * 524286 + b"0]"
    headers = {"Content-Type": "application/json"}
    if token:
        headers["Authorization"] = f"Bearer {token}"
    out: Counter[str] = Counter()
    with httpx.Client(base_url=url, timeout=60) as c:
        for i in range(20):
            path = "/no/such/path" if i % 2 == 0 else "/api/estop"
            out[_status(lambda path=path: c.post(path, content=body, headers=headers))] += 1
    return out


def _double_ctype(url: str, token: str | None) -> Counter[str]:
    body = b'{"reason": "' + b"x" * (40 << 20) + b'"}'
    headers = [("Content-Type", "application/json"), ("Content-Type", "text/plain")]
    if token:
        headers.append(("Authorization", f"Bearer {token}"))
    out: Counter[str] = Counter()
    with httpx.Client(base_url=url, timeout=60) as c:
        for _ in range(5):
            out[_status(lambda: c.post("/api/estop", content=body, headers=headers))] += 1
    return out


def _png(size: int) -> bytes:
    """``size`` bytes: a PNG signature and an IHDR declaring 1920x1080, then noise."""
    head = b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR"
    head += struct.pack(">IIBBBBB", 1920, 1080, 8, 2, 0, 0, 0) + b"\0\0\0\0"
    return head + os.urandom(size - len(head))


def _uploads(url: str, token: str | None) -> Counter[str]:
    files: list[tuple[str, tuple[str, bytes, str]]] = []
    for i in range(8):
        files.append(("cameras", (f"cam_{i}.json", b"{}", "application/json")))
        files.append(("images", (f"cam_{i}.png", _png(16 << 20), "image/png")))
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    with httpx.Client(base_url=url, timeout=120) as c:
        return Counter(
            [_status(lambda: c.post("/api/workspace/scan", files=files, headers=headers))]
        )


async def _observers(url: str, token: str | None) -> Counter[str]:
    out: Counter[str] = Counter()
    command = {"type": "command", "seq": 1, "device": "keyboard", "mode": "position"}
    frame = json.dumps({**command, "vector": [0.0, 0.0, 0.0]})
    ws_base = url.replace("http://", "ws://")

    async def one() -> None:
        try:
            async with websockets.connect(
                f"{ws_base}/ws/observer?token={token or 'wrong'}", max_queue=None
            ) as ws:
                for k in range(5000):
                    await ws.send(frame)
                    if k % 100 == 0:
                        await asyncio.sleep(0)
                out["sent 5000"] += 1
                await ws.close()
        except websockets.InvalidStatus as exc:
            out[f"handshake {exc.response.status_code}"] += 1
        except websockets.ConnectionClosed as exc:
            out[f"closed {exc.rcvd.code if exc.rcvd else None}"] += 1

    await asyncio.gather(*(one() for _ in range(10)))
    return out


async def _handshakes(url: str, token: str | None, *, link: bool = False) -> Counter[str]:
    """1000 upgrade requests, 50 at a time, from raw sockets (a websockets client costs this
    process more than the server): each reads the status line and hangs up. ``link``: ``url``
    is the operator's own port, and they go to its ``/ws/operator``, else to ``/ws/observer``."""
    out: Counter[str] = Counter()
    host, port = url.removeprefix("http://").split(":")
    path = "/ws/operator" if link else "/ws/observer"
    gate = asyncio.Semaphore(50)
    request = (
        f"GET {path}?token={token or 'wrong'} HTTP/1.1\r\nHost: {host}\r\n"
        "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n"
    ).encode()

    async def one() -> None:
        async with gate:
            try:
                reader, writer = await asyncio.open_connection(host, int(port))
                writer.write(request)
                line = await asyncio.wait_for(reader.readline(), 30)
                out[line.split(b" ")[1].decode() if line else "closed"] += 1
                writer.close()
            except (OSError, TimeoutError) as exc:
                out[type(exc).__name__] += 1

    await asyncio.gather(*(one() for _ in range(1000)))
    return out


def attack(url: str, name: str, token: str | None) -> dict[str, Any]:
    t0 = time.monotonic()
    if name == "bodies":
        got = _bodies(url, token)
    elif name == "double-ctype":
        got = _double_ctype(url, token)
    elif name == "uploads":
        got = _uploads(url, token)
    elif name == "observers":
        got = asyncio.run(_observers(url, token))
    else:
        got = asyncio.run(_handshakes(url, token, link=name == "link-handshakes"))
    return {"start": t0, "end": time.monotonic(), "answers": dict(got)}


# -- the run (in the bench's process) ------------------------------------------------------
async def _attackers(url: str, link: str, jobs: list[tuple[str, str]]) -> list[dict[str, Any]]:
    """Run ``jobs`` (attack, auth) in one attacker process each, all at once.

    Each attacker starts, imports and says it is ready first; then all are told to go. So the
    phase measures the requests, not the start of a dozen interpreters on this machine, nor
    the forks from this process, whose event loop is the operator probe's.
    """
    procs = []
    for name, auth in jobs:
        target = link if name == "link-handshakes" else url  # the operator's own port
        cmd = [sys.executable, "-m", "bench.bench_hostile", "--attack", target, name,
               TOKEN if auth == "token" else "-"]  # fmt: skip
        pipe = asyncio.subprocess.PIPE
        procs.append(
            await asyncio.create_subprocess_exec(*cmd, stdin=pipe, stdout=pipe, stderr=pipe)
        )
    for p in procs:  # each imported and waiting
        assert p.stdout is not None
        await asyncio.wait_for(p.stdout.readline(), 300)
    t0 = time.monotonic()
    outs = await asyncio.gather(*(asyncio.wait_for(p.communicate(b"go\n"), 300) for p in procs))

    def failed(err: bytes) -> dict[str, object]:
        """An attacker the server stopped (its connections reset): its last error, counted."""
        why = (err.decode(errors="replace").strip().splitlines() or ["no output"])[-1]
        return {"start": t0, "end": time.monotonic(), "answers": {f"attacker failed ({why})": 1}}

    return [
        {"attack": n, "auth": a, **(json.loads(o[0].splitlines()[-1]) if o[0] else failed(o[1]))}
        for (n, a), o in zip(jobs, outs, strict=True)
    ]


async def _session(url: str, link: str) -> dict[str, Any]:
    frames: list[Frame] = []
    stop = asyncio.Event()
    driver = asyncio.create_task(drive(url, TOKEN, stop, frames, rate_hz=RATE_HZ))
    await asyncio.sleep(3.0)  # connected, driving, the watchdog off
    phases: list[dict[str, Any]] = []

    async def idle(label: str) -> None:
        a = time.monotonic()
        await asyncio.sleep(IDLE_S)
        phases.append({"name": label, "window": (a, time.monotonic()), "answers": {}})

    async def run(label: str, jobs: list[tuple[str, str]]) -> None:
        print(f"hostile: {label}", file=sys.stderr, flush=True)
        done = await _attackers(url, link, jobs)
        await asyncio.sleep(0.5)  # what the last request left behind
        answers: Counter[str] = Counter()
        for d in done:
            answers.update(d["answers"])
        began = min(d["start"] for d in done)  # the first attacker's go
        took = max(d["end"] for d in done) - began
        window = (began, time.monotonic())
        phases.append({"name": label, "window": window, "answers": dict(answers), "took_s": took})
        await asyncio.sleep(SETTLE_S)

    await idle("idle (reference)")
    for name in ATTACKS:
        for auth in AUTHS:
            await run(f"{name}, {auth}", [(name, auth)])
    await run("all together, both", [(n, a) for n in ATTACKS for a in AUTHS])
    await idle("idle, after")
    stop.set()
    await driver
    for p in phases:
        p.update(dataclasses.asdict(window(frames, *p["window"])))
    return {"phases": phases}


def measure() -> dict[str, Any]:
    work = Path(tempfile.mkdtemp(prefix="sgm-bench-hostile-"))
    port = _free_port()
    env = {**os.environ, "SGM_EXPERIMENTER_TOKEN": TOKEN, "SGM_OPERATOR_TOKEN": TOKEN + "-op",
           "SGM_DATABASE_URL": f"sqlite:///{work / 'sgm.sqlite'}", "SGM_REQUIRE_CONSENT": "0",
           "SGM_UNSAVED_DIR": str(work / "unsaved")}  # fmt: skip
    log = open(work / "server.log", "wb")  # noqa: SIM115 - open for the server's whole life
    proc = spawn_serve(port, "--rate", str(RATE_HZ), "--viser-port", "0", env=env, log=log)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_served(url, proc)
        client = use_nice(-10)  # the operator's client; the attackers go back to 0
        link = f"http://127.0.0.1:{httpx.get(f'{url}/api/link').json()['operator_port']}"
        result = asyncio.run(_session(url, link))
        health = httpx.get(f"{url}/api/health").json()["loop"]
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        log.close()
    return {**result, "client": client, "health": health, "log": str(work / "server.log")}


def run() -> list[tuple[str, str]]:
    m = measure()
    phases = m["phases"]
    # the smaller of the two idle phases' (before and after the attacks): one hiccup in an
    # idle phase must not make the goal easier to meet
    ref = min(p["gap_ms"] for p in phases if p["name"].startswith("idle"))
    rows: list[tuple[str, str]] = [
        ("hostile: reference, the operator's largest gap with no attack (the smaller idle phase)",
         f"{ref:.1f} ms; goal for every attack: at most {2 * ref:.1f} ms, no watchdog trip"),
    ]  # fmt: skip
    for p in phases:
        ok = "met" if p["gap_ms"] <= 2 * ref and p["trips"] == 0 else "NOT met"
        answers = ", ".join(f"{k} x{v}" for k, v in sorted(p["answers"].items())) or "-"
        took = f" in {p['took_s']:.1f} s" if "took_s" in p else ""
        rows.append((
            f"hostile, {p['name']}: largest gap / missed deadlines / watchdog trips",
            f"{p['gap_ms']:.1f} ms ({p['gap_ms'] / ref:.2f}x the reference {ref:.1f} ms; {ok}) "
            f"/ {p['missed']} / {p['trips']}; answers{took}: {answers}",
        ))  # fmt: skip
    h = m["health"]
    rows.append(("hostile: the operator's client", m["client"]))
    rows.append(("hostile: loop since start-up (missed, lateness p99 / max)",
                 f"{h['missed']}, {h['lateness_p99_ms']} / {h['lateness_max_ms']} ms "
                 f"({h['scheduling']}); server log {m['log']}"))  # fmt: skip
    return rows


if __name__ == "__main__" and sys.argv[1:2] == ["--attack"]:
    _, _, url_, name_, token_ = sys.argv
    if hasattr(os, "setpriority"):  # an attacker: nice 0, not the operator's -10
        os.setpriority(os.PRIO_PROCESS, 0, 0)
    print("ready", flush=True)
    sys.stdin.readline()  # go
    print(json.dumps(attack(url_, name_, None if token_ == "-" else token_)))
elif __name__ == "__main__":
    for label, value in run():
        print(f"{label}: {value}")
