"""What an idle ``sgm serve`` costs: the runtime in a process of its own, or in one.

Each run starts a real ``sgm serve`` (no camera, no 3D view, no client), times how long it
takes to answer ``/api/health``, waits until it has served for a while, then reads the CPU
time of each of its processes (``/proc/PID/stat``) over a window. The modes alternate (two
processes, one, two, ...), so neighbours see the same machine; the figures go to
docs/architecture.md ("Two processes").

    .venv/bin/python -m bench --only idle          (--quick: shorter windows)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tqdm import tqdm

from bench.bench_console import _free_port
from bench.serving import spawn_serve, wait_served

SETTLE_S = 5.0  # after the first answer: the start-up's imports and collections are done


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    found = [int(c) for c in out.stdout.split()]
    return found + [g for c in found for g in _children(c)]


def _cpu_s(pid: int) -> float:
    """User and system CPU seconds of ``pid`` so far (0 once it has gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _name(pid: int) -> str:
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return "gone"
    if "spawn_main" in cmd:
        return "runtime's process"
    if "resource_tracker" in cmd:
        return "multiprocessing's resource tracker"
    return "API's process" if "serve" in cmd else cmd[:40]


def measure(*, apart: bool, window_s: float) -> tuple[float, dict[str, float]]:
    """Seconds to the first answer, and per process the share of one core an idle server
    took over ``window_s``."""
    work = Path(tempfile.mkdtemp(prefix="sgm-bench-idle-"))
    port = _free_port()
    env = {**os.environ, "SGM_DATABASE_URL": f"sqlite:///{work / 'sgm.sqlite'}",
           "SGM_UNSAVED_DIR": str(work / "unsaved"), "SGM_VIDEO_DIR": str(work / "video"),
           "SGM_CAMERAS": "{}", "SGM_RUNTIME_PROCESS": "1" if apart else "0"}  # fmt: skip
    with open(work / "server.log", "wb") as log:
        t_start = time.monotonic()
        proc = spawn_serve(port, "--viser-port", "0", env=env, log=log)
        try:
            wait_served(f"http://127.0.0.1:{port}", proc)
            up_s = time.monotonic() - t_start
            time.sleep(SETTLE_S)
            pids = [proc.pid, *_children(proc.pid)]
            before = {p: _cpu_s(p) for p in pids}
            t0 = time.monotonic()
            time.sleep(window_s)
            took = time.monotonic() - t0
            share = {_name(p): 100 * (_cpu_s(p) - before[p]) / took for p in pids}
        finally:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=60)
    return up_s, share


def run(quick: bool = False) -> list[tuple[str, str]]:
    window = 5.0 if quick else 20.0
    rows: list[tuple[str, str]] = []
    modes = (True, False, True, False)
    for i, apart in enumerate(tqdm(modes, desc="idle servers", unit="server")):
        up_s, share = measure(apart=apart, window_s=window)
        mode = "two processes" if apart else "one process"
        parts = ", ".join(f"{k} {v:.1f} %" for k, v in share.items() if v >= 0.05)
        rows.append((
            f"idle, run {i + 1}, {mode}: CPU, % of one core over {window:g} s",
            f"{sum(share.values()):.1f} % ({parts}); first answer {up_s:.2f} s after the start",
        ))  # fmt: skip
    return rows


if __name__ == "__main__":
    for label, value in run(quick="--quick" in sys.argv):
        print(f"{label}: {value}")
