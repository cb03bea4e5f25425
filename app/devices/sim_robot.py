"""The simulator as a robot backend, and the simulated operator as a teleoperator.

Both satisfy the protocols of :mod:`app.devices.base` structurally (so they can be compiled by
``app.accel``); the two functions below make mypy check that they do.
"""

from __future__ import annotations

from app.devices.base import RobotBackend, Teleoperator
from app.operators.human import SimulatedOperator
from app.sim.world import SimWorld

SimulatedRobot = SimWorld


def _is_robot_backend(robot: SimWorld) -> RobotBackend:
    return robot


def _is_teleoperator(operator: SimulatedOperator) -> Teleoperator:
    return operator
