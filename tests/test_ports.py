"""Free port blocks for tests and demos: free, clear of PX4's ports and of ``avoid``, and below the
kernel's ephemeral range (where a socket bound to port 0 could take one before it is used)."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from ftf_offboard.errors import UsageError
from ftf_offboard.ports import LOOPBACK, PX4_FIXED_PORTS, free_udp_port_block


def _ephemeral_low() -> int:
    path = Path("/proc/sys/net/ipv4/ip_local_port_range")
    return int(path.read_text().split()[0]) if path.exists() else 32768


def test_blocks_are_free_and_clear_of_px4_avoid_and_the_ephemeral_range() -> None:
    avoid = range(20000, 26000)
    for _ in range(200):
        base = free_udp_port_block(5, avoid=avoid)
        ports = range(base, base + 5)
        assert not set(ports) & set(PX4_FIXED_PORTS) and not set(ports) & set(avoid)
        assert ports.stop <= max(_ephemeral_low(), 32768), base
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, free_udp_port_block(1)))


def test_a_block_too_large_for_the_range_is_a_one_line_error() -> None:
    with pytest.raises(UsageError, match="does not fit"):
        free_udp_port_block(60000)
