"""Nothing from a system id is used, and no UDP address learned, before its first HEARTBEAT from a
plausible autopilot component: over real UDP, on both receive paths (bytes and message objects)."""

from __future__ import annotations

import asyncio
import socket
from pathlib import Path
from typing import Any

import pytest
from e2e_flights import write_config
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.config import load_config
from ftf_offboard.mavlink.px4 import Px4Mode, px4_base_mode
from ftf_offboard.ports import LOOPBACK, free_udp_port_block
from ftf_offboard.supervisor.autopilot import Px4Autopilot
from ftf_offboard.supervisor.clock import VehicleClock
from ftf_offboard.supervisor.links import Links
from ftf_offboard.supervisor.state import FleetState

OFFBOARD = px4_base_mode(Px4Mode.OFFBOARD, True)


@pytest.mark.parametrize("raw_receive", [True, False])
def test_a_ground_station_heartbeat_with_the_vehicles_ids_teaches_nothing(tmp_path: Path, raw_receive: bool) -> None:
    base = free_udp_port_block(3)
    config = load_config(write_config(tmp_path, base, duration_s=30.0))

    async def scenario() -> tuple[FleetState, Links, int, int]:
        state = FleetState([Px4Autopilot() for _ in range(3)], VehicleClock(3), None, [None] * 3)
        links = await Links.open(config.vehicles, state, raw_receive=raw_receive)
        forger, vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        forger.bind((LOOPBACK, 0))
        vehicle.bind((LOOPBACK, 0))
        codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

        async def send(sock: socket.socket, *messages: Any) -> None:
            for message in messages:
                sock.sendto(message.pack(codec), (LOOPBACK, base))
            for _ in range(20):
                await asyncio.sleep(0.01)

        try:
            position = mavlink.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -3.0, 0, 0, 0)
            # a ground station, a companion with autopilot INVALID, then telemetry: none of it counts
            await send(forger, mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 12, OFFBOARD, 0, 4, 3),
                       mavlink.MAVLink_heartbeat_message(2, mavlink.MAV_AUTOPILOT_INVALID, OFFBOARD, 0, 4, 3),
                       position)
            reachable_after_forgery = links.is_reachable(0)
            messages_after_forgery = int(state.messages[0])
            await send(vehicle, mavlink.MAVLink_heartbeat_message(2, 12, OFFBOARD, Px4Mode.OFFBOARD.custom_mode, 4, 3),
                       mavlink.MAVLink_local_position_ned_message(1020, 1.0, 2.0, -3.0, 0, 0, 0))
            assert not reachable_after_forgery and messages_after_forgery == 0
            return state, links, vehicle.getsockname()[1], forger.getsockname()[1]
        finally:
            forger.close()
            vehicle.close()
            links.close()

    state, links, vehicle_port, _ = asyncio.run(scenario())
    counters = links.counters()
    assert counters["before_heartbeat"]["uav1"] == 3
    assert counters["addresses"]["uav1"] == f"{LOOPBACK}:{vehicle_port}"  # the real vehicle's, not the forger's
    assert state.heartbeats[0] == 1 and state.position_time_s[0] == pytest.approx(1.02)
