"""A thread stepping behind the control loop on the CPUs.

Linux keeps a nice value per thread, so a thread that does long work beside the loop (a build
worker's starter, the video encoder) can give way to it without the rest of its process. Lowering
is always allowed, so this never fails for want of a privilege.
"""

from __future__ import annotations

import os
import threading


def lower_priority_of_thread(nice: int) -> None:
    """The calling thread alone at ``nice`` (a process it starts is born at it)."""
    if hasattr(os, "setpriority") and hasattr(os, "getpriority"):
        tid = threading.get_native_id()
        if os.getpriority(os.PRIO_PROCESS, tid) < nice:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
