"""One tick's SET_ATTITUDE_TARGETs (``Links.send_attitude_targets``, the prepared packer) over
real UDP: the same bytes pymavlink packs, one sequence per endpoint, each frame in its vehicle's
``.tlog``, and nothing for a vehicle not heard yet."""

from __future__ import annotations

import asyncio
import socket
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.config import VehicleConfig
from ftf_offboard.laws import ActuatorLimits
from ftf_offboard.mavlink.connection import parse_connection_url
from ftf_offboard.ports import free_udp_port_block
from ftf_offboard.supervisor.autopilot import Px4Autopilot
from ftf_offboard.supervisor.clock import WallClock
from ftf_offboard.supervisor.links import SUPERVISOR_COMPONENT_ID, SUPERVISOR_SYSTEM_ID, Links
from ftf_offboard.supervisor.logs import RunLogs
from ftf_offboard.supervisor.state import FleetState

TYPE_MASK_IGNORE_RATES = 0b0000_0111


async def _send_and_capture(tmp: Path) -> tuple[list[bytes], dict[str, bytes]]:
    port = free_udp_port_block(1)
    spec = parse_connection_url(f"udpin://127.0.0.1:{port}")
    vehicles = [VehicleConfig(name=f"v{s}", url=str(spec), connection=spec, system_id=s, component_id=1,
                              autopilot="px4", hover_thrust=0.5, min_thrust=0.12, max_thrust=1.0,
                              actuator_limits=ActuatorLimits(), origin_enu_m=None) for s in (1, 2, 3)]
    state = FleetState([Px4Autopilot() for _ in vehicles], WallClock(), None, [None] * len(vehicles))
    logs = RunLogs(tmp / "run", [v.name for v in vehicles])
    links = await Links.open(vehicles, state, logs.tlogs)
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    autopilot.bind(("127.0.0.1", 0))
    autopilot.settimeout(3.0)
    try:
        for system in (1, 2):  # vehicle 3 is never heard: it has no address to send to
            codec = mavlink.MAVLink(None, srcSystem=system, srcComponent=1)
            autopilot.sendto(codec.heartbeat_encode(2, 12, 0, 0, 4).pack(codec), ("127.0.0.1", port))
        for _ in range(200):
            if links.endpoints[0].counters.datagrams_received == 2:
                break
            await asyncio.sleep(0.01)
        for time_s in (1.5, 1.52):
            links.send_attitude_targets([0, 1, 2], time_s, [TYPE_MASK_IGNORE_RATES] * 3,
                                        [[1.0, 0.0, 0.0, 0.0], [0.5, 0.5, -0.5, 0.5], [0.0, 0.0, 0.0, 1.0]],
                                        [0.5, 0.125, 0.9])
        received = [autopilot.recv(1024) for _ in range(4)]
    finally:
        autopilot.close()
        links.close()
        logs.close()
    return received, {name: (tmp / "run" / f"{name}.tlog").read_bytes() for name in ("v1", "v2", "v3")}


def test_attitude_targets_are_pymavlinks_bytes_in_order_and_logged(tmp_path: Path) -> None:
    received, tlogs = asyncio.run(_send_and_capture(tmp_path))
    codec = mavlink.MAVLink(None, srcSystem=SUPERVISOR_SYSTEM_ID, srcComponent=SUPERVISOR_COMPONENT_ID)
    expected = []
    for time_ms in (1500, 1520):
        for system, quaternion, thrust in ((1, [1.0, 0.0, 0.0, 0.0], 0.5), (2, [0.5, 0.5, -0.5, 0.5], 0.125)):
            message = codec.set_attitude_target_encode(time_ms, system, 1, TYPE_MASK_IGNORE_RATES, quaternion,
                                                       0.0, 0.0, 0.0, thrust)
            codec.seq = len(expected)  # the endpoint's sequence advances with every frame it sends
            expected.append(bytes(message.pack(codec)))
    assert received == expected
    sent = {name: [(stamp, frame) for stamp, frame in _tlog_records(data) if frame[5] == SUPERVISOR_SYSTEM_ID]
            for name, data in tlogs.items()}
    assert [frame for _, frame in sent["v1"]] == expected[0::2]
    assert [frame for _, frame in sent["v2"]] == expected[1::2]
    assert sent["v1"][0][0] == sent["v2"][0][0] and sent["v1"][1][0] == sent["v2"][1][0], "one stamp per tick"
    assert sent["v3"] == []


def _tlog_records(data: bytes) -> list[tuple[bytes, bytes]]:
    """(8-byte timestamp, frame) of each ``.tlog`` record (unsigned MAVLink 2 frames)."""
    records, start = [], 0
    while start < len(data):
        length = data[start + 9]
        records.append((data[start:start + 8], data[start + 8:start + 8 + 12 + length]))
        start += 8 + 12 + length
    return records
