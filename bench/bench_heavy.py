"""Heavy requests beside a driving operator: do they reach the state stream or the loop?

A real server (``sgm serve`` in a subprocess, 3D view on) on a SQLite file that holds a
recorded 10-minute trial: 60,000 samples at 100 Hz, t from 0 to 600 s (a simulated trial's
samples, repeated until they span 600 s, stored through app.lab.db as the recorder stores
them). One operator drives over the WebSocket at 100 Hz from this process
(``bench.operator_probe``, bench_hostile's too); observers watch from
another. A third process requests the trial's ``samples.csv`` and ``recording.mcap``, the
session's export, a replay load (``POST /api/trials/{id}/replay``, then back to live) and a
4-camera scan upload, first one after another, then all at once.

Per phase: the operator's largest gap between two state frames (arrival here), the server's
missed deadlines (from its state frames' ``loop.missed``) and, as the reference, the missed
deadlines of probe processes (one pinned to each CPU) that sleep to the same 100 Hz deadlines
with no server, as bench_console's: a miss both show is the machine's.

    .venv/bin/python -m bench.bench_heavy
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx

from app.config import Settings
from app.control.paradigms import PRESETS
from app.episode.samples import Sample
from app.episode.trial import run_trial
from app.lab.db import (
    Participant,
    StudySession,
    Trial,
    insert_samples,
    make_engine,
    session_factory,
    transaction,
)
from app.live.timing import Deadlines, use_nice, use_realtime
from bench.bench_console import TOKEN, _free_port
from bench.operator_probe import RATE_HZ, Frame, drive, inside, window
from bench.serving import spawn_serve, wait_served

TRIAL_S = 600.0
GAP_TARGET_MS = 50.0
REQUESTS = ("csv", "mcap", "export", "replay", "upload")


def ten_minutes(seconds: float = TRIAL_S, rate_hz: float = RATE_HZ) -> list[Sample]:
    """``seconds`` of samples at ``rate_hz``: a simulated trial's, repeated, times continued."""
    base = run_trial(PRESETS["assist-as-needed"], operator="naive", max_time_s=seconds).samples
    n = round(seconds * rate_hz)
    return [dataclasses.replace(base[k % len(base)], t=k / rate_hz) for k in range(n)]


def store(url: str, samples: list[Sample]) -> tuple[int, int]:
    """A participant, a session and its one completed trial holding ``samples``."""
    factory = session_factory(make_engine(url))
    with transaction(factory) as s:
        p = Participant(code="BENCH", expertise="naive")
        s.add(p)
        s.flush()
        ss = StudySession(
            participant_id=p.id,
            paradigms=json.dumps(["assist-as-needed"]),
            trials_per_paradigm=1,
            order="fixed",
            seed=0,
        )
        s.add(ss)
        s.flush()
        from app.core.scene import Scene

        t = Trial(
            session_id=ss.id, index=0, paradigm="assist-as-needed", status="completed",
            seed=0, scene=Scene().model_dump_json(), n_items=len(samples[0].items),
            started_at=datetime(2026, 1, 1), ended_at=datetime(2026, 1, 1, 0, 10),
        )  # fmt: skip
        s.add(t)
        s.flush()
        insert_samples(s, [(t.id, i, x) for i, x in enumerate(samples)])
        return ss.id, t.id


def _cameras(folder: Path) -> list[tuple[str, tuple[str, bytes, str]]]:
    from app.vision.cli import main as vision_main

    vision_main(["vision", "render-sim", str(folder), "--seed", "1"])
    cams = sorted(folder.glob("cam_?.json"))
    files = [("cameras", (c.name, c.read_bytes(), "application/json")) for c in cams]
    files += [("images", (c.stem + ".png", c.with_suffix(".png").read_bytes(), "image/png"))
              for c in cams]  # fmt: skip
    return files


def _fetch_one(c: httpx.Client, what: str, trial: int, session: int, files: Any) -> dict[str, Any]:
    t0 = time.monotonic()
    if what == "csv":
        r = c.get(f"/api/trials/{trial}/samples.csv")
    elif what == "mcap":
        r = c.get(f"/api/trials/{trial}/recording.mcap")
    elif what == "export":
        r = c.get(f"/api/sessions/{session}/export")
    elif what == "replay":
        r = c.post(f"/api/trials/{trial}/replay")
        c.delete("/api/replay")
    else:
        r = c.post("/api/workspace/scan", files=files)
    return {"what": what, "start": t0, "end": time.monotonic(), "status": r.status_code,
            "bytes": len(r.content)}  # fmt: skip


