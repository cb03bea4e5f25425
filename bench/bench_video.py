"""Camera video: glass-to-glass age, frame rate and the server's CPU per stream, and what showing
the video costs the operator's link.

The server is ``sgm serve`` in its own process with its simulated camera (the default in
simulation: 640x360, 15 frames a second, 1000 kbit/s). Three measurements:

1. Receivers in this process (aiortc, decoding every frame): the server's CPU (its process'
   user + system time from /proc) and its control loop's missed deadlines and lateness p99
   (``/api/health``), first for a server without a camera (the reference), then with the
   camera rendering and no viewer, then with 1 and 2 streams; per stream is the difference
   divided by the streams. The age of each decoded
   frame is its stamp against ``time.monotonic`` (one machine, one clock): capture until
   decoded.
2. Debian's Chromium showing the console: the age of each shown frame as the page read it
   off its canvas at the frame's presentation (``requestVideoFrameCallback``) against the
   server's clock (the link's offset): glass to glass, less the display's own scan-out.
3. The held-key bench of ``bench_browser`` with the 3D view shown in software WebGL, first with
   the video shown, then, as the reference in the same run, with it hidden: the tip's path
   with the video should keep at least 90 % of the path without it (issue 37).

    .venv/bin/python -m bench --only video [--quick]     # 20 s per part (quick: 5 s)
"""

from __future__ import annotations

import asyncio
import math
import os
import time
from typing import Any

import httpx

from bench import machine
from bench.bench_browser import ARGS, CHROMIUM, OPERATOR, _hold, _percentile, _Server

WARM_S = 2.0  # a stream's first seconds (connection, first key frame) are not measured


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (all its threads)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def _receive(url: str, streams: int, seconds: float, ages: list[float]) -> list[int]:
    """``streams`` aiortc receivers of the camera for ``seconds``; each decoded frame's age
    into ``ages``; the frames each got."""
    from aiortc import RTCPeerConnection, RTCSessionDescription

    from app.video import stamp

    headers = {"Authorization": f"Bearer {OPERATOR}"}
    counts = [0] * streams
    pcs = []
    async with httpx.AsyncClient() as client:

        async def one(k: int) -> None:
            pc = RTCPeerConnection()
            pcs.append(pc)
            pc.addTransceiver("video", direction="recvonly")
            track: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
            pc.on("track", lambda t: track.done() or track.set_result(t))
            await pc.setLocalDescription(await pc.createOffer())
            body = {"camera": "scene", "sdp": pc.localDescription.sdp}
            r = await client.post(f"{url}/api/video/offer", json=body, headers=headers)
            r.raise_for_status()
            await pc.setRemoteDescription(RTCSessionDescription(**r.json()))
            t = await asyncio.wait_for(track, 30)
            start = time.monotonic() + WARM_S  # the first key frame's round trips left out
            end = start + seconds
            while (now := time.monotonic()) < end:
                frame = await asyncio.wait_for(t.recv(), 10)
                ms = stamp.read(frame.to_ndarray(format="rgb24"))
                if ms is not None and now >= start:
                    ages.append(stamp.age_ms(ms, time.monotonic()))
                    counts[k] += 1

        await asyncio.gather(*(one(k) for k in range(streams)))
    for pc in pcs:
        await pc.close()
    return counts


def _loop(server: _Server) -> tuple[int, float]:
    """The control loop's missed deadlines so far and its lateness p99 (ms), from /api/health."""
    loop = httpx.get(f"{server.url}/api/health", timeout=10).json()["loop"]
    return int(loop["missed"]), float(loop["lateness_p99_ms"] or math.nan)


def _idle(server: _Server, seconds: float) -> dict[str, float]:
    """CPU and the loop's timing over ``seconds`` with no viewer."""
    pid = server.proc.pid
    m0, _ = _loop(server)
    c0, t0 = _cpu_s(pid), time.monotonic()
    time.sleep(seconds)
    cpu = (_cpu_s(pid) - c0) / (time.monotonic() - t0)
    m1, p99 = _loop(server)
    return {"cpu": cpu, "missed": m1 - m0, "late_p99": p99}


def _no_camera(seconds: float) -> dict[str, float]:
    """The reference: the same server without any camera (``SGM_CAMERAS={}``)."""
    before = os.environ.get("SGM_CAMERAS")
    os.environ["SGM_CAMERAS"] = "{}"
    try:
        with _Server() as server:
            time.sleep(WARM_S)
            return _idle(server, seconds)
    finally:
        if before is None:
            os.environ.pop("SGM_CAMERAS")
        else:
            os.environ["SGM_CAMERAS"] = before


def _streams(server: _Server, seconds: float) -> dict[str, Any]:
    pid = server.proc.pid
    out: dict[str, Any] = {"idle": _idle(server, seconds)}
    for n in (1, 2):
        ages: list[float] = []
        m0, _ = _loop(server)
        c0, t0 = _cpu_s(pid), time.monotonic()
        counts = asyncio.run(_receive(server.url, n, seconds, ages))
        span = time.monotonic() - t0
        m1, p99 = _loop(server)
        out[n] = {
            "missed": m1 - m0,
            "late_p99": p99,
            "cpu": (_cpu_s(pid) - c0) / span,
            "fps": sum(counts) / n / seconds,
            "p50": _percentile(ages, 50),
            "p99": _percentile(ages, 99),
        }
    return out


