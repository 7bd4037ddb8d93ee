"""Free UDP and TCP ports on loopback, for the demo, the tests and the benchmarks.

Never PX4's fixed ports 14540–14550, so a demo or a test run cannot cross a PX4 SITL or a
ground station on the same machine, and two runs cannot cross each other.
"""

from __future__ import annotations

import random
import socket
from collections.abc import Sequence

from ftf_offboard.errors import UsageError

LOOPBACK = "127.0.0.1"
PX4_FIXED_PORTS = range(14540, 14551)
"""PX4 SITL's offboard API ports 14540–14549 and the ground-station port 14550."""
GCS_PORT = 14550
"""PX4 SITL's ground-station link: every instance streams to it, QGroundControl and MAVProxy listen there."""
_SEARCH_RANGE = (20000, 60000)
"""Where blocks are drawn from: above the registered well-known services, below the kernel's
usual ephemeral range."""


def _block_is_free(ports: range, host: str) -> bool:
    sockets: list[socket.socket] = []
    try:
        for port in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sockets.append(s)
            s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        for s in sockets:
            s.close()


def free_udp_port_block(count: int = 1, avoid: Sequence[int] = (), host: str = LOOPBACK) -> int:
    """The first of ``count`` consecutive UDP ports on ``host`` that were all free just now.

    Blocks are drawn at random (so concurrent runs rarely collide) and checked by binding
    every port; none overlaps PX4's ports or ``avoid``. A one-line UsageError when none is
    found after 200 draws.
    """
    rng = random.Random()
    low, high = _SEARCH_RANGE
    for _ in range(200):
        base = rng.randrange(low, high - count)
        ports = range(base, base + count)
        if any(p in PX4_FIXED_PORTS or p in avoid for p in ports):
            continue
        if _block_is_free(ports, host):
            return base
    raise UsageError(f"no block of {count} free UDP ports found on {host}")


def free_tcp_port(host: str = LOOPBACK) -> int:
    """A TCP port on ``host`` that was free just now (the kernel's pick, never PX4's ports)."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind((host, 0))
            port = int(s.getsockname()[1])
        if port not in PX4_FIXED_PORTS:
            return port
