"""The real MAVSDK (its C++ core, through the Python 4.x asyncio API) flies the simulated vehicle.

MAVSDK was not written by this project: that it connects, sees PX4, arms, runs offboard attitude
control, climbs and lands is the proof that the vehicle passes for PX4 on the wire. Real time
(MAVSDK's own timers are wall-clock), short flight.
"""

from __future__ import annotations

import asyncio

import pytest

mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync  # noqa: E402

from ftf_offboard.sim import Swarm, SwarmOptions  # noqa: E402
from ftf_offboard.ports import free_udp_port_block  # noqa: E402

FAST_LANDING = {"MPC_LAND_SPEED": 2.0, "LNDMC_TRIG_TIME": 0.3, "COM_DISARM_LAND": 0.5}


async def _first(stream: object, condition: object, timeout_s: float) -> object:
    async def scan() -> object:
        async for value in stream:  # type: ignore[attr-defined]
            if condition(value):  # type: ignore[operator]
                return value
        raise AssertionError("telemetry stream ended")

    return await asyncio.wait_for(scan(), timeout_s)


async def _fly(port: int) -> None:
    options = SwarmOptions(target_base_port=port, bind_base_port=port + 1, params=FAST_LANDING)
    async with Swarm(options) as swarm:
        configuration = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(configuration) as mav:
            await mav.add_any_connection(f"udpin://127.0.0.1:{port}")
            drone = await mav.first_autopilot(timeout_s=10.0)
            assert drone is not None, "MAVSDK found no autopilot"
            action, offboard, telemetry = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)
            await _first(telemetry.subscribe_health_all_ok(), bool, 10.0)
            assert await telemetry.flight_mode() == FlightMode.HOLD
            assert not await telemetry.armed()
            attitude = await telemetry.attitude_euler()
            assert abs(attitude.roll_deg) < 1.0 and abs(attitude.yaw_deg) < 1.0
            await action.arm()
            await offboard.set_attitude(Attitude(roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0, thrust_value=0.6))
            await offboard.start()
            await _first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 3.0)
            assert await telemetry.armed()
            climbing = await _first(telemetry.subscribe_position_velocity_ned(),
                                    lambda pv: pv.position.down_m < -1.5, 5.0)
            assert climbing.velocity.down_m_s < -0.5
            truth = swarm.true_positions_enu()[0]
            assert truth[2] > 1.5
            await offboard.set_attitude(Attitude(roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0, thrust_value=0.5))
            await action.land()
            await _first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.LAND, 3.0)
            await _first(telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 15.0)
            await _first(telemetry.subscribe_armed(), lambda armed: not armed, 5.0)
            position = await telemetry.position()
            assert abs(position.latitude_deg - 47.397742) < 1e-4
            await offboard.stop()


@pytest.mark.timeout(60)
def test_mavsdk_connects_arms_flies_offboard_attitude_and_lands() -> None:
    asyncio.run(_fly(free_udp_port_block(2)))
