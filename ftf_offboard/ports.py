"""Free UDP and TCP ports on loopback, for the demo, the tests and the benchmarks.

Never PX4's fixed ports 14540–14550, so a demo or a test run cannot cross a PX4 SITL or a
ground station on the same machine, and two runs cannot cross each other.
"""

from __future__ import annotations

import random
import socket
from collections.abc import Sequence
from pathlib import Path

from ftf_offboard.errors import UsageError

LOOPBACK = "127.0.0.1"
PX4_FIXED_PORTS = range(14540, 14551)
"""PX4 SITL's offboard API ports 14540–14549 and the ground-station port 14550."""
GCS_PORT = 14550
"""PX4 SITL's ground-station link: every instance streams to it, QGroundControl and MAVProxy listen there."""
_SEARCH_LOW = 20000
"""Blocks start above the registered well-known services."""
_SEARCH_HIGH = 32768
"""Blocks end below the kernel's ephemeral range (Linux's default starts here), where any socket
bound to port 0 may take a port between our check and its use: drawn up to 60000, 68 % of the
blocks lay in it, and a test once found its checked port taken by the time it listened."""
_EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
_MIN_SEARCH_PORTS = 4096
"""A kernel whose ephemeral range starts lower than this above :data:`_SEARCH_LOW` leaves too
few ports below it; blocks are then drawn up to :data:`_SEARCH_HIGH` anyway."""


def _search_range() -> tuple[int, int]:
    """Where blocks are drawn from: above the well-known services, below this kernel's ephemeral
    ports (read from /proc where there is one)."""
    try:
        ephemeral_low = int(_EPHEMERAL_RANGE_FILE.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return _SEARCH_LOW, _SEARCH_HIGH
    if ephemeral_low - _SEARCH_LOW < _MIN_SEARCH_PORTS:
        return _SEARCH_LOW, _SEARCH_HIGH
    return _SEARCH_LOW, ephemeral_low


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
    low, high = _search_range()
    if count >= high - low:
        raise UsageError(f"a block of {count} UDP ports does not fit between {low} and the kernel's "
                         f"ephemeral ports ({high})")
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
