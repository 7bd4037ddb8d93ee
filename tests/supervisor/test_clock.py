"""The vehicle clock: lockstep waits, lagging vehicles, the wall-time fallback. Outcomes only."""

from __future__ import annotations

import asyncio

from ftf_offboard.supervisor.clock import VehicleClock, WallClock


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


def test_a_first_sample_that_waited_in_a_queue_puts_the_others_late_until_shifted() -> None:
    """Three vehicles on one simulator clock; vehicle 1's first sample (10.00) is read only
    after vehicle 0 has reached 10.12, so its offset maps it 0.12 s ahead, and the others look
    0.12 s late on every tick. Shifted by that lag, they agree from then on."""
    clock = VehicleClock(3)
    clock.observe(0, 10.00)
    clock.observe(0, 10.12)
    clock.observe(1, 10.00)  # waited 0.12 s in its socket's queue
    clock.observe(2, 10.12)
    for t in (10.14, 10.16):
        for vehicle in (0, 1, 2):
            clock.observe(vehicle, t)
        lags = clock.lags()
        assert abs(lags[0] - 0.12) < 1e-9 and abs(lags[2] - 0.12) < 1e-9 and lags[1] == 0.0
    moved = clock.shift({0: 0.12, 2: 0.12})
    assert sorted(moved) == [0, 2]
    assert all(abs(time_s - clock.latest(1)) < 1e-9 for time_s in moved.values())
    for vehicle in (0, 1, 2):
        clock.observe(vehicle, 10.18)
    assert max(clock.lags()) < 1e-9
    assert abs(clock.now() - clock.latest(0)) < 1e-9


def test_lags_before_a_first_sample_are_infinite_and_the_wall_clock_has_none() -> None:
    clock = VehicleClock(2)
    clock.observe(0, 1.0)
    assert clock.lags() == [0.0, float("inf")]
    assert clock.shift({1: 0.1}) == {}
    wall = WallClock()
    wall.observe(0, 3.0)
    assert wall.lags() == [] and wall.shift({0: 0.1}) == {}
