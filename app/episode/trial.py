"""Headless trials: a simulated operator, the tick and the simulator, faster than real time.

Each period is :func:`app.episode.episode.step`, the same step the live loop runs. With a device
port (:mod:`app.episode.port`) the operator's hand holds a simulated haptic device that renders
the guidance law the states carry, through the bridge's renderer and passivity controller.
"""

from __future__ import annotations

import gc
from dataclasses import dataclass, field

from app.control.haptics import NO_LAW, ForceLaw, law_of
from app.control.paradigms import Paradigm
from app.control.tick import ControlConfig, initial
from app.core.messages import OperatorCommand, OperatorView
from app.episode.episode import step as episode_step
from app.episode.metrics import Metrics, compute
from app.episode.port import HeadlessPort, PortSpec
from app.episode.samples import Sample
from app.operators.human import PROFILES, OperatorProfile, SimulatedOperator
from app.sim.network import Network, NetworkSpec
from app.sim.world import SimParams, SimWorld

OPERATOR_SEED_OFFSET = 1_000_003  # the operator's stream differs from the world's


@dataclass(frozen=True, slots=True)
class TrialResult:
    paradigm: Paradigm
    operator: str
    seed: int
    rate_hz: float
    metrics: Metrics
    samples: list[Sample] = field(repr=False)
    # the channel it ran over and its counts (sent, lost per channel); None: a direct link
    network: dict[str, object] | None = None
    # the device port's figures (app/episode/port.py); None: the static compliant hand
    port: dict[str, float | bool] | None = None

    def summary(self) -> dict[str, object]:
        """The JSON object ``sgm simulate --json`` prints (``network`` only when injected, so
        a direct trial's output is what it always was; ``port`` likewise)."""
        out: dict[str, object] = {
            "paradigm": self.paradigm.label,  # (a non-preset by its alpha and guidance)
            "alpha": list(self.paradigm.alpha),
            "guidance": self.paradigm.guidance,
            "operator": self.operator,
            "seed": self.seed,
            "rate_hz": self.rate_hz,
            **self.metrics.to_dict(),
        }
        if self.network is not None:
            out["network"] = self.network
        if self.port is not None:
            out["port"] = self.port
        return out


@dataclass(frozen=True, slots=True)
class StateFrame:
    """What comes down the state channel: the view, and for a device port the law in force
    and the newest command the tick has applied (a ``state`` frame's ``law``, ``seq_ack``)."""

    view: OperatorView
    law: ForceLaw
    seq_ack: int | None


def run_trial(
    paradigm: Paradigm,
    *,
    operator: str | OperatorProfile = "expert",
    seed: int = 0,
    rate_hz: float = 100.0,
    max_time_s: float = 300.0,
    config: ControlConfig | None = None,
    sim: SimParams | None = None,
    network: NetworkSpec | None = None,
    port: PortSpec | None = None,
) -> TrialResult:
    """Run one whole two-item trial; deterministic given its arguments.

    With an active ``network`` the operator acts on the latest view that has come down the
    state channel and the tick applies the latest command that has come up the command
    channel (holding still until the first one arrives). ``operator`` is a built-in profile's
    name or a profile (from a file); the result carries its name. With ``port`` the operator
    drives a simulated haptic device (:mod:`app.episode.port`) instead of the static hand.
    The world and the operator draw the numbers that run ``seed`` draws in
    :func:`app.episode.batch.run_batch` (:mod:`app.core.draws`): the same trial on either path.
    """
    if rate_hz <= 0:
        raise ValueError("rate_hz must be positive")
    cfg = config or ControlConfig()
    dt = 1.0 / rate_hz
    world = SimWorld(scene=cfg.scene, params=sim)
    profile = PROFILES[operator] if isinstance(operator, str) else operator
    human = SimulatedOperator(profile, scene=cfg.scene)
    obs = world.reset(seed=seed)
    human.reset(seed=seed + OPERATOR_SEED_OFFSET)
    dev: HeadlessPort | None = None
    if port is not None:  # the same operator stream, now deciding for the hand on the device
        dev = HeadlessPort(
            port,
            operator=profile,
            seed=seed + OPERATOR_SEED_OFFSET,
            scene=cfg.scene,
            server=cfg.mappings["haptic"],
        )
    state = initial(cfg, tip=obs.tip, paradigm=paradigm)
    controls = (paradigm.alpha[0] < 1.0, paradigm.alpha[1] < 1.0, paradigm.alpha[2] < 1.0)
    force_device = (0.0, 0.0, 0.0)
    samples: list[Sample] = []
    completed = False
    net: Network[tuple[int, OperatorCommand], StateFrame] | None = None
    if network is not None and network.active:
        net = Network(network, seed=seed)
    seen: StateFrame | None = None  # delayed: the newest state the operator has
    applied = OperatorCommand(device="keyboard")  # delayed: the newest command the tick has
    law: ForceLaw = NO_LAW  # the law after the last tick (only a device port renders it)
    ack: int | None = None  # the number of the command the last tick applied
    # the loop allocates a few objects per tick and frees them by reference counting; the
    # cyclic collector would only rescan the growing sample list (5-10 % of a run), so it waits
    collecting = gc.isenabled()
    gc.disable()
    try:
        for k in range(int(max_time_s * rate_hz) + 1):
            t = k * dt
            view = OperatorView(t, obs.tip_true, obs.items, obs.holding, controls, force_device)
            if dev is not None:
                frame = StateFrame(view, law, ack)
                if net is None:
                    arrivals = [frame]
                else:
                    net.states.send(t, frame)
                    arrivals = [f for _, f in net.states.receive(t)]
                if arrivals:
                    seen = arrivals[-1]
                    dev.on_state(t, seen.law, seen.seq_ack)
                if seen is not None:  # before the first state arrives the operator waits
                    dev.look(seen.view, dt)
                    sent = (k, dev.command(k))
                    if net is None:
                        ack, applied = sent
                    else:
                        net.commands.send(t, sent)
                if net is not None:
                    got = net.commands.receive(t)
                    if got:
                        ack, applied = got[-1][1]
                cmd = applied
            elif net is None:
                cmd = human.act(view, dt)
            else:
                net.states.send(t, StateFrame(view, NO_LAW, None))
                views = net.states.receive(t)
                if views:
                    seen = views[-1][1]
                if seen is not None:  # before the first view arrives the operator waits
                    net.commands.send(t, (k, human.act(seen.view, dt)))
                arrived = net.commands.receive(t)
                if arrived:
                    applied = arrived[-1][1][1]
                cmd = applied
            r = episode_step(world, state, obs, cmd, config=cfg, dt=dt, t=t)
            if dev is not None:
                law = law_of(r.state, r.out, tip=obs.tip, config=cfg)
                dev.run(t, dt)  # the hand and the device over this period
            state, obs, force_device = r.state, r.obs, r.out.force_device
            samples.append(r.sample)
            if r.done:
                completed = True
                break
    finally:
        if collecting:
            gc.enable()
    metrics = compute(samples, cfg.scene, completed=completed)
    echo: dict[str, object] | None = None
    if net is not None:
        echo = {
            **net.spec.to_dict(),
            "commands_sent": net.commands.sent,
            "commands_lost": net.commands.lost,
            "states_sent": net.states.sent,
            "states_lost": net.states.lost,
        }
    figures = dev.figures() if dev is not None else None
    return TrialResult(paradigm, profile.name, seed, rate_hz, metrics, samples, echo, figures)
