"""The control loop's own thread: an event loop that runs nothing but the ticks, on deadlines.

No work of the web server (a burst of WebSocket handshakes, a large export, the 3D view) can
stand between a deadline and its tick: the loop sleeps to absolute deadlines
(:mod:`app.live.timing`) on an event loop of its own, in its own thread, under real-time
scheduling where the interpreter may have it. After each tick it hands over to the server's
event loops (``handoff``, run here right before it sleeps and lets go of the GIL: it hands the
tick on with ``call_soon_threadsafe`` and returns). Once a second
:class:`RateWatch` looks at how the deadlines were kept.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass

from app.live.timing import Deadlines, WakeLatency, poll_window, use_realtime, wait_until

log = logging.getLogger("sgm.loop")

Tick = Callable[[float, float], None]  # (now, lateness in s)


def _event_loop() -> asyncio.AbstractEventLoop:
    """uvloop where it is installed (its timers wake closer to their time), else asyncio's."""
    try:
        import uvloop
    except ImportError:  # pragma: no cover - uvicorn[standard] brings it on Linux and macOS
        return asyncio.new_event_loop()
    return uvloop.new_event_loop()


@dataclass(frozen=True, slots=True)
class RateCheck:
    """One second's verdict on the loop."""

    busy: float  # the share of the second the ticks worked
    starving: bool  # they work most of each period: a real-time thread would starve the server
    slow: bool  # a deadline was missed, or the rate fell below 95 %; at most once in 5 s


class RateWatch:
    """Once a second (by the ticks' own clock), how the deadlines were kept."""

    def __init__(self, deadlines: Deadlines) -> None:
        self.deadlines = deadlines
        self._last_check = (0.0, 0)  # when, and the missed count then
        self._busy_s = 0.0  # tick work since the last check
        self._last_warn = -math.inf

    def after_tick(self, now: float, tick_s: float) -> RateCheck | None:
        """A tick that began at ``now`` worked ``tick_s``; the verdict once a second."""
        self._busy_s += tick_s
        t_last, missed_last = self._last_check
        if now - t_last < 1.0:
            return None
        dl = self.deadlines
        self._last_check = (now, dl.missed)
        busy, self._busy_s = self._busy_s / (now - t_last), 0.0
        achieved = dl.achieved_hz()
        slow = dl.missed > missed_last or (achieved == achieved and achieved < 0.95 * dl.rate_hz)
        warn = slow and now - self._last_warn >= 5.0
        if warn:
            self._last_warn = now
        return RateCheck(busy=busy, starving=busy > 0.5, slow=warn)


