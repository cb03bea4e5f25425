"""The values that cross between the parts of one tick, each defined once.

``MotorCommand`` goes from the controller to a robot backend, ``Observation`` comes back;
``OperatorCommand`` goes from a teleoperator to the controller, ``OperatorView`` back to it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from app.core.vectors import Vec3

Mode = Literal["position", "rate"]
Device = Literal["haptic", "gamepad", "keyboard"]
ItemEventKind = Literal["captured", "released", "landed"]


@dataclass(frozen=True, slots=True)
class MotorCommand:
    """What the low-level controller sends: three steering motor velocities (rad/s) and the
    reel velocity (m/s, positive pays out tail so the robot grows)."""

    s1: float = 0.0
    s2: float = 0.0
    s3: float = 0.0
    reel: float = 0.0

    @staticmethod
    def hold() -> MotorCommand:
        return _HOLD


_HOLD = MotorCommand()


@dataclass(frozen=True, slots=True)
class GripperEvent:
    """An item changing hands: captured by the gripper, released by it, landed on the table."""

    kind: ItemEventKind
    item: int
    pos: Vec3


@dataclass(frozen=True, slots=True)
class Observation:
    """What the controller and the recorder see after a step."""

    t: float
    tip: Vec3  # tracker measurement
    tip_true: Vec3  # simulator truth (NaN on hardware)
    pressure: float
    holding: int | None  # ground truth (a grasp sensor the real system lacked)
    items: tuple[Vec3, ...]
    wrinkle: float
    length: float
    events: tuple[GripperEvent, ...] = ()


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
