"""The first thing a build worker process does: step behind the server on the CPUs.

Kept apart (it imports nothing of the app but app/core/priority.py) so that a new worker
lowers its priority before it imports SQLAlchemy, numpy or OpenCV: a spawned process starts at
its parent thread's nice value, the server's (-10), and those imports are a second of CPU.
"""

from __future__ import annotations

import os

from app.core.priority import lower_priority_of_thread

__all__ = ["WORKER_NICE", "lower_priority", "lower_priority_of_thread", "start_worker"]

WORKER_NICE = 19  # the lowest priority: builds wait for the control loop and the event loop


def start_worker(nice: int = WORKER_NICE) -> None:
    """A build worker's initializer: lower its priority, and end it with its server."""
    lower_priority(nice)
    import threading

    threading.Thread(target=_exit_with, args=(os.getppid(),), daemon=True).start()


def _exit_with(parent: int) -> None:
    """Poll for the parent's end (a server killed, or a test process gone without shutting
    its pool): a worker left behind would hold its database and folder open for good."""
    import time

    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(0)


def lower_priority(nice: int = WORKER_NICE) -> None:
    """This process at ``nice`` and the normal (not real-time) scheduler; lowering is always
    allowed, so this never fails for want of a privilege."""
    if hasattr(os, "sched_setscheduler") and os.sched_getscheduler(0) != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    if hasattr(os, "getpriority"):
        current = os.getpriority(os.PRIO_PROCESS, 0)
        if current < nice:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
