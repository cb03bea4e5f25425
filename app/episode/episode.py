"""One episode step, shared by the live loop and headless trials so they cannot drift apart.

    operator command -> tick input -> tick -> recorded sample -> done check -> backend step

Where the command comes from (a simulated operator, the WebSocket latch), the time base and
what happens to the sample afterwards (a list, the recorder, the state frame) stay with the
caller. Plain functions and a frozen dataclass, so that ``app.accel`` can compile it with
:mod:`app.episode.trial`.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.control.tick import ControlConfig, ControllerState, TickOutput, tick, tick_input
from app.core.interfaces import RobotBackend
from app.core.messages import Observation, OperatorCommand
from app.episode.samples import Sample, record


@dataclass(frozen=True, slots=True)
class Step:
    """What one step produced; ``obs`` is the backend's reply, the next step's input."""

    state: ControllerState
    out: TickOutput
    sample: Sample
    done: bool  # the goal sequence is finished and no item is still in flight (per run)
    obs: Observation


def step(
    backend: RobotBackend,
    state: ControllerState,
    obs: Observation,
    command: OperatorCommand,
    *,
    config: ControlConfig,
    dt: float,
    t: float,
    hold: bool = False,
    lateness_ms: float = 0.0,
) -> Step:
    """Advance the controller and the robot by one period of ``dt`` seconds.

    ``t`` is the sample's time (callers keep their own time base); ``command``'s buttons are
    the levels in force (the live loop gives its latched ones). The backend is stepped even on
    the done tick, as the live robot keeps running.
    """
    inp = tick_input(command, obs, hold=hold)
    state, out = tick(state, inp, dt, config=config)
    sample = record(
        t=t,
        obs=obs,
        out=out,
        state=state,
        device_vector=command.vector,
        gripper=command.gripper,
        grasped=command.grasped,
        item_status=backend.item_status(),
        lateness_ms=lateness_ms,
    )
    done = (out.phase == "done") & backend.all_settled()  # per run in a batch
    nxt = backend.step(out.motor, gripper_on=command.gripper, dt=dt)
    return Step(state=state, out=out, sample=sample, done=done, obs=nxt)
