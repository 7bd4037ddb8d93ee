"""The serial link over a real pseudo-terminal: frames in (with garbage between), commands out."""

from __future__ import annotations

import asyncio
import os

from pymavlink.dialects.v20 import common as mavlink2

from ftf_offboard.config import VehicleConfig
from ftf_offboard.laws import ActuatorLimits
from ftf_offboard.mavlink.connection import parse_connection_url
from ftf_offboard.mavlink.px4 import Px4Mode, px4_base_mode
from ftf_offboard.supervisor.autopilot import FlightMode, Px4Autopilot
from ftf_offboard.supervisor.clock import WallClock
from ftf_offboard.supervisor.links import Links
from ftf_offboard.supervisor.state import FleetState


def test_serial_vehicle_is_heard_and_commanded_through_a_pty() -> None:
    controller_side, vehicle_side = os.openpty()
    device = os.ttyname(vehicle_side)
    spec = parse_connection_url(f"serial://{device}:57600")
    vehicle = VehicleConfig(name="fc", url=str(spec), connection=spec, system_id=1, component_id=1, autopilot="px4",
                            hover_thrust=0.5, min_thrust=0.12, max_thrust=1.0, actuator_limits=ActuatorLimits(),
                            origin_enu_m=(0.0, 0.0, 0.0))
    autopilot = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    stream = (bytes(autopilot.heartbeat_encode(2, 12, px4_base_mode(Px4Mode.OFFBOARD, True),
                                               Px4Mode.OFFBOARD.custom_mode, 4).pack(autopilot))
              + b"\x00noise"
              + bytes(autopilot.local_position_ned_encode(40, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0).pack(autopilot))
              + bytes(autopilot.attitude_encode(40, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0).pack(autopilot)))

    async def scenario() -> tuple[FleetState, bytes]:
        state = FleetState([Px4Autopilot()], WallClock(), None, [vehicle.origin_enu_m])
        links = await Links.open([vehicle], state)
        try:
            os.write(controller_side, stream)
            for _ in range(100):
                if state.has_position()[0]:
                    break
                await asyncio.sleep(0.02)
            links.send_command(0, Px4Autopilot().land_command())
            await asyncio.sleep(0.1)
            return state, os.read(controller_side, 1024)
        finally:
            links.close()

    try:
        state, written = asyncio.run(scenario())
    finally:
        os.close(controller_side)
        os.close(vehicle_side)
    assert state.modes[0] is not None and state.modes[0].mode is FlightMode.EXTERNAL and state.modes[0].armed
    assert state.positions_enu()[0].tolist() == [2.0, 1.0, 3.0]   # NED (1, 2, −3) in ENU
    parser = mavlink2.MAVLink(None)
    commands = [m for m in parser.parse_buffer(written) or [] if m.get_type() == "COMMAND_LONG"]
    assert commands and commands[0].command == 21 and commands[0].target_system == 1
    assert commands[0].get_srcSystem() == 245
