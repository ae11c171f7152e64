"""Loopback ports for tests that pick a port now and have another party bind it later.

A port probed with ``bind(("127.0.0.1", 0))`` comes from the kernel's ephemeral range, and once
the probe closes the kernel may hand that very number to the next ``bind(0)``: a simulator's
vehicle socket, say, made between the probe and the ground station's own bind. CI saw that
(MAVProxy: "Address already in use"). Ports chosen below the ephemeral range are never handed out
for ``bind(0)``, so only an explicit bind of the same number can collide, and each is checked free.
"""

from __future__ import annotations

import random
import socket
from pathlib import Path

_LOW_PORT = 20000  # above the registered services people commonly run locally


def _ephemeral_low() -> int:
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768  # Linux's default; macOS and Windows start at 49152


def _free_port(kind: socket.SocketKind) -> int:
    high = _ephemeral_low() - 1
    rng = random.SystemRandom()  # independent of any seeded global RNG a test set
    for _ in range(200):
        port = rng.randint(_LOW_PORT, high) if high > _LOW_PORT else 0
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return int(s.getsockname()[1])
    raise RuntimeError(f"no free loopback port found in {_LOW_PORT}..{high}")


def free_udp_port() -> int:
    """A free UDP port on 127.0.0.1 that no ``bind(0)`` elsewhere will be given."""
    return _free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    """A free TCP port on 127.0.0.1 that no ``bind(0)`` elsewhere will be given."""
    return _free_port(socket.SOCK_STREAM)
