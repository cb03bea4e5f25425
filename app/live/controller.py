"""The robot and the controller state between live ticks: what a reset restarts, what a tick
advances. Not thread-safe by itself: :class:`app.live.runtime.Runtime` holds its lock around
every call, since the loop's thread ticks while REST threads reset and switch."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from app.control.mapping import DEFAULT_MAPPINGS, to_device_force
from app.control.paradigms import Paradigm
from app.control.tick import ControlConfig, ControllerState, TickOutput, initial, switch
from app.core.interfaces import RobotBackend
from app.core.messages import Device, MotorCommand, Observation
from app.core.scene import Scene
from app.episode import episode
from app.episode.samples import Sample, record
from app.live.slot import Turn


@dataclass(frozen=True, slots=True)
class Ticked:
    """One tick (or a reset's idle one): what it saw, what it produced, what it recorded."""

    obs: Observation  # what the tick saw
    out: TickOutput
    sample: Sample
    finished: bool = False  # this tick finished the task (the first done tick since a reset)


class LiveController:
    """Owns the backend's latest observation and the controller state; ``period`` is a tick."""

    def __init__(self, *, world: RobotBackend, config: ControlConfig, period: float) -> None:
        self.world = world
        self.config = config
        self.period = period
        self.scene_version = 0  # increments when the layout changes
        self.obs: Observation
        self.state: ControllerState
        self.done = False

    def restart(
        self, *, paradigm: Paradigm, scene: Scene | None, seed: int | None, device: Device
    ) -> Ticked:
        """A new trial: the robot (and scene) first, since if that fails nothing changed; then
        the controller from the measured tip. The idle tick has the operator's ``device`` at
        rest, its buttons off, as the operator slot's reset leaves them."""
        obs = self.world.reset(seed=seed, scene=scene)
        if scene is not None and scene != self.config.scene:
            self.config = replace(self.config, scene=scene)
            self.scene_version += 1
        self.obs = obs
        self.state = initial(self.config, tip=obs.tip, paradigm=paradigm)
        self.done = False
        idle = self._idle(device)
        sample = record(
            t=self.state.t,
            obs=obs,
            out=idle,
            state=self.state,
            device_vector=(0.0, 0.0, 0.0),
            gripper=False,
            grasped=False,
            item_status=self.world.item_status(),
        )
        return Ticked(obs=obs, out=idle, sample=sample)

    def _idle(self, device: Device) -> TickOutput:
        """No tick yet: at rest, no force."""
        mapping = self.config.mappings.get(device, DEFAULT_MAPPINGS["keyboard"])
        goal = self.state.goal
        return TickOutput(
            desired=self.state.desired,
            goal=goal.goal,
            force=(0.0, 0.0, 0.0),
            force_device=to_device_force((0.0, 0.0, 0.0), mapping),
            distance=math.dist(goal.goal, self.obs.tip),
            stiffness=0.0,
            phase=goal.phase,
            item=goal.item + 1,
            motor=MotorCommand.hold(),
            psi=(0.0, 0.0, 0.0, 0.0),
        )

    def switch(self, p: Paradigm) -> None:
        """Live and bumpless: the weights ramp, the goal and the trial go on."""
        self.state = switch(self.state, p)

    def step(self, turn: Turn, *, lateness_ms: float) -> Ticked:
        """One tick of the episode step (app/episode/episode.py) with the slot's turn."""
        obs, state = self.obs, self.state
        in_force = replace(turn.command, gripper=turn.gripper, grasped=turn.grasped)
        r = episode.step(
            self.world,
            state,
            obs,
            in_force,
            config=self.config,
            dt=self.period,
            t=state.t,
            hold=turn.hold,
            lateness_ms=lateness_ms,
        )
        self.state, self.obs = r.state, r.obs
        finished = bool(r.done) and not self.done
        self.done = self.done or finished
        return Ticked(obs=obs, out=r.out, sample=r.sample, finished=finished)
