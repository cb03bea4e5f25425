"""Honest periodic scheduling: absolute deadlines on a monotonic clock, lateness measured.

A bare ``sleep(period)`` drifts by the tick's own duration and the scheduler's slack. The loop
instead waits for ``t0 + k * period``; asyncio's timers are millisecond-coarse (epoll rounds its
timeout up to 1 ms), so it sleeps on them until ``spin`` before the deadline and polls the clock
for the rest. A deadline passed by more than one period is missed: the loop skips it rather
than bursting to catch up.
"""

from __future__ import annotations

import asyncio
import math
import os
import struct
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class TimingStats:
    """What the state stream and ``/api/health`` report about the loop."""

    rate_hz: float
    period_ms: float
    ticks: int
    missed: int
    lateness_ms: float  # of the latest tick
    lateness_p50_ms: float
    lateness_p99_ms: float
    lateness_max_ms: float
    achieved_hz: float  # over the recent window
    tick_ms: float  # duration of the latest tick's work

    def to_dict(self) -> dict[str, float | int]:
        return {
            "rate_hz": self.rate_hz,
            "period_ms": self.period_ms,
            "ticks": self.ticks,
            "missed": self.missed,
            "lateness_ms": round(self.lateness_ms, 4),
            "lateness_p50_ms": round(self.lateness_p50_ms, 4),
            "lateness_p99_ms": round(self.lateness_p99_ms, 4),
            "lateness_max_ms": round(self.lateness_max_ms, 4),
            "achieved_hz": round(self.achieved_hz, 2),
            "tick_ms": round(self.tick_ms, 4),
        }


