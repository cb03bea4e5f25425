"""Stale video holds the robot as the watchdog does, and frees it when frames come again
(``video_hold``), through the real runtime on a fake clock and a camera the test feeds; once a
second a ``video_link`` event. Frames reach the hub on events, never on sleeps."""

from __future__ import annotations

from video_sources import Collect, GivenSource

from app.config import Settings
from app.live.protocol import Command
from app.live.runtime import Runtime
from app.live.video import Seen
from app.sim.world import SimWorld
from app.video.hub import CameraHub


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_stale_video_holds_until_frames_return_and_is_recorded() -> None:
    clock = Clock()
    settings = Settings(experimenter_token="e", operator_token="o", viser_port=0, video_hold=True)
    rt = Runtime(settings=settings, robot=SimWorld(), clock=clock)
    events: list[tuple[str, dict[str, object]]] = []
    rt.event_sinks.append(lambda kind, data: events.append((kind, data)))
    cam = GivenSource("cam")
    hub = CameraHub([cam], clock=clock)
    seen = Collect()
    hub.add_sink(seen)
    rt.watch_video(hub)
    rt.connect_operator(takeover=False)
    hub.start()
    seq = 0

    def tick() -> dict[str, object]:
        nonlocal seq
        seq += 1
        rt.submit(
            Command(
                type="command",
                seq=seq,
                t=0.0,
                device="gamepad",
                mode="rate",
                vector=(1.0, 0.0, 0.0),
            )
        )
        clock.now += rt.period
        rt.step(now=clock.now)
        return rt.snapshot()

    def frame_now() -> None:
        n = len(seen.frames)
        cam.give(clock.now)
        seen.wait_for(lambda fs: len(fs) == n + 1)

    try:
        held = tick()  # no frame yet: stale
        assert held["video"] == {"stale": True, "hold": True, "age_ms": None}
        frame_now()
        moving = [tick() for _ in range(20)]  # 200 ms: fresh
        assert all(f["video"]["hold"] is False for f in moving)  # type: ignore[index]
        assert moving[-1]["desired"] != moving[0]["desired"]  # the command is applied
        while not (f := tick())["video"]["stale"]:  # type: ignore[index]
            pass
        stopped = [tick() for _ in range(30)]
        assert all(s["desired"] == f["desired"] for s in stopped)  # held where it was
        assert all(s["watchdog"] is False for s in stopped)  # the link itself is fine
        frame_now()
        rt.video.seen(Seen(glass_p50_ms=80.0, glass_max_ms=120.0, shown_fps=14.0), clock.now)
        back = [tick() for _ in range(40)]  # (past the first second: a video_link)
        assert back[-1]["desired"] != back[0]["desired"] and back[-1]["video"]["stale"] is False  # type: ignore[index]
    finally:
        hub.stop()
    stale = [d["on"] for k, d in events if k == "video_stale"]
    assert stale == [True, False, True, False]  # none yet, fresh, stale, fresh again
    links = [d for k, d in events if k == "video_link"]
    assert links and {"age_p50_ms", "age_max_ms", "fps", "stale", "t"} <= set(links[0])
    # the operator console's report goes into the next one
    assert links[-1]["glass_p50_ms"] == 80.0 and links[-1]["shown_fps"] == 14.0
