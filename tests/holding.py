"""A robot whose reset takes as long as the test wants: the hardware's return to its start pose
between trials holds the control loop for seconds, and the tests hold a reset open to look at
what the console and the experimenter page say meanwhile.

A module of its own (``tests/`` is on the path), not conftest (see ``waiting.py``).
"""

from __future__ import annotations

import threading
from typing import Any

import pytest


def hold_resets(monkeypatch: pytest.MonkeyPatch, world: Any) -> threading.Event:
    """Make ``world.reset`` wait until the returned event is set (at most 30 s, a guard)."""
    gate = threading.Event()
    real_reset = world.reset

    def homing(**kw: Any) -> Any:
        gate.wait(30.0)
        return real_reset(**kw)

    monkeypatch.setattr(world, "reset", homing)
    return gate
