"""A TCP port to hand to a process that will listen on it (the learner's endpoint, which steady-local,
the api and the tests choose before they start it).

Asking the kernel for port 0 and closing the probe leaves a window before the child binds: on a busy
machine an outgoing connection (every Zenoh link, HTTP client or database connection) can take that
port as its source port in the meantime, since the kernel hands out both from its ephemeral range
(``/proc/sys/net/ipv4/ip_local_port_range``). :func:`free_port` picks below that range instead, where
only listeners are, and checks that the port is free now.
"""

from __future__ import annotations

import random
import socket
from pathlib import Path

__all__ = ["free_port"]

EPHEMERAL_RANGE = Path("/proc/sys/net/ipv4/ip_local_port_range")
EPHEMERAL_LOW_DEFAULT = 32768
"""Linux's default start of the ephemeral range, when the file cannot be read."""
LOWEST = 10_000
"""The lowest port picked (below it are many well-known services)."""
TRIES = 100


def _ephemeral_low() -> int:
    try:
        low = int(EPHEMERAL_RANGE.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return EPHEMERAL_LOW_DEFAULT
    return low


def _bindable(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((host, port))
        except OSError:
            return False
    return True


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on `host` that was free a moment ago, below the ephemeral range when there is room
    (else, or when none of TRIES random ones is free, one the kernel picks)."""
    low = _ephemeral_low()
    if low - LOWEST >= 1000:
        chooser = random.SystemRandom()
        for _ in range(TRIES):
            port = chooser.randrange(LOWEST, low)
            if _bindable(host, port):
                return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])