class ControlLoop:
    """Starts, runs and stops the loop's thread; ``tick`` is called at every deadline."""

    def __init__(
        self,
        *,
        deadlines: Deadlines,
        tick: Tick,
        handoff: Callable[[], None],
        clock: Callable[[], float],
        spin_ms: float = 1.0,
        realtime_priority: int = 0,
        wake_latency_us: int = -1,
    ) -> None:
        self.deadlines = deadlines
        self._tick = tick
        self._handoff = handoff  # run on this thread after each tick: it hands the tick on
        self.clock = clock
        self.spin = poll_window(spin_ms, deadlines.period)
        self.realtime_priority = realtime_priority
        self.wake_latency_us = wake_latency_us
        self.scheduling = "not started"  # what the loop's thread runs under (see use_realtime)
        self.wake_latency = WakeLatency()  # held while the loop runs
        self.rate = RateWatch(deadlines)
        self.tick_errors = 0
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None  # the control loop's own
        self._task: asyncio.Task[None] | None = None

    @property
    def running(self) -> bool:
        return self._task is not None and not self._task.done()

    @property
    def started(self) -> bool:
        """Started and not stopped (it may have ended by itself meanwhile)."""
        return self._thread is not None

    def start(self) -> None:
        """Start the thread (once); each tick ends with ``handoff``."""
        if self.started:
            return
        self._request_wake_latency()
        started = threading.Event()

        def serve() -> None:
            try:
                self.scheduling = use_realtime(self.realtime_priority)
                if self.realtime_priority and not self.scheduling.startswith("SCHED"):
                    log.warning(
                        "control loop on the %s scheduler: ticks can be late while the machine "
                        "is busy. For real-time scheduling give the interpreter CAP_SYS_NICE "
                        "(sudo setcap cap_sys_nice+ep %s; docker: --cap-add SYS_NICE) or an "
                        "rtprio limit (/etc/security/limits.conf); SGM_REALTIME_PRIORITY=0 "
                        "silences this.",
                        self.scheduling,
                        os.path.realpath(sys.executable),
                    )
                loop = _event_loop()
                self.deadlines.restart()
                self._task = loop.create_task(self.run(), name="sgm-control-loop")
                self._loop = loop
            finally:
                started.set()  # even when the set-up failed: start() must not wait forever
            try:
                loop.run_until_complete(self._task)
            except asyncio.CancelledError:
                pass
            except Exception:  # run() catches a tick's errors; this is the loop itself failing
                log.exception("the control loop stopped")
            finally:
                loop.close()

        self._thread = threading.Thread(target=serve, name="sgm-control-loop", daemon=True)
        self._thread.start()
        started.wait()

    async def stop(self) -> None:
        thread, loop, task = self._thread, self._loop, self._task
        if thread is not None and loop is not None and task is not None:
            with contextlib.suppress(RuntimeError):  # already ended by itself
                loop.call_soon_threadsafe(task.cancel)
            await asyncio.to_thread(thread.join, 10.0)
        self._thread = self._loop = self._task = None
        self.wake_latency.release()

    async def run(self) -> None:
        """The loop itself: wait for the deadline, tick, hand over. Runs on the loop's thread."""
        dl = self.deadlines
        while True:
            now = await wait_until(dl.deadline(), spin=self.spin, clock=self.clock)
            late = dl.arrived(now)
            try:
                self._tick(now, late)
            except Exception:
                self.tick_errors += 1
                if self.tick_errors <= 3 or self.tick_errors % 1000 == 0:
                    log.exception("control tick failed (%d so far); holding", self.tick_errors)
            dl.done(self.clock(), now)
            check = self.rate.after_tick(now, dl.tick_s)
            if check is not None:
                self._act_on(check)
            # last, right before this thread sleeps and lets go of the GIL: the threads it
            # wakes find it free
            try:
                self._handoff()
            except Exception:  # a hand-over must not stop the ticks
                log.exception("handing a tick over failed")

    def _act_on(self, check: RateCheck) -> None:
        dl = self.deadlines
        if check.starving and self.scheduling.startswith("SCHED_FIFO"):
            # a real-time thread that works most of each period starves the server: give up
            self.scheduling = use_realtime(0)
            log.warning(
                "the control ticks take %.0f%% of each period at %.0f Hz: the loop leaves "
                "real-time scheduling so the rest of the server keeps running; lower the rate",
                100 * check.busy,
                dl.rate_hz,
            )
        if check.slow:
            log.warning(
                "control loop slower than %.0f Hz: %.1f Hz over the last %d ticks, "
                "%d deadlines missed in all (lateness p99 %.2f ms)",
                dl.rate_hz,
                dl.achieved_hz(),
                len(dl.stamps),
                dl.missed,
                dl.stats().lateness_p99_ms,
            )

    def _request_wake_latency(self) -> None:
        want = self.wake_latency_us
        self.wake_latency.request(want)
        if want >= 0 and not self.wake_latency.held:  # an optimisation missed, not a fault
            log.info(
                "CPU wake-up latency %s: each hop of a command starts with waking an idle CPU, "
                "which costs up to a millisecond (more in a virtual machine). Run as root or "
                "let the server's user write /dev/cpu_dma_latency (a udev rule); "
                "SGM_CPU_WAKE_LATENCY_US=-1 silences this.",
                self.wake_latency.label,
            )
