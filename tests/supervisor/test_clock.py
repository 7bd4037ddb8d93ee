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


def test_once_the_others_have_reached_the_target_a_missing_sample_costs_only_the_straggler_grace() -> None:
    """Vehicle 1's sample of the period is lost: the wait ends ``straggler_grace_wall_s`` after
    vehicle 0's arrived (bounded here by 2 s of wall time against a 60 s ``max_wait_wall_s``),
    vehicle 1 is lagging until its next sample catches up, and vehicle 0 is not."""
    async def scenario() -> tuple[float, bool, bool, bool]:
        clock = VehicleClock(2, max_wait_wall_s=60.0, straggler_grace_wall_s=0.02)
        clock.observe(0, 5.0)
        clock.observe(1, 5.0)
        start = clock.now()
        asyncio.get_running_loop().call_later(0.01, clock.observe, 0, 5.02)
        now = await asyncio.wait_for(clock.wait_until(start + 0.02, [0, 1]), 2.0)
        lagging_after_loss = clock.is_lagging(1)
        clock.observe(1, 5.02)
        return now - start, lagging_after_loss, clock.is_lagging(1), clock.is_lagging(0)

    advanced, lagging_after_loss, lagging_after_catch_up, first_lagging = asyncio.run(scenario())
    assert abs(advanced - 0.02) < 1e-9
    assert lagging_after_loss and not lagging_after_catch_up and not first_lagging


def test_arrivals_spread_over_the_grace_keep_the_wait_going_until_every_participant_reports() -> None:
    """The grace counts from the latest arrival, not the first: three samples 100 ms apart with a
    150 ms grace all make the wait (the last comes 200 ms after the first), and nobody is lagging."""
    async def scenario() -> list[bool]:
        clock = VehicleClock(3, max_wait_wall_s=60.0, straggler_grace_wall_s=0.15)
        for vehicle in range(3):
            clock.observe(vehicle, 1.0)
        start = clock.now()
        loop = asyncio.get_running_loop()
        for vehicle in range(3):
            loop.call_later(0.005 + 0.1 * vehicle, clock.observe, vehicle, 1.02)
        await asyncio.wait_for(clock.wait_until(start + 0.02, [0, 1, 2]), 2.0)
        return [clock.is_lagging(vehicle) for vehicle in range(3)]

    assert asyncio.run(scenario()) == [False, False, False]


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
