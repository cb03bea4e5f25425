"""A bench's own ``sgm serve``: started, and waited for, the one way every bench does it."""

from __future__ import annotations

import ctypes
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

import httpx


def wait_served(url: str, proc: subprocess.Popen[Any], *, timeout_s: float = 60.0) -> None:
    """Return once ``url``'s ``/api/health`` answers; RuntimeError when the server exits first
    or ``timeout_s`` passes (a bench measures nothing without it)."""
    end = time.monotonic() + timeout_s
    while True:
        try:
            httpx.get(f"{url}/api/health", timeout=0.5)
            return
        except httpx.HTTPError:
            if proc.poll() is not None:
                raise RuntimeError(f"the bench's sgm serve exited ({proc.returncode})") from None
            if time.monotonic() > end:
                raise RuntimeError(
                    f"the bench's sgm serve did not answer in {timeout_s:g} s"
                ) from None
            time.sleep(0.05)


# loaded here, in the bench: the child between fork and exec only calls it
_LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None
_PR_SET_PDEATHSIG = 1


def dies_with_parent() -> None:
    """A ``preexec_fn`` for a bench's server: the kernel sends it SIGTERM when the bench dies,
    however it dies (a bench killed by a signal never reaches its ``finally``). Linux only;
    elsewhere nothing."""
    if _LIBC is not None:
        _LIBC.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))


def spawn_serve(
    port: int,
    *args: str,
    env: Mapping[str, str],
    log: IO[bytes] | None = None,
    cwd: Path | None = None,
) -> subprocess.Popen[bytes]:
    """``sgm serve --port PORT ARGS...`` for a bench, dying with it (:func:`dies_with_parent`);
    its output and errors to ``log``, or nowhere."""
    cmd = [sys.executable, "-m", "app.cli", "serve", "--port", str(port), *args]
    return subprocess.Popen(
        cmd,
        env=env,
        stdout=subprocess.DEVNULL if log is None else log,
        stderr=subprocess.DEVNULL if log is None else subprocess.STDOUT,
        cwd=cwd,
        preexec_fn=dies_with_parent,
    )
