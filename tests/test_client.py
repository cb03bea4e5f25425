"""What the reference client's simulated person sees of a live console (app/client.py)."""

from __future__ import annotations

import math
import random
from typing import Any

from app.client import MOTION_INTEGRATION_S, Sight
from app.operators.human import PROFILES

DT = 0.01  # the console's default 100 Hz


def _frame(t: float, tip: tuple[float, float, float], *, truth: bool) -> dict[str, Any]:
    return {
        "t": t,
        "tip": list(tip),
        "tip_true": list(tip) if truth else [None, None, None],
        "items": [[0.0, 0.0, 0.685]],
        "holding": None,
        "alpha_target": [1.0, 1.0, 1.0],
        "force_device": [0.0, 0.0, 0.0],
    }


def _still_share(sight: Sight | None, noise_m: float, frames: int) -> float:
    """The share of frames on which a tip at rest, seen through a tracker's noise, moves less
    than the expert's "looks still" speed since the frame before."""
    rng = random.Random(7)
    settle = PROFILES["expert"].settle_speed
    last, still = None, 0
    for k in range(frames):
        tip = tuple(0.1 + rng.gauss(0.0, noise_m) for _ in range(3))
        frame = _frame(k * DT, tip, truth=False)  # type: ignore[arg-type]
        seen = sight(frame).tip if sight is not None else frame["tip"]
        if last is not None:
            still += math.dist(seen, last) / DT <= settle
        last = seen
    return still / (frames - 1)


def test_the_simulators_true_tip_is_seen_as_it_is() -> None:
    sight = Sight()
    for k, x in enumerate((0.0, 0.02, -0.01)):
        assert sight(_frame(k * DT, (x, 0.0, 0.6), truth=True)).tip == (x, 0.0, 0.6)


def test_a_tracked_tip_at_rest_looks_still_though_the_tracker_jitters() -> None:
    # per axis, the averaged jitter moves a*sigma*sqrt(2/(2-a)) a frame, a = 1-exp(-dt/T):
    # 2.9 mm/s at 0.3 mm (the fake MCU's tracker), 4.9 at 0.5 mm (the simulator's); the expert's
    # 10 mm/s then holds 99 % and 76 % of a chi-3 draw. Frame to frame, unaveraged, the jitter
    # moves 42 and 71 mm/s a frame per axis: under 1 % of frames look still.
    for noise_m, share in ((0.0003, 0.95), (0.0005, 0.7)):
        assert _still_share(Sight(), noise_m, 3000) >= share
        assert _still_share(None, noise_m, 3000) <= 0.01


def test_a_tracked_movement_is_seen_one_integration_time_late() -> None:
    sight, v = Sight(), 0.05  # m/s along x
    frames = int(10 * MOTION_INTEGRATION_S / DT)
    seen = [sight(_frame(k * DT, (v * k * DT, 0.0, 0.6), truth=False)).tip for k in range(frames)]
    speed = (seen[-1][0] - seen[-2][0]) / DT
    assert math.isclose(speed, v, rel_tol=1e-3)
    lag = (v * (frames - 1) * DT - seen[-1][0]) / v
    assert math.isclose(lag, MOTION_INTEGRATION_S, rel_tol=0.06)  # dt/2 of discretisation


def test_a_new_trials_clock_starts_the_view_afresh() -> None:
    sight = Sight()
    for k in range(50):
        sight(_frame(k * DT, (0.1, 0.0, 0.6), truth=False))
    assert sight(_frame(0.0, (-0.1, 0.0, 0.6), truth=False)).tip == (-0.1, 0.0, 0.6)


def test_a_frame_the_tracker_missed_keeps_the_last_look() -> None:
    sight = Sight()
    sight(_frame(0.0, (0.1, 0.0, 0.6), truth=False))
    lost = _frame(DT, (0.1, 0.0, 0.6), truth=False) | {"tip": [None, None, None]}
    assert sight(lost).tip == (0.1, 0.0, 0.6)


def test_frames_of_a_held_clock_do_not_show_the_jitter() -> None:
    # a frame whose clock has not moved on (the ticks hold until the operator's first command)
    sight = Sight()
    sight(_frame(0.0, (0.1, 0.0, 0.6), truth=False))
    assert sight(_frame(0.0, (0.1005, 0.0, 0.6), truth=False)).tip == (0.1, 0.0, 0.6)
