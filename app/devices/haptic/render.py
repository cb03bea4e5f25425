"""The bridge's device-side loop body: command tracking, the clutch, local rendering, passivity.

:class:`LocalRenderer` runs once per device sample (about 1 kHz). It keeps the robot-frame
command the device has sent (the server's own mapping, from ``welcome.mappings``), so it knows
where the device has moved the command since the command the latest ``state`` acknowledges;
the point the law is evaluated at is that state's tip (the law's ``anchor``) moved by the same
amount. At zero delay the point is the tip the server used and the force is the server's; in
between states it follows the hand, so the force is continuous at the device rate. The
passivity controller (:mod:`app.control.passivity`) then bounds what a delayed law can inject.
Stale or no law: zero force (the server holds the robot on silence; the device lets go).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from app.control.haptics import NO_LAW, ForceLaw, force_at, potential_change
from app.control.mapping import DeviceMapping, to_device_force, to_robot
from app.control.passivity import PassivityParams, PassivityState, observe
from app.core.vectors import ZERO, Vec3
from app.devices.haptic.mapping import BridgeMapping, to_device, to_protocol


@dataclass(frozen=True, slots=True)
class Rendered:
    vector: Vec3  # the protocol command vector to send
    force: Vec3  # N, device frame, after the passivity controller
    law_force: Vec3  # N, protocol device frame, before it (what the law asks for)
    clutched: bool


class LocalRenderer:
    def __init__(
        self,
        *,
        mapping: BridgeMapping,
        server: DeviceMapping,
        passivity: bool = True,
        params: PassivityParams | None = None,
        history: int = 4096,
    ) -> None:
        self.mapping, self.server = mapping, server
        self.passivity = passivity
        if params is None:  # rate mode has no potential to account with: one stroke's worth
            budget = 0.0 if mapping.mode == "position" else server.f_max * server.max_abs
            params = PassivityParams(budget=budget)
        self.params = params
        self.po = PassivityState()
        self.law: ForceLaw = NO_LAW
        self.ack: int | None = None
        self.cmd: Vec3 = ZERO  # robot-frame command the device has produced (relative)
        self.sent: deque[tuple[int, Vec3]] = deque(maxlen=history)
        self.offset: Vec3 = ZERO  # clutch offset, protocol frame
        self.frozen: Vec3 | None = None  # the vector held while the clutch is pressed
        self.vector: Vec3 = ZERO
        self.point: Vec3 | None = None

    def on_state(self, law: ForceLaw, seq_ack: int | None) -> None:
        """A new ``state`` arrived."""
        self.law, self.ack = law, seq_ack

    def drop_law(self) -> None:
        """The link is gone or stale: render nothing."""
        self.law = NO_LAW

    def on_sent(self, seq: int) -> None:
        """The command ``seq`` carried :attr:`vector`; remember the command it produced."""
        self.sent.append((seq, self.cmd))

    def _cmd_at_ack(self) -> Vec3:
        if self.ack is None:
            return self.cmd
        for seq, cmd in reversed(self.sent):
            if seq <= self.ack:
                return cmd
        return self.cmd

    def step(self, position: Vec3, velocity: Vec3, dt: float, *, clutch: bool = False) -> Rendered:
        m, s = self.mapping, self.server
        raw = to_protocol(position, m)
        if m.mode == "position":
            if clutch:  # re-centre: the command stays where it was while the hand moves
                if self.frozen is None:
                    self.frozen = self.vector
            elif self.frozen is not None:
                f = self.frozen
                self.offset = (f[0] - raw[0], f[1] - raw[1], f[2] - raw[2])
                self.frozen = None
            o = self.offset
            vec = self.frozen or (raw[0] + o[0], raw[1] + o[1], raw[2] + o[2])
        else:
            vec = raw
        lim = s.max_abs
        vec = (
            max(-lim, min(lim, vec[0])),
            max(-lim, min(lim, vec[1])),
            max(-lim, min(lim, vec[2])),
        )
        self.vector = vec
        r = to_robot(vec, s)
        if m.mode == "position":
            self.cmd = (s.position_scale * r[0], s.position_scale * r[1], s.position_scale * r[2])
        else:
            g = s.rate_gain * dt
            c = self.cmd
            self.cmd = (c[0] + g * r[0], c[1] + g * r[1], c[2] + g * r[2])
        law = self.law
        if law.guidance == "none":
            self.point = None
            return Rendered(vec, ZERO, ZERO, clutch)
        c0, c1, a = self._cmd_at_ack(), self.cmd, law.anchor
        point = (a[0] + c1[0] - c0[0], a[1] + c1[1] - c0[1], a[2] + c1[2] - c0[2])
        law_force = to_device_force(force_at(law, point), s)
        force = to_device(law_force, m)
        stored = 0.0
        if m.mode == "position" and self.point is not None:
            # field energy in the device's units: robot work / (position_scale * scale) * fs
            k = m.force_scale / (s.position_scale * m.scale) if m.scale else 0.0
            stored = k * potential_change(law, self.point, point)
        self.point = point
        self.po, force = observe(
            self.po,
            force=force,
            velocity=velocity,
            dt=dt,
            stored=stored,
            params=self.params,
            control=self.passivity,
        )
        return Rendered(vec, force, law_force, clutch)
