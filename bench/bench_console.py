"""Load run of the live console: one operator at 100 Hz plus 16 observers.

Measures, on a real uvicorn server in a subprocess (its own interpreter, so the clients do not
share its GIL), the command-to-acknowledgement latency (a command's ``seq`` sent until the
first state frame whose ``seq_ack`` reaches it), the lateness of every tick during the load
(each state frame carries its tick's) and the missed deadlines (``/api/health``'s count, before
and after).

    .venv/bin/python -m bench.bench_console [seconds]
"""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import sys
import time
from typing import Any

import httpx

from app.api.timing import percentile
from app.client import ConsoleClient

TOKEN = "bench-token"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


async def _load(url: str, *, seconds: float, observers: int, rate_hz: float) -> dict[str, float]:
    sent: dict[int, float] = {}
    latencies: list[float] = []
    delivery: list[float] = []  # the acking tick's start until the frame is parsed here (ms)
    lateness: dict[int, float] = {}  # tick -> its lateness (ms), from the operator's stream
    frames = [0] * observers
    stop = asyncio.Event()

    async def observe(i: int) -> None:
        async with ConsoleClient(url, TOKEN, role="observer", hz=rate_hz) as o:
            assert o.ws is not None
            while not stop.is_set():
                await o.ws.recv()  # not parsed: the observers must not slow the operator
                frames[i] += 1

    measuring = False
    async with ConsoleClient(url, TOKEN) as op:

        async def receive() -> None:
            acked = 0
            while not stop.is_set():
                msg = await op.recv(timeout=5)
                if msg.get("type") != "state":
                    continue
                if measuring:
                    lateness[msg["tick"]] = msg["loop"]["lateness_ms"]
                if msg["seq_ack"] is None:
                    continue
                now = time.perf_counter()
                if msg["seq_ack"] > acked:  # same clock as the server's (CLOCK_MONOTONIC)
                    delivery.append((time.monotonic() - msg["server_t"]) * 1e3)
                for seq in range(acked + 1, msg["seq_ack"] + 1):
                    t = sent.pop(seq, None)
                    if t is not None:
                        latencies.append((now - t) * 1e3)
                acked = max(acked, msg["seq_ack"])

        tasks = [asyncio.create_task(receive())]
        if observers:
            tasks += [asyncio.create_task(observe(i)) for i in range(observers)]
        await asyncio.sleep(1.0)  # everyone connected
        latencies.clear()
        delivery.clear()
        measuring = True
        period = 1.0 / rate_hz
        t0 = time.perf_counter()
        k = 0
        while time.perf_counter() - t0 < seconds:
            sent[op.seq + 1] = time.perf_counter()
            await op.command((0.01, 0.0, 0.0), device="haptic")
            k += 1
            await asyncio.sleep(max(0.0, t0 + k * period - time.perf_counter()))
        await asyncio.sleep(0.2)
        measuring = False
        stop.set()
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    return {
        "commands": float(k),
        "acked": float(len(latencies)),
        "p50": percentile(latencies, 50),
        "p99": percentile(latencies, 99),
        "max": max(latencies) if latencies else float("nan"),
        "delivery_p50": percentile(delivery, 50),
        "delivery_p99": percentile(delivery, 99),
        "observer_fps": sum(frames) / max(1, observers) / (seconds + 1.2),
        "ticks_seen": float(len(lateness)),
        "lat_p50": percentile(list(lateness.values()), 50),
        "lat_p99": percentile(list(lateness.values()), 99),
        "lat_max": max(lateness.values(), default=float("nan")),
    }


def measure(*, seconds: float = 30.0, observers: int = 16, rate_hz: float = 100.0,
            viser: bool = True) -> dict[str, Any]:  # fmt: skip
    port = _free_port()
    env = {
        **os.environ,
        "SGM_EXPERIMENTER_TOKEN": TOKEN,
        "SGM_OPERATOR_TOKEN": TOKEN + "-op",
        "SGM_DATABASE_URL": "sqlite:///:memory:",
    }
    cmd = [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--rate", str(rate_hz),
           "--viser-port", str(_free_port() if viser else 0)]  # fmt: skip
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    watchers: subprocess.Popen[str] | None = None
    try:
        for _ in range(300):
            try:
                httpx.get(f"{url}/api/health", timeout=0.5)
                break
            except httpx.HTTPError:
                time.sleep(0.05)
        if observers:  # in their own interpreter, so they do not delay the operator's client
            watchers = subprocess.Popen(
                [sys.executable, "-m", "bench.bench_console", "--observe", url, str(observers),
                 str(seconds + 1.5), str(rate_hz)],
                stdout=subprocess.PIPE, text=True,
            )  # fmt: skip
        before = httpx.get(f"{url}/api/health").json()["loop"]
        result = asyncio.run(_load(url, seconds=seconds, observers=0, rate_hz=rate_hz))
        loop = httpx.get(f"{url}/api/health").json()["loop"]
        if watchers is not None:
            out, _ = watchers.communicate(timeout=30)
            result["observer_fps"] = float(out.strip() or "nan")
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    return {
        **result,
        "missed": float(loop["missed"] - before["missed"]),
        "achieved_hz": loop["achieved_hz"] or float("nan"),
        "scheduling": loop["scheduling"],
        "period_ms": 1000.0 / rate_hz,
    }


def run(seconds: float | None = None) -> list[tuple[str, str]]:
    secs = seconds if seconds is not None else float(os.environ.get("SGM_BENCH_SECONDS", "30"))
    m = measure(seconds=secs)
    head = f"console load ({secs:g} s, 1 operator @100 Hz + 16 observers @100 Hz, viser on)"
    return [
        (f"{head}: command->ack latency p50 / p99 / max",
         f"{m['p50']:.2f} / {m['p99']:.2f} / {m['max']:.2f} ms "
         f"(target p99 < {m['period_ms'] + 2:.0f} ms; "
         f"{m['acked']:.0f} of {m['commands']:.0f} acked)"),
        ("console load: of which the acking tick's start to the client, p50 / p99",
         f"{m['delivery_p50']:.2f} / {m['delivery_p99']:.2f} ms (the rest waits for the tick)"),
        ("console load: tick lateness p50 / p99 / max, every tick of the load",
         f"{m['lat_p50']:.3f} / {m['lat_p99']:.3f} / {m['lat_max']:.3f} ms (target p99 < 1 ms; "
         f"{m['ticks_seen']:.0f} ticks)"),
        ("console load: missed deadlines during the load", f"{m['missed']:.0f} (target 0)"),
        ("console load: loop rate / observer frames per s / loop scheduling",
         f"{m['achieved_hz']:.2f} Hz / {m['observer_fps']:.1f} / {m['scheduling']}"),
    ]  # fmt: skip


async def _observe_only(url: str, n: int, seconds: float, rate_hz: float) -> float:
    frames = [0] * n

    async def one(i: int) -> None:
        async with ConsoleClient(url, TOKEN, role="observer", hz=rate_hz) as o:
            assert o.ws is not None
            while True:
                await o.ws.recv()
                frames[i] += 1

    tasks = [asyncio.create_task(one(i)) for i in range(n)]
    await asyncio.sleep(seconds)
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    return sum(frames) / n / seconds


if __name__ == "__main__" and sys.argv[1:2] == ["--observe"]:
    _, _, url_, n_, secs_, hz_ = sys.argv
    print(asyncio.run(_observe_only(url_, int(n_), float(secs_), float(hz_))))
elif __name__ == "__main__":
    for label, value in run(float(sys.argv[1]) if len(sys.argv) > 1 else None):
        print(f"{label}: {value}")
