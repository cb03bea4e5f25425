"""The robot backend the settings ask for."""

from __future__ import annotations

from app.config import Settings
from app.core.interfaces import RobotBackend
from app.core.scene import Scene
from app.sim.world import SimParams


def open_robot(settings: Settings, *, scene: Scene, sim: SimParams | None = None) -> RobotBackend:
    """The simulator, or the real robot over serial and motion capture."""
    if settings.robot == "hardware":
        from app.devices.hardware import open_hardware

        assert settings.serial_url is not None  # checked by Settings
        return open_hardware(
            serial_url=settings.serial_url,
            baudrate=settings.serial_baud,
            mocap_udp=settings.mocap_udp,
            base_T_mocap_file=settings.base_t_mocap_file,
            mocap_scale=settings.mocap_scale,
            scene=scene,
            tip_stale_s=settings.tip_stale_ms / 1000.0,
            telemetry_stale_s=settings.telemetry_stale_ms / 1000.0,
        )
    from app.sim.world import SimWorld

    return SimWorld(scene=scene, params=sim)
