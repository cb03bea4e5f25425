"""Waiting for a condition in a test: a bound on the wait, never on the system's speed.

A module of its own (``tests/`` is on the path), not conftest: ``from conftest import`` finds
whichever conftest module was imported last in a whole run.
"""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_until(
    cond: Callable[[], bool], what: str, *, timeout_s: float = 20.0, poll_s: float = 0.02
) -> None:
    """Return once ``cond()`` holds; fail naming ``what`` after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(poll_s)