def _fetch(url: str, trial: int, session: int, folder: str, together: bool) -> list[dict[str, Any]]:
    files = _cameras(Path(folder))
    headers = {"Authorization": f"Bearer {TOKEN}"}
    with httpx.Client(base_url=url, headers=headers, timeout=600) as c:
        if not together:
            return [_fetch_one(c, w, trial, session, files) for w in REQUESTS]
        with ThreadPoolExecutor(len(REQUESTS)) as pool:
            jobs = [pool.submit(_fetch_one, c, w, trial, session, files) for w in REQUESTS]
            return [j.result() for j in jobs]


def _probe(seconds: float, rate_hz: float, cpu: int | None) -> dict[str, Any]:
    """bench_console's reference probe, with the time of each missed deadline."""
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})
    scheduling = use_realtime(max(0, Settings().realtime_priority - 1))
    dl = Deadlines(rate_hz=rate_hz, window=1 << 20)
    misses: list[tuple[float, int]] = []
    _PARTIAL.update({"cpu": cpu, "scheduling": scheduling, "misses": misses})  # if stopped
    end = time.monotonic() + seconds
    while (deadline := dl.deadline()) <= end:
        if (left := deadline - time.monotonic()) > 0:
            time.sleep(left)
        before = dl.missed
        now = time.monotonic()
        dl.arrived(now)
        if dl.missed > before:
            misses.append((now, dl.missed - before))
    return {"cpu": cpu, "scheduling": scheduling, "misses": misses}


async def _session(url: str, trial: int, session: int, folder: str) -> dict[str, Any]:
    frames: list[Frame] = []
    stop = asyncio.Event()
    driver = asyncio.create_task(drive(url, TOKEN, stop, frames, rate_hz=RATE_HZ))
    await asyncio.sleep(3.0)  # connected, driving
    phases: dict[str, Any] = {}
    a = time.monotonic()
    await asyncio.sleep(10.0)
    phases["idle"] = {"window": (a, time.monotonic()), "requests": []}
    for name, together in (("one after another", False), ("together", True)):
        a = time.monotonic()
        cmd = [sys.executable, "-m", "bench.bench_heavy", "--fetch", url, str(trial),
               str(session), folder, "1" if together else "0"]  # fmt: skip
        proc = await asyncio.create_subprocess_exec(*cmd, stdout=asyncio.subprocess.PIPE)
        out, _ = await proc.communicate()
        await asyncio.sleep(0.5)
        phases[name] = {
            "window": (a, time.monotonic()),
            "requests": json.loads(out.splitlines()[-1]),
        }
    stop.set()
    await driver
    for p in phases.values():
        w = window(frames, *p["window"])
        p["gap_ms"], p["stamp_gap_ms"], p["missed"] = w.gap_ms, w.stamp_gap_ms, w.missed
        p["worst"] = _worst(frames, p["window"], p["requests"])
        for r in p["requests"]:  # what happened while each request ran
            w = window(frames, r["start"], r["end"])
            r["gap_ms"], r["missed"] = w.gap_ms, w.missed
    return phases


def _worst(
    frames: list[Frame], span: tuple[float, float], requests: list[dict[str, Any]], n: int = 3
) -> list[dict[str, Any]]:
    """The ``n`` largest gaps between two state frames within ``span``: how long, when (s
    after the window opened) and which requests were running when the gap began."""
    a, b = span
    got = inside(frames, a, b)
    gaps = sorted(
        ((y.arrival - x.arrival, x.arrival) for x, y in itertools.pairwise(got)), reverse=True
    )[:n]
    return [
        {
            "ms": g * 1e3,
            "at_s": t - a,
            "during": [r["what"] for r in requests if r["start"] <= t <= r["end"]],
        }
        for g, t in gaps
    ]


