"""The loop's thread alone, with a stand-in tick: it ticks on its own thread, hands over to the
server's loop after each tick, survives a failing tick and stops cleanly; and the once-a-second
rate check on explicit times."""

from __future__ import annotations

import asyncio
import itertools
import threading
import time

import pytest

from app.live.loop import ControlLoop, RateWatch
from app.live.timing import Deadlines


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _ticks(watch: RateWatch, dl: Deadlines, *, start: float, n: int, work_s: float) -> list:
    """``n`` ticks on time from ``start``, each working ``work_s``; the verdicts that came."""
    out = []
    for k in range(n):
        now = start + k * dl.period
        dl.arrived(now)
        check = watch.after_tick(now, work_s)
        if check is not None:
            out.append((now, check))
    return out


def test_a_loop_that_keeps_its_deadlines_is_neither_busy_nor_slow() -> None:
    clock = Clock()
    dl = Deadlines(rate_hz=100.0, clock=clock)
    watch = RateWatch(dl)
    verdicts = _ticks(watch, dl, start=0.0, n=301, work_s=0.001)
    assert [round(now, 6) for now, _ in verdicts] == [1.0, 2.0, 3.0]  # once a second
    for _, check in verdicts:
        assert not check.starving and not check.slow
        assert 0.099 < check.busy < 0.102  # 1 ms of each 10 ms period


def test_ticks_that_fill_most_of_each_period_are_starving() -> None:
    clock = Clock()
    dl = Deadlines(rate_hz=100.0, clock=clock)
    watch = RateWatch(dl)
    ((_, check),) = _ticks(watch, dl, start=0.0, n=101, work_s=0.007)
    assert check.starving and 0.69 < check.busy < 0.71


def test_missed_deadlines_warn_at_most_once_in_five_seconds() -> None:
    clock = Clock()
    dl = Deadlines(rate_hz=100.0, clock=clock)
    watch = RateWatch(dl)
    checks, warned = [], []
    now = 0.0
    while now < 12.0:  # every tenth tick comes 25 ms after the one before: deadlines missed
        now += dl.period if dl.ticks % 10 else 0.025
        dl.arrived(now)
        check = watch.after_tick(now, 0.001)
        if check is not None:
            checks.append(now)
            if check.slow:
                warned.append(now)
    assert dl.missed > 0 and len(checks) >= 10
    assert len(warned) == 3 and warned[0] == checks[0]  # slow at every check, said thrice
    assert all(b - a >= 5.0 for a, b in itertools.pairwise(warned))


def _loop(tick, handoff, **kw: object) -> ControlLoop:
    return ControlLoop(
        deadlines=Deadlines(rate_hz=200.0),
        tick=tick,
        handoff=handoff,
        clock=time.monotonic,
        **kw,  # type: ignore[arg-type]
    )


async def test_it_ticks_on_its_own_thread_and_hands_over_after_each_tick() -> None:
    main = asyncio.get_running_loop()
    threads: set[str] = set()
    handed: list[str] = []
    enough = asyncio.Event()

    def tick(now: float, late: float) -> None:
        threads.add(threading.current_thread().name)

    def handoff() -> None:  # on the loop's thread, which hands the tick to the server's loops
        handed.append(threading.current_thread().name)
        if len(handed) >= 5:
            main.call_soon_threadsafe(enough.set)

    loop = _loop(tick, handoff)
    loop.start()
    try:
        await asyncio.wait_for(enough.wait(), timeout=60)  # a hang guard, not a timing
        assert loop.running and threads == {"sgm-control-loop"}
        assert set(handed) == {"sgm-control-loop"}
    finally:
        await loop.stop()
    assert not loop.running
    assert "sgm-control-loop" not in {t.name for t in threading.enumerate()}


async def test_a_failing_tick_is_counted_and_the_loop_goes_on(
    caplog: pytest.LogCaptureFixture,
) -> None:
    calls = [0]
    enough = asyncio.Event()

    def tick(now: float, late: float) -> None:
        calls[0] += 1
        if calls[0] % 2:
            raise RuntimeError("a broken backend")

    main = asyncio.get_running_loop()

    def handoff() -> None:
        if calls[0] >= 10:
            main.call_soon_threadsafe(enough.set)

    loop = _loop(tick, handoff)
    with caplog.at_level("ERROR", logger="sgm.loop"):
        loop.start()
        try:
            await asyncio.wait_for(enough.wait(), timeout=60)
            assert loop.running and loop.tick_errors >= 5
        finally:
            await loop.stop()
    assert "control tick failed (1 so far); holding" in caplog.text
    assert "control tick failed (4 so far)" not in caplog.text  # the first three, then 1 in 1000


async def test_start_is_once_and_stop_without_start_is_harmless() -> None:
    started = threading.Event()
    loop = _loop(lambda now, late: started.set(), lambda: None)
    await loop.stop()
    loop.start()
    loop.start()  # a second start changes nothing
    try:
        assert await asyncio.to_thread(started.wait, 60)
        assert sum(t.name == "sgm-control-loop" for t in threading.enumerate()) == 1
    finally:
        await loop.stop()
