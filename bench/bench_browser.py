"""The operator's path in a real browser: Debian's Chromium (software WebGL) drives the console
with a key held, first with the 3D view shown, then, as the reference measured in the same run,
with the view hidden (its iframe emptied).

The server is ``sgm serve`` in its own process. A key is held the whole time, D and A in turn
every 2 s (so the tip stays in the workspace; the hand-over is one key up and the next down at
once). The figures come from the server's state stream, every tick (an observer at the full
rate): a command arrives in the period before the first tick whose ``seq_ack`` reaches its
``seq`` (so the inter-arrival is resolved to one period, 10 ms), a watchdog event is a tick
whose ``watchdog`` turns true, and the path is the simulated tip's. Per run: the inter-arrival
of commands p50 / p99 / max, the watchdog events during the hold, the tip's path length, and
the round trip and command rate the console's Link card showed. Issue 13 asks, for the view
shown: inter-arrival p99 <= 40 ms, no watchdog event, a path >= 90 % of the hidden view's.

    .venv/bin/python -m bench --only browser [--quick]     # 60 s per run (quick: 5 s)
    .venv/bin/python -m bench.bench_browser [seconds]
"""

from __future__ import annotations

import itertools
import json
import math
import os
import socket
import sys
import threading
import time
from typing import Any

import httpx
from websockets.sync.client import connect

from bench.serving import spawn_serve, wait_served

CHROMIUM = "/usr/bin/chromium"
ARGS = [  # as tests/browser/conftest.py: headless, no GPU (software WebGL)
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
EXPERIMENTER, OPERATOR = "bench-experimenter", "bench-operator"
SWITCH_S = 2.0  # the held key changes between D and A this often


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _percentile(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, math.ceil(q / 100 * len(s)) - 1))]


class _Server:
    """``sgm serve`` (simulator, 3D view on) in its own process, as an operator starts it, and
    an observer at the full state rate in a thread of this one: it records every tick's
    ``seq_ack``, watchdog flag and simulated tip (``tip_true``: the tracker's noise would add to
    a path length)."""

    def __init__(self, *, nice: int | None = None) -> None:
        self.port = _free_port()
        env = {**os.environ, "SGM_EXPERIMENTER_TOKEN": EXPERIMENTER, "SGM_OPERATOR_TOKEN": OPERATOR,
               "SGM_DATABASE_URL": "sqlite:///:memory:"}  # fmt: skip
        if nice is not None:
            env["SGM_SERVER_NICE"] = str(nice)
        self.proc = spawn_serve(self.port, "--viser-port", str(_free_port()), env=env)
        self.ticks: list[tuple[float, int | None, bool, tuple[float, ...]]] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._observe, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def __enter__(self) -> _Server:
        wait_served(self.url, self.proc)
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.proc.terminate()
        self.proc.wait(timeout=10)

    def _observe(self) -> None:
        url = f"ws://127.0.0.1:{self.port}/ws/observer?token={EXPERIMENTER}&hz=1000"
        with connect(url, compression=None, max_size=None) as ws:
            while not self.stop.is_set():
                try:
                    msg = json.loads(ws.recv(timeout=0.5))
                except TimeoutError:
                    continue
                if msg.get("type") == "state":
                    self.ticks.append(
                        (msg["server_t"], msg["seq_ack"], msg["watchdog"], tuple(msg["tip_true"]))
                    )

    def priority(self) -> str:
        health = httpx.get(f"{self.url}/api/health", timeout=5).json()
        return str(health["loop"].get("server_priority", "?"))

    def reset(self) -> None:
        headers = {"Authorization": f"Bearer {EXPERIMENTER}"}
        httpx.post(f"{self.url}/api/reset", json={}, headers=headers).raise_for_status()


def _figures(ticks: list[tuple[float, int | None, bool, tuple[float, ...]]]) -> dict[str, float]:
    """Arrivals at tick resolution (a command arrives in the period before the first tick that
    acknowledges it), watchdog events (false -> true) and the simulated tip's path."""
    arrivals: list[float] = []
    last: int | None = None
    watchdog, was = 0, False
    for t, ack, wd, _ in ticks:
        if ack is not None:
            if last is not None and ack > last:
                arrivals += [t] * (ack - last)
            last = ack if last is None else max(last, ack)
        watchdog += int(wd and not was)
        was = wd
    gaps = [(b - a) * 1e3 for a, b in itertools.pairwise(arrivals)]
    tips = [tip for *_, tip in ticks]
    path = sum(math.dist(p, q) for p, q in itertools.pairwise(tips))
    span = ticks[-1][0] - ticks[0][0] if len(ticks) > 1 else float("nan")
    return {
        "p50": _percentile(gaps, 50),
        "p99": _percentile(gaps, 99),
        "max": max(gaps, default=float("nan")),
        "commands": float(len(arrivals)),
        "rate": len(arrivals) / span if span else float("nan"),
        "watchdog": float(watchdog),
        "path_mm": path * 1e3,
    }


