"""Ports for the tests' servers, taken from below the kernel's ephemeral range.

A port found free by binding to port 0 comes from that range, which the kernel keeps handing
out: to the next outgoing connection of any test worker, or to a listener bound to port 0 (a
link, a browser's debugging port). A server started seconds later (an ``sgm serve`` process
importing the app, a viser server) could then find it taken. Below the range the kernel gives
nothing of its own; each process walks its own stretch of it, from an offset its pid sets, so
the test workers do not ask for the same ports.
"""

from __future__ import annotations

import itertools
import os
import socket
from pathlib import Path

SPAN = 12_000  # ports below the ephemeral range's start that the tests use


def _ephemeral_low() -> int:
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32_768  # Linux's default, and what the file says on most machines
    # (other systems: IANA's dynamic range starts higher still, at 49152)


_LOW = max(1_024, _ephemeral_low() - SPAN)
_HIGH = max(_LOW + 1, _ephemeral_low())
_NEXT = itertools.count((os.getpid() * 997) % (_HIGH - _LOW))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on and the kernel will not hand out."""
    for _ in range(_HIGH - _LOW):
        port = _LOW + next(_NEXT) % (_HIGH - _LOW)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue  # in use (another worker's server, another program)
        return port
    raise RuntimeError(f"no free port in {_LOW}-{_HIGH - 1}")
