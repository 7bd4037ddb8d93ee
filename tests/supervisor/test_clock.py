"""The vehicle clock: lockstep waits, lagging vehicles, the wall-time fallback. Outcomes only."""

from __future__ import annotations

import asyncio

from ftf_offboard.supervisor.clock import VehicleClock


def test_wait_returns_once_every_participant_reports_the_target_time() -> None:
    async def scenario() -> tuple[float, bool]:
        clock = VehicleClock(2, max_wait_wall_s=5.0)
        clock.observe(0, 10.00)
        clock.observe(1, 10.00)
        start = clock.now()

        async def telemetry() -> None:
            await asyncio.sleep(0.01)
            clock.observe(0, 10.02)
            await asyncio.sleep(0.01)
            clock.observe(1, 10.02)

        feeder = asyncio.create_task(telemetry())
        now = await clock.wait_until(start + 0.02, [0, 1])
        await feeder
        return now - start, clock.is_lagging(1)

    advanced, lagging = asyncio.run(scenario())
    assert abs(advanced - 0.02) < 1e-9
    assert not lagging


def test_a_silent_vehicle_becomes_lagging_and_ages_while_the_others_advance() -> None:
    async def scenario() -> tuple[bool, float, float]:
        clock = VehicleClock(2, max_wait_wall_s=0.05)
        clock.observe(0, 1.0)
        clock.observe(1, 1.0)
        start = clock.now()
        for k in range(1, 6):
            target = clock.now() + 0.02
            asyncio.get_running_loop().call_soon(clock.observe, 0, 1.0 + 0.02 * k)
            await clock.wait_until(target, [0, 1])
        return clock.is_lagging(1), clock.now() - clock.latest(1), clock.latest(0) - start

    lagging, age, advanced = asyncio.run(scenario())
    assert lagging
    assert abs(age - 0.1) < 1e-9
    assert abs(advanced - 0.1) < 1e-9


def test_with_every_link_silent_time_falls_back_to_the_wall() -> None:
    async def scenario() -> float:
        clock = VehicleClock(1, max_wait_wall_s=0.01, silence_wall_s=0.02)
        clock.observe(0, 3.0)
        start = clock.now()
        return await clock.wait_until(start + 0.05, [0]) - start

    assert asyncio.run(scenario()) >= 0.05 - 1e-9