def measure(*, trial_s: float = TRIAL_S) -> dict[str, Any]:
    work = Path(tempfile.mkdtemp(prefix="sgm-bench-heavy-"))
    url_db = f"sqlite:///{work / 'sgm.sqlite'}"
    t0 = time.perf_counter()
    samples = ten_minutes(trial_s)
    session, trial = store(url_db, samples)
    stored_s = time.perf_counter() - t0
    port = _free_port()
    env = {**os.environ, "SGM_EXPERIMENTER_TOKEN": TOKEN, "SGM_OPERATOR_TOKEN": TOKEN + "-op",
           "SGM_DATABASE_URL": url_db, "SGM_REQUIRE_CONSENT": "0"}  # fmt: skip
    proc = spawn_serve(port, "--rate", str(RATE_HZ), "--viser-port", str(_free_port()), env=env)
    url = f"http://127.0.0.1:{port}"
    helpers: list[subprocess.Popen[Any]] = []
    try:
        wait_served(url, proc)
        seconds = 900.0  # the probes outlast the run; they are stopped with it
        watchers = subprocess.Popen(
            [sys.executable, "-m", "bench.bench_console", "--observe", url, "2", str(seconds),
             str(RATE_HZ)], stdout=subprocess.DEVNULL,
        )  # fmt: skip
        helpers.append(watchers)
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [None]
        probes = [
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "bench.bench_heavy",
                    "--probe",
                    str(seconds),
                    "-" if cpu is None else str(cpu),
                ],
                stdout=subprocess.PIPE,
                text=True,
            )
            for cpu in cpus
        ]
        helpers += probes
        # the operator's client (this process only) at the server's priority: on this one
        # machine it stands in for a console on another, so other programs' load must not
        # show as gaps in its stream; the requests' process goes back to nice 0 (--fetch)
        client = use_nice(-10)
        phases = asyncio.run(_session(url, trial, session, str(work)))
        health = httpx.get(f"{url}/api/health").json()["loop"]
        for p in probes:  # SIGINT: the probe prints what it has
            p.send_signal(2)
        refs = [json.loads(p.communicate(timeout=30)[0]) for p in probes]
        watchers.terminate()
        watchers.wait(timeout=10)
    finally:
        for h in helpers:
            if h.poll() is None:
                h.kill()
        proc.terminate()
        proc.wait(timeout=30)
    for p in phases.values():
        a, b = p["window"]
        p["probe_missed"] = [sum(n for t, n in r["misses"] if a <= t <= b) for r in refs]
    return {"phases": phases, "samples": len(samples), "stored_s": stored_s, "health": health,
            "probes": refs, "client": client}  # fmt: skip


def run(*, quick: bool = False) -> list[tuple[str, str]]:
    """The figures; ``quick``: a 60 s trial instead of the 10-minute one."""
    m = measure(trial_s=60.0 if quick else TRIAL_S)
    rows: list[tuple[str, str]] = [
        ("heavy: the stored trial",
         f"{m['samples']} samples, {m['samples'] / RATE_HZ:.0f} s at {RATE_HZ:g} Hz "
         f"(stored in {m['stored_s']:.1f} s)"),
    ]  # fmt: skip
    for name, p in m["phases"].items():
        took = ", ".join(
            f"{r['what']} {r['end'] - r['start']:.1f} s ({r['status']}, {r['bytes'] / 1e6:.1f} MB;"
            f" largest gap {r['gap_ms']:.0f} ms, {r['missed']} missed)"
            for r in p["requests"]
        )
        probes = " / ".join(str(n) for n in p["probe_missed"])
        ok = "met" if p["gap_ms"] <= GAP_TARGET_MS else "NOT met"
        rows.append((f"heavy, {name}: operator's largest state gap, arrival (server stamps) / "
                     "server missed deadlines / probe missed deadlines per CPU",
                     f"{p['gap_ms']:.1f} ms ({p['stamp_gap_ms']:.1f} ms; {ok}: target "
                     f"{GAP_TARGET_MS:g} ms) / {p['missed']} / {probes}"))  # fmt: skip
        if took:
            rows.append((f"heavy, {name}: requests", took))
        worst = ", ".join(
            f"{w['ms']:.0f} ms at +{w['at_s']:.1f} s ({' + '.join(w['during']) or 'no request'})"
            for w in p["worst"]
        )
        rows.append((f"heavy, {name}: the largest gaps (when, during what)", worst))
    h = m["health"]
    rows.append(("heavy: the operator's client", m["client"]))
    rows.append(("heavy: loop since start-up (missed, lateness p99 / max)",
                 f"{h['missed']}, {h['lateness_p99_ms']} / {h['lateness_max_ms']} ms "
                 f"({h['scheduling']})"))  # fmt: skip
    return rows


def _probe_main(seconds: float, cpu: int | None) -> None:
    import signal

    def done(*_: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, done)
    try:
        result = _probe(seconds, RATE_HZ, cpu)
    except KeyboardInterrupt:
        result = dict(_PARTIAL)
    print(json.dumps(result))


_PARTIAL: dict[str, Any] = {}  # the probe's result so far, for a stop by SIGINT

if __name__ == "__main__" and sys.argv[1:2] == ["--fetch"]:
    _, _, url_, trial_, session_, folder_, together_ = sys.argv
    if hasattr(os, "setpriority"):  # an experimenter's browser: nice 0, not the operator's -10
        os.setpriority(os.PRIO_PROCESS, 0, 0)
    print(json.dumps(_fetch(url_, int(trial_), int(session_), folder_, together_ == "1")))
elif __name__ == "__main__" and sys.argv[1:2] == ["--probe"]:
    _, _, secs_, cpu_ = sys.argv
    _probe_main(float(secs_), int(cpu_) if cpu_ != "-" else None)
elif __name__ == "__main__":
    for label, value in run():
        print(f"{label}: {value}")
