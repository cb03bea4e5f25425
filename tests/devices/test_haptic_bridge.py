"""The device bridge (issue 14): the force law in every state, rendered locally, made passive.

The delayed-channel tests co-simulate at 1 kHz, deterministically: the simulated device (a
mass with damping in a compliant hand), the bridge's renderer, and a remote side that answers
after a fixed delay each way. The remote is either the server's own episode step (zero delay:
the felt force against the server's) or a stand-in robot whose tip follows the command with a
first-order lag (the passivity tests: a stiff law on a lagging robot, which a delay destabilises).
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from app.control.guidance.assist_as_needed import AanForce
from app.control.haptics import ForceLaw, force_at, law_dict, law_from_dict, law_of
from app.control.mapping import DEFAULT_MAPPINGS
from app.control.paradigms import PRESETS
from app.control.passivity import PassivityParams, PassivityState, observe
from app.control.tick import ControlConfig, TickInput, initial, tick
from app.core.messages import OperatorCommand
from app.devices.haptic.mapping import BridgeMapping, load_mapping
from app.devices.haptic.render import LocalRenderer
from app.devices.haptic.simulated import SimulatedHapticDevice
from app.episode import episode
from app.episode.trial import OPERATOR_SEED_OFFSET
from app.sim.world import SimWorld

CONFIG = ControlConfig()
WS = CONFIG.workspace
# points inside the workspace the tick clamps to (base frame, m)
coord = st.floats(-WS.xy_max, WS.xy_max, allow_nan=False)
zed = st.floats(WS.z_min, WS.z_max, allow_nan=False)
points = st.tuples(coord, coord, zed)


@given(tips=st.lists(points, min_size=2, max_size=30), guidance=st.sampled_from(["aan", "fixed"]))
def test_law_at_the_tip_is_the_servers_force(tips: list[Any], guidance: str) -> None:
    """One definition: the law the state carries gives the tick's force at the tick's tip."""
    par = PRESETS["assist-as-needed" if guidance == "aan" else "fixed-assistance"]
    state = initial(CONFIG, tip=tips[0], paradigm=par)
    for tip in tips:
        state, out = tick(state, TickInput(tip=tip), 0.01, config=CONFIG)
        law = law_from_dict(law_dict(law_of(state, out, tip=tip, config=CONFIG)))
        f = force_at(law, tip)
        assert max(abs(a - b) for a, b in zip(f, out.force, strict=True)) < 1e-9


def test_no_law_in_a_hold() -> None:
    par = PRESETS["fixed-assistance"]
    state = initial(CONFIG, tip=CONFIG.scene.start_tip, paradigm=par)
    state, out = tick(state, TickInput(tip=(0.1, 0.1, 0.5), hold=True), 0.01, config=CONFIG)
    assert law_of(state, out, tip=(0.1, 0.1, 0.5), config=CONFIG).guidance == "none"


@given(
    v=st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 3),
    f=st.tuples(*[st.floats(-7.0, 7.0, allow_nan=False)] * 3),
    energy=st.floats(-1.0, 1.0, allow_nan=False),
)
@example(v=(6.103515625e-05,) * 3, f=(0.0, 0.0, 0.0), energy=1.0)  # alpha_max binds
def test_passivity_controller_never_lets_energy_past_the_budget(
    v: tuple[float, float, float], f: tuple[float, float, float], energy: float
) -> None:
    params = PassivityParams(budget=0.0, alpha_max=1e9)
    dt = 0.001
    s, out = observe(PassivityState(energy=energy), force=f, velocity=v, dt=dt, params=params)
    v2 = v[0] ** 2 + v[1] ** 2 + v[2] ** 2  # (as the controller sums it)
    if v2 >= params.min_speed**2:
        # the damper takes the excess, up to what its largest value takes at this speed (a
        # speed just above min_speed with 1 J to take needs more than alpha_max: found once)
        excess = energy + (f[0] * v[0] + f[1] * v[1] + f[2] * v[2]) * dt - params.budget
        left = max(0.0, excess - params.alpha_max * v2 * dt)
        assert s.energy <= params.budget + left + 1e-12
    # the controller only ever opposes the motion
    assert sum((o - a) * b for o, a, b in zip(out, f, v, strict=True)) <= 1e-12


def _lagging_robot(delay_s: float, *, passivity: bool, seconds: float = 6.0) -> dict[str, Any]:
    """A stiff assist-as-needed law (k 50 N/m) on a robot whose tip lags the command (0.15 s)."""
    server = DEFAULT_MAPPINGS["haptic"]
    r = LocalRenderer(mapping=BridgeMapping(mode="position"), server=server, passivity=passivity)
    dev = SimulatedHapticDevice(operator=None, hand_damping=1.0)
    dev.open()
    dev.x = (0.01, 0.0, 0.0)  # the hand is let go 1 cm off centre
    dt, lag = 0.001, 1.0 - math.exp(-0.01 / 0.15)
    n_delay = round(delay_s / dt)
    up: deque[tuple[int, int, tuple[float, float, float]]] = deque()
    down: deque[tuple[int, ForceLaw, int]] = deque()
    tip, seq, latest = (0.04, 0.0, 0.0), 0, None
    xs, energy, out_energy = [], 0.0, []
    for n in range(int(seconds / dt)):
        rd = dev.read(dt)
        assert rd.velocity is not None
        out = r.step(rd.position, rd.velocity, dt)
        dev.render(out.force)
        energy += sum(a * b for a, b in zip(out.force, rd.velocity, strict=True)) * dt
        if n % 10 == 0:  # 100 Hz commands and ticks
            seq += 1
            r.on_sent(seq)
            up.append((n + n_delay, seq, out.vector))
        while up and up[0][0] <= n:
            _, s, vec = up.popleft()
            latest = (s, vec)
        if n % 10 == 0 and latest is not None:
            c = tuple(server.position_scale * v for v in latest[1])
            tip = (tip[0] + lag * (c[0] - tip[0]), tip[1], tip[2])
            law = AanForce(
                goal=(0.0, 0.0, 0.0), anchor=tip, k=50.0, f_max=7.0, th_d=0.0, speed=0.0,
                magnitude=0.0,
            )  # fmt: skip
            down.append((n + n_delay, law, latest[0]))
        while down and down[0][0] <= n:
            _, law, s = down.popleft()
            r.on_state(law, s)
        xs.append(rd.position[0])
        out_energy.append(energy)
    second = int(1.0 / dt)
    return {
        "first": max(xs[second : 2 * second]) - min(xs[second : 2 * second]),
        "last": max(xs[-second:]) - min(xs[-second:]),
        "energy_max": max(out_energy),
    }


def test_delay_without_the_controller_grows_the_oscillation() -> None:
    r = _lagging_robot(0.15, passivity=False)
    assert r["last"] > 2.0 * r["first"]
    assert r["energy_max"] > 1.0  # J put out by the device


def test_delay_with_the_controller_stays_passive() -> None:
    r = _lagging_robot(0.15, passivity=True)
    assert r["last"] <= r["first"]
    assert r["energy_max"] <= 0.05


def test_zero_delay_felt_force_matches_the_servers() -> None:
    """The server's own episode step and the simulated operator's device, no delay: the force
    the device renders at 1 kHz against the server's force of the tick in use."""
    par = PRESETS["fixed-assistance"]
    world = SimWorld(scene=CONFIG.scene)
    obs = world.reset(seed=0)
    state = initial(CONFIG, tip=obs.tip, paradigm=par)
    server = DEFAULT_MAPPINGS["haptic"]
    r = LocalRenderer(mapping=load_mapping("simulated"), server=server)
    dev = SimulatedHapticDevice(operator="expert", seed=OPERATOR_SEED_OFFSET, scene=CONFIG.scene)
    dev.open()
    from app.client import view_from_state

    err2, n_err, f_max, peak = 0.0, 0, CONFIG.laws["fixed"].f_max, 0.0
    force_dev = (0.0, 0.0, 0.0)
    seq = 0
    for n in range(8000):  # 8 s
        rd = dev.read(0.001)
        assert rd.velocity is not None
        out = r.step(rd.position, rd.velocity, 0.001)
        dev.render(out.force)
        if n % 10 == 0:
            seq += 1
            r.on_sent(seq)
            cmd = OperatorCommand(vector=out.vector, mode="rate", device="haptic")
            step = episode.step(
                world,
                state,
                obs,
                cmd,
                config=CONFIG,
                dt=0.01,
                t=state.t,
            )
            law = law_of(step.state, step.out, tip=obs.tip, config=CONFIG)
            state, obs, force_dev = step.state, step.obs, step.out.force_device
            r.on_state(law, seq)
            frame = {
                "t": state.t,
                "tip": list(obs.tip),
                "tip_true": list(obs.tip_true),
                "items": [list(p) for p in obs.items],
                "holding": None,
                "alpha_target": list(par.alpha),
                "force_device": list(force_dev),
            }
            dev.observe(view_from_state(frame), 0.01)
        e = [a - b for a, b in zip(out.force, force_dev, strict=True)]
        err2 += sum(x * x for x in e)
        n_err += 1
        peak = max(peak, math.sqrt(sum(f * f for f in force_dev)))
    assert peak > 1.0  # the law was doing something
    assert math.sqrt(err2 / n_err) <= 0.02 * f_max