def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile (q in [0, 100]); NaN for no values."""
    if not values:
        return math.nan
    s = sorted(values)
    k = max(0, min(len(s) - 1, math.ceil(q / 100.0 * len(s)) - 1))
    return s[k]


class Deadlines:
    """The schedule ``t0 + k * period`` and the record of how well it was kept."""

    def __init__(
        self,
        *,
        rate_hz: float,
        clock: Callable[[], float] = time.monotonic,
        window: int = 1000,
    ) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError("rate_hz must be a positive number")
        self.rate_hz = rate_hz
        self.period = 1.0 / rate_hz
        self.clock = clock
        self.t0 = clock()
        self.k = 0
        self.ticks = 0
        self.missed = 0
        self.lateness: deque[float] = deque(maxlen=window)  # s
        self.stamps: deque[float] = deque(maxlen=window)  # tick start times
        self.max_lateness = 0.0
        self.tick_s = 0.0

    def restart(self) -> None:
        self.t0 = self.clock()
        self.k = 0

    def deadline(self) -> float:
        return self.t0 + self.k * self.period

    def arrived(self, now: float) -> float:
        """Record that the tick for the current deadline starts at ``now``; its lateness (s).

        Deadlines passed by more than a period are counted as missed and skipped.
        """
        late = now - self.deadline()
        if late >= self.period:
            skipped = int(late // self.period)
            self.missed += skipped
            self.k += skipped
            late = now - self.deadline()
        late = max(0.0, late)
        self.lateness.append(late)
        self.stamps.append(now)
        self.max_lateness = max(self.max_lateness, late)
        self.ticks += 1
        self.k += 1
        return late

    def done(self, now: float, started: float) -> None:
        self.tick_s = now - started

    def achieved_hz(self) -> float:
        if len(self.stamps) < 2:
            return math.nan
        span = self.stamps[-1] - self.stamps[0]
        return (len(self.stamps) - 1) / span if span > 0 else math.nan

    def stats(self) -> TimingStats:
        # list() copies in one step (C, under the GIL): the loop thread appends meanwhile
        lat = [x * 1e3 for x in list(self.lateness)]
        return TimingStats(
            rate_hz=self.rate_hz,
            period_ms=self.period * 1e3,
            ticks=self.ticks,
            missed=self.missed,
            lateness_ms=lat[-1] if lat else 0.0,
            lateness_p50_ms=percentile(lat, 50) if lat else 0.0,
            lateness_p99_ms=percentile(lat, 99) if lat else 0.0,
            lateness_max_ms=self.max_lateness * 1e3,
            achieved_hz=self.achieved_hz(),
            tick_ms=self.tick_s * 1e3,
        )


def poll_window(spin_ms: float, period: float) -> float:
    """How long before a deadline :func:`wait_until` polls the clock (s): ``spin_ms``, but never
    more than a quarter of the period, since polling costs CPU (under SCHED_FIFO, the core)."""
    return min(spin_ms / 1000.0, 0.25 * period)


async def wait_until(deadline: float, *, spin: float, clock: Callable[[], float]) -> float:
    """Wait for ``deadline``; the time then.

    Timers wake late: the event loop's are millisecond-coarse, and even a precise sleep
    oversleeps by 0.3 ms typically and 1 ms at p99 on a virtual machine. So it sleeps on the
    event loop until ``spin`` before the deadline and polls the clock for the rest, handing
    the GIL to other threads between polls. The poll blocks the event loop it runs on, which
    is why the control loop has one of its own.
    """
    now = clock()
    coarse = deadline - spin - now
    if coarse > 0:
        await asyncio.sleep(coarse)
        now = clock()
    while now < deadline:
        time.sleep(0)
        now = clock()
    return now


def use_realtime(priority: int) -> str:
    """Put the calling thread under real-time (SCHED_FIFO) scheduling; what it runs under now.

    As ros2_control does for its controller manager: on a busy machine the normal scheduler
    lets every other runnable thread go first for milliseconds, a real-time thread preempts
    them. It only helps the control loop, which sleeps most of each period. Without the
    privilege (CAP_SYS_NICE or an rtprio limit) the thread stays on the normal scheduler;
    ``priority`` 0 puts it back there.
    """
    if not hasattr(os, "sched_setscheduler"):
        return "normal (no real-time scheduling on this platform)"
    if priority <= 0:  # also leaves it: going back to the normal scheduler is always allowed
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return "normal (real-time scheduling off)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        return f"normal (SCHED_FIFO refused: {exc.strerror or exc})"
    return f"SCHED_FIFO {priority}"


def use_nice(nice: int) -> str:
    """Give every thread of this process the CPU priority ``nice``; what they run at now.

    The control loop's real-time thread only covers the tick. Commands arrive, and the
    operator's frames leave, on the web server's threads, which share the CPUs with the
    browser on the same machine: a 3D view rendered in software WebGL keeps both cores busy,
    and at the same priority the server's threads wait behind it for tens of milliseconds.
    A lower nice value (-10) lets them run first whenever they have work, which is a few
    per cent of a core. Linux keeps the value per thread, so it is set on each one; threads
    started later inherit it. Lowering it needs CAP_SYS_NICE; without, nothing changes.
    """
    if not hasattr(os, "setpriority"):
        return "unchanged (no setpriority on this platform)"
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]  # the calling thread only
    for tid in tids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
        except ProcessLookupError:
            continue  # the thread ended meanwhile
        except OSError as exc:
            now = os.getpriority(os.PRIO_PROCESS, 0)
            return f"nice {now} (nice {nice} refused: {exc.strerror or exc})"
    return f"nice {nice}"


CPU_DMA_LATENCY = "/dev/cpu_dma_latency"


class WakeLatency:
    """A standing request to the kernel (PM QoS) that idle CPUs wake within ``max_us``.

    An idle CPU sleeps in the deepest idle state the kernel allows, and the deeper the state,
    the longer the wake-up: in a virtual machine a halted CPU costs an exit to the host. Every
    hop of a command (the server's thread, the control loop's, the client's) starts with such
    a wake-up; held at 0 here, idle CPUs poll instead, which cuts the time from a tick to its
    client by a third to a half, and the oversleep of timers too. cyclictest asks for the same.
    The request lasts while the file stays open, so it ends with the process whatever happens.
    """

    def __init__(self) -> None:
        self._fd: int | None = None
        self.label = "not requested"

    def request(self, max_us: int, *, path: str = CPU_DMA_LATENCY) -> str:
        """Ask for wake-ups within ``max_us`` (negative: no request); what was granted."""
        self.release()
        if max_us < 0:
            return self.label
        try:
            fd = os.open(path, os.O_WRONLY)
            try:
                os.write(fd, struct.pack("=i", max_us))  # the kernel reads a native 32-bit int
            except OSError:
                os.close(fd)
                raise
        except OSError as exc:
            self.label = f"not requested ({path}: {exc.strerror or exc})"
            return self.label
        self._fd = fd
        self.label = f"{max_us} us"
        return self.label

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        """Withdraw the request: the CPUs may sleep deeply again."""
        fd, self._fd = self._fd, None
        self.label = "not requested"
        if fd is not None:
            os.close(fd)
