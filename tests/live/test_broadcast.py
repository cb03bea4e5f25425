"""The state fan-out: once per tick, the operator first, safe to call from other threads."""

from __future__ import annotations

import asyncio
import threading

from app.live.broadcast import Hub, Subscriber


def _hub() -> Hub:
    ticks = iter(range(1, 1000))

    def source() -> tuple[int, str]:
        tick = next(ticks)
        return tick, f'{{"tick": {tick}}}'

    return Hub(source)


def test_the_operator_is_queued_before_the_observers() -> None:
    hub = _hub()
    order: list[str] = []
    subs: list[Subscriber] = []
    for name in ("obs-a", "obs-b", "operator", "obs-c"):
        sub = hub.subscribe(maxlen=4, first=name == "operator")
        sub.push_state = lambda text, name=name: order.append(name)  # type: ignore[method-assign]
        subs.append(sub)
    hub.notify()  # not bound to a loop: fans out at once
    assert order[0] == "operator" and sorted(order[1:]) == ["obs-a", "obs-b", "obs-c"]
    hub.unsubscribe(subs[2])
    order.clear()
    hub.notify()
    assert "operator" not in order and len(order) == 3


def test_decimated_subscribers_get_every_nth_tick() -> None:
    ticks = iter(range(1, 7))
    current = [0]

    def source() -> tuple[int, str]:
        current[0] = next(ticks)
        return current[0], str(current[0])

    hub = Hub(source)
    every3 = hub.subscribe(maxlen=10, every=3)
    each = hub.subscribe(maxlen=10)
    for _ in range(6):
        hub.notify()
    assert list(every3.states) == ["3", "6"]
    assert list(each.states) == [str(t) for t in range(1, 7)]


def test_a_slow_client_loses_its_oldest_frames_only() -> None:
    hub = _hub()
    slow = hub.subscribe(maxlen=3)
    for _ in range(5):
        hub.notify()
    assert list(slow.states) == ['{"tick": 3}', '{"tick": 4}', '{"tick": 5}']
    assert slow.dropped == 2


def test_a_tick_is_fanned_out_once_however_often_it_is_notified() -> None:
    """Notifications queue up while the server's loop is busy; the tick is sent once."""
    hub = Hub(lambda: (7, "seven"))
    sub = hub.subscribe(maxlen=8)
    for _ in range(4):
        hub.notify()
    assert list(sub.states) == ["seven"]


async def test_notify_and_control_frames_from_another_thread_wake_the_subscriber() -> None:
    hub = _hub()
    hub.bind(asyncio.get_running_loop())
    sub = hub.subscribe(maxlen=4)

    def worker() -> None:  # the control loop's thread, or a REST worker resetting the robot
        hub.broadcast_control('{"type": "reset"}')
        hub.notify()

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    frames = await asyncio.wait_for(sub.next(), timeout=2.0)
    while len(frames) < 2:
        frames += await asyncio.wait_for(sub.next(), timeout=2.0)
    assert frames == ['{"type": "reset"}', '{"tick": 1}']


def test_publish_gives_the_observers_their_frame_when_told() -> None:
    """The operator's frame is queued as the tick comes; the observers' when the call that
    ``publish`` returns is made, and only for those still subscribed then."""
    hub = Hub(lambda: (5, "five"))
    operator = hub.subscribe(maxlen=4, first=True)
    observer = hub.subscribe(maxlen=4)
    leaving = hub.subscribe(maxlen=4)
    rest = hub.publish()
    assert list(operator.states) == ["five"]
    assert not observer.states and not leaving.states
    hub.unsubscribe(leaving)
    rest()
    assert list(observer.states) == ["five"]
    assert not leaving.states
