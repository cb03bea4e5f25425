"""The episode step is the one step both callers run: headless trials and the live loop give
the samples a plain loop over :func:`app.episode.episode.step` gives, for the same seed and
commands."""

from __future__ import annotations

from app.config import Settings
from app.control.paradigms import PRESETS
from app.control.tick import ControlConfig, initial, switch
from app.core.messages import OperatorCommand, OperatorView
from app.episode import episode
from app.episode.samples import Sample
from app.episode.trial import OPERATOR_SEED_OFFSET, run_trial
from app.live.protocol import Buttons, Command
from app.live.runtime import Runtime
from app.operators.human import PROFILES, SimulatedOperator
from app.sim.world import SimWorld


def test_run_trial_is_a_loop_over_the_episode_step() -> None:
    paradigm, seed, dt = PRESETS["asme"], 3, 0.01
    result = run_trial(paradigm, operator="naive", seed=seed)
    assert result.metrics.completed
    cfg = ControlConfig()
    world = SimWorld(scene=cfg.scene)
    obs = world.reset(seed=seed)
    human = SimulatedOperator(PROFILES["naive"], scene=cfg.scene)
    human.reset(seed=seed + OPERATOR_SEED_OFFSET)
    state = initial(cfg, tip=obs.tip, paradigm=paradigm)
    controls = (False, False, True)  # asme: the operator owns z only
    force = (0.0, 0.0, 0.0)
    samples: list[Sample] = []
    for k in range(len(result.samples)):
        t = k * dt
        cmd = human.act(OperatorView(t, obs.tip_true, obs.items, obs.holding, controls, force), dt)
        r = episode.step(world, state, obs, cmd, config=cfg, dt=dt, t=t)
        state, obs, force = r.state, r.obs, r.out.force_device
        samples.append(r.sample)
        assert r.done == (k == len(result.samples) - 1)  # the trial ends on the first done tick
    assert samples == result.samples


def _command(k: int) -> Command:
    held = (k // 40) % 2 == 1
    return Command(
        type="command",
        seq=k,
        device="keyboard",
        mode="rate",
        vector=(0.4 * ((k // 25) % 3 - 1), 0.3, 0.6),
        buttons=Buttons(gripper=held, grasped=held),
    )


def test_the_live_loop_runs_the_same_step() -> None:
    """Scripted commands through the runtime (paradigm switch, buttons, then a dropped
    operator: the watchdog holds) and through the bare step give the same samples."""
    settings = Settings(experimenter_token="e", operator_token="o", seed=7)
    rt = Runtime(settings=settings, robot=SimWorld(), clock=lambda: 0.0)
    live: list[Sample] = []
    rt.sample_sinks.append(live.append)
    rt.connect_operator(takeover=False)
    for k in range(240):
        if k == 100:
            rt.set_paradigm(PRESETS["asme"])
        if k < 160:
            rt.submit(_command(k))
        elif k == 160:
            rt.disconnect_operator()
        rt.step(now=0.0)

    world = SimWorld()
    obs = world.reset(seed=7)
    cfg = rt.config
    state = initial(cfg, tip=obs.tip, paradigm=PRESETS["full-teleoperation"])
    cmd = OperatorCommand(device="keyboard")
    manual: list[Sample] = []
    for k in range(240):
        if k == 100:
            state = switch(state, PRESETS["asme"])
        hold = k >= 160
        if not hold:
            msg = _command(k)
            assert msg.buttons is not None
            cmd = OperatorCommand(
                vector=msg.vector,
                mode=msg.mode,
                device=msg.device,
                gripper=msg.buttons.gripper,
                grasped=msg.buttons.grasped,
            )
        r = episode.step(world, state, obs, cmd, config=cfg, dt=rt.period, t=state.t, hold=hold)
        state, obs = r.state, r.obs
        manual.append(r.sample)
    assert manual == live
    assert rt.latest().sample == live[-1] and rt.latest().tick == 240
    assert any(s.gripper for s in live) and any(s.paradigm == "asme" for s in live)
