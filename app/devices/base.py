"""The two device abstractions every part of the loop talks to.

A :class:`Teleoperator` produces operator commands (a person through a WebSocket bridge, or a
simulated operator) and receives the guidance force; a :class:`RobotBackend` takes motor
commands and returns observations (the simulator, or the hardware over serial).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from app.control.mapping import Device, Mode
from app.sim.robot import MotorCommand
from app.sim.scene import Scene

if TYPE_CHECKING:  # the simulator implements RobotBackend, so only the type is imported here
    from app.sim.world import Observation

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class OperatorCommand:
    """What an operator sends each period: a device vector and the two button levels."""

    vector: Vec3 = (0.0, 0.0, 0.0)
    mode: Mode = "rate"
    device: Device = "haptic"
    gripper: bool = False
    grasped: bool = False


@dataclass(frozen=True, slots=True)
class OperatorView:
    """What an operator perceives of the task (a person sees it in the 3D view)."""

    t: float
    tip: Vec3
    items: tuple[Vec3, ...]
    holding: int | None
    controls: tuple[bool, bool, bool]  # axes whose command the operator owns
    force_device: Vec3  # guidance force on the hand, device frame


class Teleoperator(Protocol):
    """A source of operator commands (a person behind the WebSocket, or a simulated one)."""

    def reset(self, *, seed: int | None = None, scene: Scene | None = None) -> None: ...

    def act(self, view: OperatorView, dt: float) -> OperatorCommand: ...


class RobotBackend(Protocol):
    """A robot the control loop drives: the simulator, or the hardware.

    A protocol rather than a base class, so the simulator can be compiled (``app.accel``)
    while a backend written in plain Python may still subclass this to say what it is.
    """

    def reset(self, *, seed: int | None = None, scene: Scene | None = None) -> Observation: ...

    def step(self, cmd: MotorCommand, *, gripper_on: bool, dt: float) -> Observation: ...

    def close(self) -> None:
        """Release ports and threads."""

    def status(self) -> dict[str, object]:
        """Health for ``GET /api/health``: a backend that can fail says how."""
