"""The leader's clock: an operator's hold brings the leader to rest on its path, a resume back to
speed, each without a velocity step and with bounded acceleration."""

from __future__ import annotations

import numpy as np
import pytest

from ftf_offboard.supervisor.leader_clock import LeaderClock
from ftf_offboard.trajectories import LineTrajectory, paper_leader

DT_S = 1e-3


def _fly(clock: LeaderClock, leader, until_s: float, events: dict[float, str]):
    times = np.arange(10.0, until_s, DT_S)
    out = []
    for t in times:
        for at_s, action in list(events.items()):
            if t >= at_s:
                getattr(clock, action)(float(t))
                del events[at_s]
        out.append(clock.sample(leader, float(t)))
    return times, [np.array([o[k] for o in out]) for k in range(3)]


def test_running_the_clock_is_the_leader_itself() -> None:
    clock = LeaderClock(start_s=10.0, ramp_s=2.0)
    leader = paper_leader()
    for t in (10.0, 12.5, 31.0):
        for got, expected in zip(clock.sample(leader, t), leader.sample(t - 10.0)):
            np.testing.assert_allclose(got, expected)
    assert clock.tau(9.0) == pytest.approx(-1.0)  # before the start: the leader waits at rest
    np.testing.assert_allclose(clock.sample(leader, 9.0)[1], 0.0)


def test_a_hold_stops_the_leader_on_its_path_smoothly_and_a_resume_moves_it_on() -> None:
    clock = LeaderClock(start_s=10.0, ramp_s=2.0)
    leader = LineTrajectory((0.0, 0.0, 2.0), (1.0, 0.0, 0.0), None)
    times, (position, velocity, acceleration) = _fly(clock, leader, 30.0, {15.0: "hold", 22.0: "resume"})
    assert not clock.holding
    held = (times > 17.0 + DT_S) & (times < 22.0)
    np.testing.assert_allclose(velocity[held], 0.0, atol=1e-12)
    assert np.ptp(position[held, 0]) < 1e-9
    assert position[held, 0][0] == pytest.approx(5.0 + 1.0, abs=2 * DT_S)  # 5 s at 1 m/s, then a 2 s ramp: half
    assert np.abs(np.diff(velocity[:, 0])).max() < 1e-2  # never a step
    assert np.abs(acceleration[:, 0]).max() <= 15.0 / 8.0 / 2.0 + 1e-9
    np.testing.assert_allclose(np.gradient(position[:, 0], DT_S)[5:-5], velocity[5:-5, 0], atol=1e-4)
    np.testing.assert_allclose(velocity[times > 24.0 + DT_S, 0], 1.0)
    assert clock.tau(30.0) == pytest.approx(20.0 - 7.0, abs=2 * DT_S)  # 5 s stopped, 2 x 1 s lost ramping
