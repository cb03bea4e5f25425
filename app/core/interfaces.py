"""The two device abstractions every part of the loop talks to.

A :class:`Teleoperator` produces operator commands (a person through a WebSocket bridge, or a
simulated operator) and receives the guidance force; a :class:`RobotBackend` takes motor
commands and returns observations (the simulator, or the hardware over serial). Protocols
rather than base classes, so the simulator can be compiled (``app.accel``) while a backend
written in plain Python may still subclass them to say what it is.
"""

from __future__ import annotations

from typing import Protocol

from app.core.messages import MotorCommand, Observation, OperatorCommand, OperatorView
from app.core.scene import Scene

ItemStatus = str  # "table" | "held" | "falling" in the simulator; "unknown" where not sensed


class BackendError(RuntimeError):
    """A robot backend could not do what was asked: the hardware is missing, did not return to
    its start pose, its tracker went quiet. The message says what to check."""


class Teleoperator(Protocol):
    """A source of operator commands (a person behind the WebSocket, or a simulated one)."""

    def reset(self, *, seed: int | None = None, scene: Scene | None = None) -> None: ...

    def act(self, view: OperatorView, dt: float) -> OperatorCommand: ...


class RobotBackend(Protocol):
    """A robot the control loop drives: the simulator, or the hardware."""

    def reset(self, *, seed: int | None = None, scene: Scene | None = None) -> Observation: ...

    def step(self, cmd: MotorCommand, *, gripper_on: bool, dt: float) -> Observation: ...

    def item_status(self) -> tuple[ItemStatus, ...]:
        """Each item's state for the record; ``"unknown"`` for what the backend cannot sense."""
        ...

    def all_settled(self) -> bool:
        """No item in flight: a finished task is over only once the last cube has landed."""
        ...

    def emergency_stop(self, on: bool) -> None:
        """Latch (``True``) or release the backend's own stop, at once and apart from ``step``:
        the hardware sends its stop line to the microcontroller (docs/hardware.md). Called from
        any thread, also during ``step`` or ``reset`` (a reset then moves the robot no more)."""
        ...

    def close(self) -> None:
        """Release ports and threads."""
        ...

    def status(self) -> dict[str, object]:
        """Health for ``GET /api/health``: a backend that can fail says how."""
        ...