def _browser(server: _Server, seconds: float) -> dict[str, Any]:
    """Glass to glass in Chromium, then the held key with the video shown and hidden."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 860})
            page.goto(f"{server.url}/?token={OPERATOR}")
            page.wait_for_function("window.sgm && window.sgm.role === 'operator'")
            page.frame_locator("#viser").locator("canvas").first.wait_for(timeout=60_000)
            page.wait_for_function("window.sgm.feed && window.sgm.feed.log.length > 5")
            page.click("#view-toggle")  # the 3D view hidden: the video alone in the page
            page.wait_for_timeout(WARM_S * 1000)
            n0 = page.evaluate("window.sgm.feed.log.length")
            t0 = time.monotonic()
            page.wait_for_timeout(seconds * 1000)
            alone = page.evaluate("window.sgm.feed.log")[n0:]
            alone_span = time.monotonic() - t0
            page.click("#view-toggle")  # and shown again, drawn in software WebGL
            page.frame_locator("#viser").locator("canvas").first.wait_for(timeout=60_000)
            page.wait_for_timeout(WARM_S * 1000)
            n0 = page.evaluate("window.sgm.feed.log.length")
            t0 = time.monotonic()
            shown = _hold(page, server, seconds)
            log = page.evaluate("window.sgm.feed.log")[n0:]
            span = time.monotonic() - t0
            ages = [a for _, _, a in log]
            page.click("#video-toggle")  # hide the video: the reference
            page.wait_for_function("window.sgm.feed === null")
            hidden = _hold(page, server, seconds)
        finally:
            browser.close()
    alone_ages = [a for _, _, a in alone]
    return {
        "alone_p50": _percentile(alone_ages, 50),
        "alone_p99": _percentile(alone_ages, 99),
        "alone_fps": len(alone) / alone_span,
        "p50": _percentile(ages, 50),
        "p99": _percentile(ages, 99),
        "fps": len(log) / span,
        "shown": shown,
        "hidden": hidden,
    }


def run(seconds: float | None = None, *, quick: bool = False) -> list[tuple[str, str]]:
    """The figures; ``seconds`` per part (``SGM_BENCH_SECONDS``, 20; ``quick``: 5)."""
    default = 5.0 if quick else float(os.environ.get("SGM_BENCH_SECONDS", "20"))
    secs = seconds if seconds is not None else default
    ref = machine.reference_s()
    rows: list[tuple[str, str]] = [("video: machine reference, this run", f"{ref:.3f} s")]
    ref_loop = _no_camera(secs)
    rows.append(
        (
            "video: reference, no camera: server CPU; loop missed deadlines, lateness p99",
            f"{ref_loop['cpu']:.0%} of a core; {ref_loop['missed']:.0f}, "
            f"{ref_loop['late_p99']:.2f} ms",
        )
    )
    with _Server() as server:
        m = _streams(server, secs)
        idle = m["idle"]["cpu"]
        rows.append(
            (
                "video: camera rendering, no viewer: server CPU; loop missed, lateness p99",
                f"{idle:.0%} of a core; {m['idle']['missed']:.0f}, {m['idle']['late_p99']:.2f} ms",
            )
        )
        for n in (1, 2):
            r = m[n]
            rows.append(
                (
                    f"video: {n} aiortc stream(s), capture until decoded p50 / p99; fps each",
                    f"{r['p50']:.0f} / {r['p99']:.0f} ms; {r['fps']:.1f} /s",
                )
            )
            rows.append(
                (
                    f"video: {n} stream(s), server CPU (per stream above no viewer); loop "
                    "missed, lateness p99",
                    f"{r['cpu']:.0%} ({(r['cpu'] - idle) / n:.0%} per stream); "
                    f"{r['missed']:.0f}, {r['late_p99']:.2f} ms",
                )
            )
        if not os.path.exists(CHROMIUM):
            rows.append(("video: browser parts", f"skipped: {CHROMIUM} is missing"))
            return rows
        b = _browser(server, secs)
    rows.append(
        (
            "video: Chromium, 3D view hidden, glass to glass (capture until presented) p50 / p99;"
            " fps shown",
            f"{b['alone_p50']:.0f} / {b['alone_p99']:.0f} ms; {b['alone_fps']:.1f} /s",
        )
    )
    rows.append(
        (
            "video: Chromium, 3D view shown (software WebGL), key held, glass to glass p50 / p99;"
            " fps shown",
            f"{b['p50']:.0f} / {b['p99']:.0f} ms; {b['fps']:.1f} /s",
        )
    )
    for name in ("shown", "hidden"):
        r = b[name]
        rows.append(
            (
                f"video: key held {secs:g} s, 3D view shown, video {name}: inter-arrival p99, "
                "watchdog, tip path",
                f"{r['p99']:.1f} ms, {r['watchdog']:.0f}, {r['path_mm']:.0f} mm",
            )
        )
    hidden = b["hidden"]["path_mm"]
    ratio = b["shown"]["path_mm"] / hidden if hidden else math.nan
    rows.append(("video: tip path with the video shown / hidden", f"{ratio:.1%} (target >= 90 %)"))
    return rows
