"""Load run of the live console: one operator at 100 Hz plus 16 observers.

Measures, on a real uvicorn server in a subprocess (its own interpreter, so the clients do not
share its GIL), the command-to-acknowledgement latency (a command's ``seq`` sent until the
first state frame whose ``seq_ack`` reaches it), the lateness of every tick during the load
(each state frame carries its tick's) and the deadlines missed during it.

Beside it run reference probes, like cyclictest: one process pinned to each CPU that sleeps to
the same deadlines under the same real-time scheduler (one priority lower), with no server.
Their stalls are the machine's (on a VM, the hypervisor's); a missed deadline of the server that
falls in one is counted apart.

    .venv/bin/python -m bench.bench_console [seconds]
"""

from __future__ import annotations

import asyncio
import json
import os
import random
import socket
import subprocess
import sys
import time
from typing import Any

import httpx

from app.client import ConsoleClient
from app.config import Settings
from app.live.timing import Deadlines, percentile, use_realtime
from bench.serving import spawn_serve

TOKEN = "bench-token"
# a probe woken this late was stalled: its p99 is about 0.1 ms, and a stall of a CPU that ends
# between two of its deadlines shows only as the part that ran past the next one
STALL_S = 0.002


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


async def _load(url: str, *, seconds: float, observers: int, rate_hz: float) -> dict[str, Any]:
    sent: dict[int, float] = {}  # seq -> when it was sent (time.monotonic: the server's clock)
    latencies: list[float] = []
    delivery: list[float] = []  # the acking tick's start until the frame is parsed here (ms)
    lateness: dict[int, float] = {}  # tick -> its lateness (ms), from the operator's stream
    # (start, end, deadlines skipped) of each stall that skipped deadlines
    misses: list[tuple[float, float, int]] = []
    last_missed: list[int] = []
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
                    missed = msg["loop"]["missed"]
                    if last_missed and missed > last_missed[-1]:
                        t = msg["server_t"]
                        n = missed - last_missed[-1]
                        misses.append((t - (n + 1) / rate_hz, t, n))
                    last_missed.append(missed)
                if msg["seq_ack"] is None:
                    continue
                now = time.monotonic()  # CLOCK_MONOTONIC, as the server's server_t
                if msg["seq_ack"] > acked:
                    delivery.append((now - msg["server_t"]) * 1e3)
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
        rng = random.Random(0)
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < seconds:
            # one command per period, each at a random point of it: a device's clock does not
            # line up with the server's, so every phase is measured, not one lucky or unlucky
            await asyncio.sleep(max(0.0, t0 + (k + rng.random()) * period - time.monotonic()))
            sent[op.seq + 1] = time.monotonic()
            await op.command((0.01, 0.0, 0.0), device="haptic")
            k += 1
            await asyncio.sleep(max(0.0, t0 + k * period - time.monotonic()))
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
        "misses": misses,
        "missed_load": float(last_missed[-1] - last_missed[0]) if last_missed else float("nan"),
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
    view_port = str(_free_port() if viser else 0)
    proc = spawn_serve(port, "--rate", str(rate_hz), "--viser-port", view_port, env=env)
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
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [None]
        probe = [sys.executable, "-m", "bench.bench_console", "--probe", str(seconds + 2.0)]
        probes = [
            subprocess.Popen(
                [*probe, str(rate_hz), "-" if cpu is None else str(cpu)],
                stdout=subprocess.PIPE,
                text=True,
                env=env,
            )
            for cpu in cpus
        ]
        result = asyncio.run(_load(url, seconds=seconds, observers=0, rate_hz=rate_hz))
        loop = httpx.get(f"{url}/api/health").json()["loop"]
        if watchers is not None:
            out, _ = watchers.communicate(timeout=30)
            result["observer_fps"] = float(out.strip() or "nan")
        refs = [json.loads(p.communicate(timeout=30)[0]) for p in probes]
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    stalls = [(a, b) for ref in refs for a, b in ref["stalls"]]
    shared = sum(n for s, e, n in result.pop("misses") if any(a < e and s < b for a, b in stalls))
    return {
        **result,
        "missed": result["missed_load"],
        "missed_since_start": float(loop["missed"]),
        "missed_with_machine": float(shared),
        "probes": refs,
        "achieved_hz": loop["achieved_hz"] or float("nan"),
        "scheduling": loop["scheduling"],
        "wake_latency": loop["cpu_wake_latency"],
        "period_ms": 1000.0 / rate_hz,
    }


