"""The emergency stop's latch: raised by anyone with a token, cleared by the experimenter only.

One immutable :class:`EStop` replaced as a whole, so the control loop's thread reads a
consistent value without a lock at its next tick (the stop bypasses the command latch); a
small lock only orders raises and clears against each other. docs/protocol.md, "Emergency
stop", describes what the loop does while it is raised.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

REASON_MAX = 200  # characters of a raise's reason


@dataclass(frozen=True, slots=True)
class EStop:
    """The latch's state; ``since_t`` is the trial time it was raised at."""

    on: bool = False
    reason: str | None = None
    by: str | None = None  # the token's role: "operator" | "experimenter"
    since_t: float | None = None

    def to_dict(self) -> dict[str, object]:
        """``GET /api/estop`` and ``/api/health``'s ``estop``."""
        return {"estop": self.on, "reason": self.reason, "by": self.by, "since_t": self.since_t}


class EStopLatch:
    """Raise is idempotent (the first raise's reason stays); clear says who may, not this."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state = EStop()

    @property
    def state(self) -> EStop:
        return self._state

    def raise_(self, *, by: str, reason: str | None, t: float) -> tuple[EStop, bool]:
        """The state after raising, and whether this call raised it (False: it already was)."""
        with self._lock:
            if self._state.on:
                return self._state, False
            self._state = EStop(on=True, reason=reason, by=by, since_t=t)
            return self._state, True

    def clear(self) -> tuple[EStop, bool]:
        """The state it was in (its reason goes into the clear's event), and whether this call
        cleared it."""
        with self._lock:
            before = self._state
            self._state = EStop()
            return before, before.on
