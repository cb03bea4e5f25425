"""Each preset's composition of d from c and g, blending, and bumpless switching."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from app.control.paradigms import PRESETS, SLUGS, ParadigmError, blend, blended, preset
from app.control.tick import ControlConfig, TickInput, initial, switch, tick

CFG = ControlConfig()
TIP = CFG.scene.start_tip


def test_the_six_presets() -> None:
    assert SLUGS == (
        "full-teleoperation",
        "assist-as-needed",
        "fixed-assistance",
        "msae",
        "asme",
        "mostly-autonomous",
    )
    c, g = (1.0, 2.0, 3.0), (10.0, 20.0, 30.0)
    expect = {
        "full-teleoperation": c,
        "assist-as-needed": c,
        "fixed-assistance": c,
        "msae": (1.0, 2.0, 30.0),
        "asme": (10.0, 20.0, 3.0),
        "mostly-autonomous": g,
    }
    for slug, d in expect.items():
        assert blend(PRESETS[slug].alpha, g, c) == d, slug
    assert PRESETS["msae"].eversion_automated and PRESETS["mostly-autonomous"].eversion_automated
    assert not PRESETS["asme"].eversion_automated


def test_blended_and_errors() -> None:
    assert blended([1, 1, 0], "none").name == "asme"
    p = blended([0.5, 0.5, 0.2], "fixed")
    assert (p.name, p.alpha, p.guidance) == ("blended", (0.5, 0.5, 0.2), "fixed")
    assert blend(p.alpha, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)) == (0.5, 0.5, 0.2)
    for bad in ([0, 0], [0, 1.5, 0], [math.nan, 0, 0], [-0.1, 0, 0]):
        with pytest.raises(ParadigmError):
            blended(bad)
    with pytest.raises(ParadigmError, match="unknown paradigm"):
        preset("teleport")
    with pytest.raises(ParadigmError, match="guidance"):
        blended([0, 0, 0], "magic")


def _run(state, ticks: int, vector=(0.0, 0.0, 0.0)):  # type: ignore[no-untyped-def]
    ds = []
    for _ in range(ticks):
        state, out = tick(state, TickInput(vector=vector, tip=state.desired), 0.01, config=CFG)
        ds.append(out.desired)
    return state, ds


def _max_jump(ds: list[tuple[float, float, float]]) -> float:
    return max(math.dist(a, b) for a, b in itertools.pairwise(ds))


@pytest.mark.parametrize("src", SLUGS)
@pytest.mark.parametrize("dst", SLUGS)
def test_switching_is_bumpless(src: str, dst: str) -> None:
    s = initial(CFG, tip=TIP, paradigm=PRESETS[src])
    # drive away from the goal for a while so c and the autonomous command differ
    s, before = _run(s, 150, vector=(0.03, 0.03, -0.02))
    s = switch(s, PRESETS[dst])
    s, after = _run(s, 150, vector=(0.03, 0.03, -0.02))
    ds = before[-5:] + after
    # per tick, d moves no more than the fastest of its sources: 0.1 m/s autonomy, 0.06 m/s
    # operator, plus the blend of the two over a 0.5 s ramp
    assert _max_jump(ds) < 0.006, f"{src} -> {dst}: jump {_max_jump(ds):.4f} m"


def test_autonomous_axes_move_at_bounded_speed_toward_the_goal() -> None:
    s = initial(CFG, tip=TIP, paradigm=PRESETS["mostly-autonomous"])
    s, ds = _run(s, 400)
    goal = CFG.scene.item_grasp_point(0)
    assert math.dist(ds[-1], goal) < 1e-9
    speeds = [math.dist(a, b) / 0.01 for a, b in itertools.pairwise(ds)]
    assert max(speeds) <= math.hypot(0.1, 0.1) + 1e-9


def test_guidance_force_only_for_the_assistive_paradigms() -> None:
    far = (0.2, 0.2, 0.5)
    for slug in SLUGS:
        s = initial(CFG, tip=far, paradigm=PRESETS[slug])
        f = 0.0
        for _ in range(300):  # 3 s steady: assist-as-needed kicks in after xi_S = 1 s
            s, out = tick(s, TickInput(tip=far), 0.01, config=CFG)
            f = math.sqrt(sum(x * x for x in out.force))
        assert (f > 0.5) == (slug in ("assist-as-needed", "fixed-assistance")), (slug, f)


def test_watchdog_hold_stops_at_the_measured_tip() -> None:
    """Hold: d becomes the tip measured at its first tick (clamped to the workspace) and stays
    there while the tip moves on; no force; the eversion target is the length then."""
    s = initial(CFG, tip=TIP, paradigm=PRESETS["mostly-autonomous"])
    s, _ = _run(s, 50)
    assert math.dist(s.desired, TIP) > 0.001  # d had run ahead of the (unmoving) tip
    at = (TIP[0] + 0.002, TIP[1], TIP[2])
    s, out = tick(s, TickInput(hold=True, tip=at), 0.01, config=CFG)
    assert out.desired == at and out.psi[3] == 0.0
    for k in range(50):
        tip = (at[0] + 0.0001 * k, at[1], at[2] + 0.0001 * k)  # the robot's lag carries it on
        s, out = tick(s, TickInput(hold=True, tip=tip), 0.01, config=CFG)
        assert out.desired == at and out.force == (0.0, 0.0, 0.0)
    outside = (0.0, 0.0, CFG.workspace.z_max + 0.05)
    s = initial(CFG, tip=TIP)
    _, out = tick(s, TickInput(hold=True, tip=outside), 0.01, config=CFG)
    assert out.desired == (0.0, 0.0, CFG.workspace.z_max)


def test_position_mode_maps_and_reclutches() -> None:
    s = initial(CFG, tip=TIP)
    s, out = tick(s, TickInput(vector=(0.0, 0.0, 0.0), mode="position", tip=TIP), 0.01, config=CFG)
    assert math.dist(out.desired, TIP) < 1e-12  # entering position mode keeps c where it was
    s, out = tick(s, TickInput(vector=(0.01, 0.0, 0.0), mode="position", tip=TIP), 0.01, config=CFG)
    expected = 4.0 * (0.01 - 0.001)  # scale 4, deadzone 1 mm
    assert out.desired[0] == pytest.approx(TIP[0] + expected)


def test_force_goes_back_in_the_device_frame_saturated() -> None:
    from app.control.mapping import DeviceMapping, to_device_force, to_robot

    m = DeviceMapping(axes=(2, 0, 1), signs=(-1.0, 1.0, 1.0), f_max=7.0)
    assert to_robot((1.0, 2.0, 3.0), m) == (-3.0, 1.0, 2.0)
    f = to_device_force((-6.0, 6.0, 0.0), m)
    assert math.isclose(math.sqrt(sum(x * x for x in f)), 7.0)
    assert f[2] > 0 and f[0] > 0 and f[1] == 0.0


@pytest.mark.usefixtures("compiled_kernels")
def test_guidance_force_of_a_batch_is_each_runs_to_the_bit() -> None:
    """A batch runs toward and device_force_one compiled per run: per run the one-run
    functions' bits, with goals at the tip, zero and negative magnitudes, forces past the
    device's f_max, and each mapping (swapped axes, flipped signs, a repeated axis: its last
    robot axis wins, as the device vector was always built)."""
    from app.control.guidance.radial import toward
    from app.control.mapping import DeviceMapping, to_device_force

    n = 300
    rng = np.random.default_rng(5)
    goal = tuple(rng.uniform(-0.3, 0.3, n) for _ in range(3))
    tip = tuple(rng.uniform(-0.3, 0.3, n) for _ in range(3))
    for v in tip:
        v[::30] = 0.0
    for g in goal:
        g[::30] = 0.0  # at the tip
    magnitude = rng.uniform(-1.0, 12.0, n)
    force = toward(goal, tip, magnitude)  # type: ignore[arg-type]
    for i in range(n):
        one = toward(
            (float(goal[0][i]), float(goal[1][i]), float(goal[2][i])),
            (float(tip[0][i]), float(tip[1][i]), float(tip[2][i])),
            float(magnitude[i]),
        )
        assert tuple(float(c[i]) for c in force) == one, i  # type: ignore[index]
    for axes, signs in (((0, 1, 2), (1.0, 1.0, 1.0)), ((1, 0, 2), (-1.0, 1.0, -1.0)),
                        ((2, 2, 0), (1.0, -1.0, 1.0))):  # fmt: skip
        m = DeviceMapping(axes=axes, signs=signs, f_max=7.0)
        dev = to_device_force(force, m)
        for i in range(n):
            f = tuple(float(c[i]) for c in force)  # type: ignore[index]
            want = [0.0, 0.0, 0.0]
            for k in range(3):  # the device vector as it was always built
                want[axes[k]] = signs[k] * f[k]
            norm = math.sqrt(want[0] * want[0] + want[1] * want[1] + want[2] * want[2])
            if norm > m.f_max:
                want = [w * (m.f_max / norm) for w in want]
            assert to_device_force(f, m) == tuple(want), (axes, i)  # type: ignore[arg-type]
            assert tuple(float(c[i]) for c in dev) == tuple(want), (axes, i)  # type: ignore[index]