def run(seconds: float | None = None, *, quick: bool = False) -> list[tuple[str, str]]:
    """The figures; ``seconds`` of load (``SGM_BENCH_SECONDS``, 30; ``quick``: 3)."""
    default = 3.0 if quick else float(os.environ.get("SGM_BENCH_SECONDS", "30"))
    secs = seconds if seconds is not None else default
    m = measure(seconds=secs)
    head = f"console load ({secs:g} s, 1 operator @100 Hz + 16 observers @100 Hz, viser on)"
    return [
        (f"{head}: command->ack latency p50 / p99 / max, commands at random phases",
         f"{m['p50']:.2f} / {m['p99']:.2f} / {m['max']:.2f} ms "
         f"(target p99 < {m['period_ms'] + 2:.0f} ms; "
         f"{m['acked']:.0f} of {m['commands']:.0f} acked)"),
        ("console load: of which the acking tick's start to the client, p50 / p99",
         f"{m['delivery_p50']:.2f} / {m['delivery_p99']:.2f} ms (the rest waits for the tick)"),
        ("console load: tick lateness p50 / p99 / max, every tick of the load",
         f"{m['lat_p50']:.3f} / {m['lat_p99']:.3f} / {m['lat_max']:.3f} ms (target p99 < 1 ms; "
         f"{m['ticks_seen']:.0f} ticks)"),
        ("console load: missed deadlines during the load",
         f"{m['missed']:.0f} (target 0; {m['missed_with_machine']:.0f} of them while the "
         f"reference probes stalled too; {m['missed_since_start']:.0f} since start-up)"),
        *((f"machine reference, CPU {pr['cpu']}: a sleeping probe process, no server: "
           f"lateness p50 / p99 / max, stalls > {STALL_S * 1e3:g} ms",
           f"{pr['p50']:.3f} / {pr['p99']:.3f} / {pr['max']:.3f} ms, {len(pr['stalls'])} "
           f"({pr['scheduling']})") for pr in m["probes"]),
        ("console load: loop rate / observer frames per s / loop scheduling / CPU wake-up",
         f"{m['achieved_hz']:.2f} Hz / {m['observer_fps']:.1f} / {m['scheduling']} / "
         f"{m['wake_latency']}"),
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


def _probe(seconds: float, rate_hz: float, cpu: int | None) -> dict[str, Any]:
    """What the machine alone does to a periodic real-time thread, as cyclictest measures it:
    absolute deadlines, plain sleeps, pinned to ``cpu``, one priority below the control loop
    (so it never delays the loop it stands beside), no server and no GIL to share."""
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})
    scheduling = use_realtime(max(0, Settings().realtime_priority - 1))
    dl = Deadlines(rate_hz=rate_hz, window=1 << 20)
    stalls: list[tuple[float, float]] = []
    end = time.monotonic() + seconds
    while (deadline := dl.deadline()) <= end:
        if (left := deadline - time.monotonic()) > 0:
            time.sleep(left)
        now = time.monotonic()
        if now - deadline > STALL_S:
            stalls.append((deadline, now))
        dl.arrived(now)
    lat = [x * 1e3 for x in dl.lateness]
    return {
        "cpu": cpu,
        "scheduling": scheduling,
        "p50": percentile(lat, 50),
        "p99": percentile(lat, 99),
        "max": max(lat, default=float("nan")),
        "stalls": stalls,
    }


if __name__ == "__main__" and sys.argv[1:2] == ["--probe"]:
    _, _, secs_, hz_, cpu_ = sys.argv
    print(json.dumps(_probe(float(secs_), float(hz_), int(cpu_) if cpu_ != "-" else None)))
elif __name__ == "__main__" and sys.argv[1:2] == ["--observe"]:
    _, _, url_, n_, secs_, hz_ = sys.argv
    print(asyncio.run(_observe_only(url_, int(n_), float(secs_), float(hz_))))
elif __name__ == "__main__":
    for label, value in run(float(sys.argv[1]) if len(sys.argv) > 1 else None):
        print(f"{label}: {value}")