def test_mapping_files_load_and_bad_ones_are_one_line(tmp_path: Any) -> None:
    for device in ("simulated", "forcedimension", "falcon", "inverse3", "gamepad", "spacemouse"):
        load_mapping(device)
    bad = tmp_path / "m.json"
    bad.write_text('{"axes": [0, 0, 1]}')
    with pytest.raises(ValueError, match="permutation"):
        load_mapping("falcon", str(bad))


def test_position_clutch_recentres_without_a_jump() -> None:
    server = DEFAULT_MAPPINGS["haptic"]
    r = LocalRenderer(mapping=BridgeMapping(mode="position"), server=server)
    assert r.step((0.02, 0.0, 0.0), (0.0, 0.0, 0.0), 0.001).vector[0] == pytest.approx(0.02)
    r.step((0.02, 0.0, 0.0), (0.0, 0.0, 0.0), 0.001, clutch=True)
    held = r.step((-0.03, 0.0, 0.0), (0.0, 0.0, 0.0), 0.001, clutch=True)
    assert held.vector[0] == pytest.approx(0.02)  # the command stays while the hand moves
    after = r.step((-0.03, 0.0, 0.0), (0.0, 0.0, 0.0), 0.001)
    assert after.vector[0] == pytest.approx(0.02)  # released: it goes on from there
    assert r.step((-0.02, 0.0, 0.0), (0.0, 0.0, 0.0), 0.001).vector[0] == pytest.approx(0.03)


