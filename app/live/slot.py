"""The operator slot: the command latch, the watchdog, the button levels and the acknowledgements.

The WebSocket handler hands each command to :meth:`OperatorSlot.heard` (on the server's
thread, O(1): the latest command, its seq and its arrival are replaced as one tuple, so the
loop's thread never reads half of one), and every tick asks :meth:`OperatorSlot.turn` what to
do. The watchdog times a command by its arrival on the server's clock, never by the client's
``t``: no command younger than the window, or no operator, and the tick holds (docs/protocol.md,
"Watchdog"). The e-stop's latch lives apart (:mod:`app.live.estop`); the slot only knows when
it was last cleared, since a command from before the clear is never applied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from app.core.messages import Device, OperatorCommand
from app.live.protocol import Command
from app.live.sinks import EventSink

LINK_RECORD_S = 1.0  # a bridge's device rate and state age: recorded, and fresh, this long


@dataclass(frozen=True, slots=True)
class Turn:
    """What the slot gives one tick."""

    command: OperatorCommand  # the latest (its buttons are what it asked for, not in force)
    watchdog: bool  # silent: no command younger than the window, or no operator
    hold: bool  # the tick holds: silent, the e-stop raised, stale video, or a command from
    # before the stop's clear
    gripper: bool  # the button levels in force
    grasped: bool


class OperatorSlot:
    """One operator at a time; events (``watchdog``, ``button``, ``device_link``,
    ``connection``) go to ``emit`` with the trial time the caller gives."""

    def __init__(self, *, watchdog_s: float, emit: EventSink) -> None:
        self.watchdog_s = watchdog_s
        self._emit = emit
        self.connected = False
        # the latest command, its seq and when it came, replaced as one (the loop's thread reads)
        self._latest: tuple[OperatorCommand, int | None, float] = (
            OperatorCommand(device="keyboard"),
            None,
            -math.inf,
        )
        # a device bridge's own figures from its commands, and when they came (None: none sent)
        self._link: tuple[dict[str, float], float] | None = None
        self._link_recorded = -math.inf
        self.seq_ack: int | None = None  # the seq of the last command a tick took
        self.watchdog = True  # as the last tick found it
        self._released_at = -math.inf  # a command older than the last e-stop clear never applies
        self.buttons = (False, False)  # gripper, grasped: the levels in force

    @property
    def device(self) -> Device:
        """The input device of the latest command."""
        return self._latest[0].device

    def heard(self, msg: Command, now: float, *, t: float) -> None:
        """A command came at ``now`` (the server's clock; trial time ``t``): it is the latest.
        Without buttons the previous levels stay."""
        gripper, grasped = self._latest[0].gripper, self._latest[0].grasped
        if msg.buttons is not None:
            gripper, grasped = msg.buttons.gripper, msg.buttons.grasped
        cmd = OperatorCommand(
            vector=msg.vector, mode=msg.mode, device=msg.device, gripper=gripper, grasped=grasped
        )
        self._latest = (cmd, msg.seq, now)
        if msg.link is not None:
            link = {"device_hz": msg.link.device_hz, "state_age_ms": msg.link.state_age_ms}
            self._link = (link, now)
            if now - self._link_recorded >= LINK_RECORD_S:  # recorded once a second
                self._link_recorded = now
                self._emit("device_link", {**link, "t": t})

    def turn(self, now: float, *, estop: bool, t: float, video: bool = False) -> Turn:
        """The tick at ``now`` (trial time ``t``): the command, whether to hold, the levels.
        ``video``: the video is stale and the server holds for it (:mod:`app.live.video`).

        A held tick still acknowledges what it heard (``seq_ack``), so a client sees the link
        work while the e-stop holds; the button levels change only on a tick that applies."""
        cmd, seq, at = self._latest
        silent = (not self.connected) or (now - at > self.watchdog_s)
        if silent != self.watchdog:
            self.watchdog = silent
            self._emit("watchdog", {"on": silent, "t": t})
        hold = silent or estop or video or at <= self._released_at
        if not silent:
            self.seq_ack = seq
        if not hold:
            buttons = (cmd.gripper, cmd.grasped)
            if buttons != self.buttons:
                self.buttons = buttons
                self._emit("button", {"gripper": buttons[0], "grasped": buttons[1], "t": t})
        gripper, grasped = self.buttons
        return Turn(command=cmd, watchdog=silent, hold=hold, gripper=gripper, grasped=grasped)

    def released(self, now: float) -> None:
        """The e-stop was cleared at ``now``: the latched command stays unapplied."""
        self._released_at = now

    def reset(self) -> None:
        """Between trials: the latched command no longer moves the robot, the buttons are off."""
        cmd, seq, at = self._latest
        self._latest = (replace(cmd, vector=(0.0, 0.0, 0.0), gripper=False, grasped=False), seq, at)
        self.buttons = (False, False)

    def connect(self, *, takeover: bool) -> None:
        # a new connection numbers its commands afresh: the last one's seq would hide its first
        # acknowledgements (and its round trip) until its own seq caught up
        self.seq_ack = None
        cmd, _, _ = self._latest  # nor does its last command stand for the new operator (hold)
        self._latest = (cmd, None, -math.inf)
        self.connected = True
        self._emit("connection", {"role": "operator", "connected": True, "takeover": takeover})

    def disconnect(self) -> None:
        self.connected = False
        self._link = None
        cmd, seq, _ = self._latest
        self._latest = (cmd, seq, -math.inf)  # a dropped connection is a silent operator: hold
        self._emit("connection", {"role": "operator", "connected": False, "takeover": False})

    def link(self, now: float) -> dict[str, float] | None:
        """The bridge's latest report while it is fresh (one second), else ``None``."""
        link = self._link
        if link is None or now - link[1] > LINK_RECORD_S:
            return None
        return link[0]
