"""The simulator as a robot backend."""

from __future__ import annotations

from app.devices.base import RobotBackend
from app.sim.world import SimWorld


class SimulatedRobot(SimWorld, RobotBackend):
    """:class:`~app.sim.world.SimWorld` behind the :class:`RobotBackend` interface."""