def _sgm(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", "bridge", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def _one_line(p: subprocess.CompletedProcess[str]) -> str:
    assert p.returncode != 0
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    return lines[0]


def test_wrong_token_and_busy_slot_are_one_line(live_server: Any) -> None:
    line = _one_line(_sgm("--device", "simulated", "--url", live_server.url, "--token", "nope"))
    assert "unauthorized" in line and "--token" in line
    from websockets.sync.client import connect

    with connect(  # on the link's own port: the sync client follows no redirect
        f"{live_server.operator_ws_url}?token={live_server.operator_token}", close_timeout=0.1
    ) as ws:
        ws.recv()
        line = _one_line(
            _sgm(
                "--device",
                "simulated",
                "--url",
                live_server.url,
                "--token",
                live_server.operator_token,
            )
        )
        assert "operator_busy" in line and "--takeover" in line


def test_missing_sdk_and_no_server_are_one_line(free_port: Callable[[], int]) -> None:
    line = _one_line(_sgm("--device", "spacemouse", "--url", "http://127.0.0.1:1", "--token", "t"))
    assert "pip install 'sgm-console[spacemouse]'" in line
    url = f"http://127.0.0.1:{free_port()}"
    line = _one_line(_sgm("--device", "simulated", "--url", url, "--token", "t"))
    assert "sgm serve" in line


def test_the_simulated_hand_takes_a_profile_file(
    tmp_path: Path, free_port: Callable[[], int]
) -> None:
    """``--operator FILE.json`` as ``sgm simulate`` takes it; a bad field is one line naming it."""
    import json

    from app.operators import load_profile, profile_dict

    good, bad = tmp_path / "fitted.json", tmp_path / "bad.json"
    good.write_text(json.dumps({**profile_dict(load_profile("naive")), "name": "fitted"}))
    bad.write_text(json.dumps({**profile_dict(load_profile("naive")), "hand_stiffness": 0}))
    url = f"http://127.0.0.1:{free_port()}"  # nobody there: the file was taken
    common = ("--device", "simulated", "--url", url, "--token", "t", "--operator")
    assert "sgm serve" in _one_line(_sgm(*common, str(good)))
    p = _sgm(*common, str(bad))
    assert p.returncode == 2 and "field 'hand_stiffness': must be > 0" in p.stderr


@pytest.mark.slow
def test_a_whole_trial_through_the_bridge(
    live_server_factory: Callable[..., Any], compact_scene: Any
) -> None:
    """The simulated operator's device finishes the task over the socket and says so; the
    server records the bridge's own figures (device rate, state age) from its commands. (The
    compact scene's one cube near the tip: the default scene's two took 40 s of a 1 kHz device
    loop; tests/api/test_api_ws.py runs a whole default-scene trial through the socket.)"""
    import json

    live_server = live_server_factory(scene_file=str(compact_scene.path))

    links: list[dict[str, object]] = []
    live_server.runtime.event_sinks.append(
        lambda kind, data: links.append(data) if kind == "device_link" else None
    )
    p = _sgm(
        "--device",
        "simulated",
        "--url",
        live_server.url,
        "--token",
        live_server.operator_token,
        "--seconds",
        "240",
        "--json",
    )
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["completed"] is True and s["execution_time_s"] > 0
    for key in ("device_rate_hz", "command_rate_hz", "state_age_ms", "force_error_n"):
        assert key in s
    assert links, "no device_link event from the bridge's commands"
    assert all(float(e["device_hz"]) > 0 and float(e["state_age_ms"]) >= 0 for e in links)  # type: ignore[arg-type]