def _hold(page: Any, server: _Server, seconds: float) -> dict[str, float]:
    server.reset()
    page.wait_for_function("window.sgm.state && window.sgm.state.watchdog === false")
    page.wait_for_timeout(1000)  # settle after the reset
    keys = ["d", "a"]
    k = 0
    page.keyboard.down(keys[0])
    page.wait_for_function("window.sgm.link && window.sgm.link.rtt_ms !== null")
    time.sleep(0.5)  # the key's commands flow
    n0 = len(server.ticks)
    t0 = time.monotonic()
    rtts: list[float] = []
    rates: list[float] = []
    send_gaps: list[float] = []  # the worker's largest gap between two sends, each second
    while (now := time.monotonic()) - t0 < seconds:
        link = page.evaluate("window.sgm.link")
        if link and link.get("rtt_ms") is not None:
            rtts.append(link["rtt_ms"])
            rates.append(link["recv_hz"])
            send_gaps.append(link["send_gap_ms"] or 0.0)
        if now - t0 > (k + 1) * SWITCH_S:
            page.keyboard.up(keys[k % 2])
            k += 1
            page.keyboard.down(keys[k % 2])
        time.sleep(0.1)
    ticks = server.ticks[n0:]
    page.keyboard.up(keys[k % 2])
    return {
        **_figures(ticks),
        "rtt_p50": _percentile(rtts, 50),
        "rtt_max": max(rtts, default=float("nan")),
        "recv_hz": _percentile(rates, 50),
        "send_gap": max(send_gaps, default=float("nan")),
    }


def _session(seconds: float, *, nice: int | None, hide: bool) -> tuple[list[dict[str, float]], str]:
    """One server and one browser: the hold with the view shown, then (``hide``) hidden."""
    from playwright.sync_api import sync_playwright

    out: list[dict[str, float]] = []
    with _Server(nice=nice) as server, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 860})
            page.goto(f"{server.url}/?token={OPERATOR}")
            page.wait_for_function("window.sgm && window.sgm.role === 'operator'")
            page.frame_locator("#viser").locator("canvas").first.wait_for(timeout=60_000)
            page.wait_for_timeout(2000)  # the view has drawn its scene
            out.append(_hold(page, server, seconds))
            if hide:
                page.evaluate("() => { const v = document.getElementById('viser'); "
                              "v.src = 'about:blank'; v.hidden = true; }")  # fmt: skip
                out.append(_hold(page, server, seconds))
        finally:
            browser.close()
        return out, server.priority()


def measure(seconds: float = 60.0) -> dict[str, Any]:
    """The console as started (its threads ahead of the browser's when it may), the view
    shown then hidden; then, for what that priority buys, the view shown with the server's
    threads at the browser's priority (``SGM_SERVER_NICE=0``)."""
    (shown, hidden), priority = _session(seconds, nice=None, hide=True)
    (same,), _ = _session(seconds, nice=0, hide=False)
    return {"shown": shown, "hidden": hidden, "same_priority": same, "priority": priority}


def run(seconds: float | None = None, *, quick: bool = False) -> list[tuple[str, str]]:
    """The figures; ``seconds`` per run (``SGM_BENCH_SECONDS``, 60; ``quick``: 5)."""
    if not os.path.exists(CHROMIUM):
        return [("browser bench", f"skipped: {CHROMIUM} is missing (make system-deps)")]
    default = 5.0 if quick else float(os.environ.get("SGM_BENCH_SECONDS", "60"))
    secs = seconds if seconds is not None else default
    m = measure(secs)
    rows: list[tuple[str, str]] = []
    runs = (
        (f"3D view shown (server threads: {m['priority']})", m["shown"]),
        ("reference, view hidden", m["hidden"]),
        ("reference, view shown, server threads at the browser's priority", m["same_priority"]),
    )
    for name, r in runs:
        head = f"browser, key held {secs:g} s, {name}"
        rows += [
            (f"{head}: command inter-arrival at the server p50 / p99 / max",
             f"{r['p50']:.1f} / {r['p99']:.1f} / {r['max']:.1f} ms "
             f"({r['commands']:.0f} commands, {r['rate']:.1f} /s; target p99 <= 40 ms)"),
            (f"{head}: watchdog events / tip path",
             f"{r['watchdog']:.0f} (target 0) / {r['path_mm']:.0f} mm"),
            (f"{head}: Link card round trip p50 / max, commands in; worker's largest send gap",
             f"{r['rtt_p50']:.1f} / {r['rtt_max']:.1f} ms, {r['recv_hz']:.0f} /s; "
             f"{r['send_gap']:.0f} ms"),
        ]  # fmt: skip
    ratio = m["shown"]["path_mm"] / m["hidden"]["path_mm"] if m["hidden"]["path_mm"] else math.nan
    rows.append(("browser: tip path with the view shown / hidden", f"{ratio:.1%} (target >= 90 %)"))
    return rows


if __name__ == "__main__":
    for label, value in run(float(sys.argv[1]) if len(sys.argv) > 1 else None):
        print(f"{label}: {value}")
