"""Leader trajectories: analytic derivatives against finite differences, ends, the paper's (38)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftf_offboard.trajectories import (
    CircleTrajectory,
    HoldTrajectory,
    LemniscateTrajectory,
    LineTrajectory,
    WaypointTrajectory,
    paper_leader,
    ramped,
)

_STEP_S = 1e-5

TRAJECTORIES = {
    "hold": HoldTrajectory((1.0, 2.0, 3.0)),
    "line": LineTrajectory((0.0, 0.0, 2.0), (1.0, -0.5, 0.2), duration_s=20.0),
    "circle": CircleTrajectory((1.0, -2.0, 4.0), 3.0, 0.4, phase_rad=0.3, duration_s=30.0),
    "lemniscate": LemniscateTrajectory((0.0, 0.0, 5.0), 4.0, -0.3, phase_rad=1.0, duration_s=40.0),
    "waypoints": WaypointTrajectory(((0, 0, 2), (4, 0, 2), (4, 3, 5), (0, 0, 2)), speed_mps=1.5),
    "paper": paper_leader(),
}


def _interior_times(duration_s: float | None) -> np.ndarray:
    """Times strictly inside the trajectory, avoiding its ends and waypoint joints by a margin."""
    end = 25.0 if duration_s is None else duration_s
    return np.linspace(0.013 * end, 0.987 * end, 37)


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_velocity_and_acceleration_match_central_differences(name: str) -> None:
    trajectory = TRAJECTORIES[name]
    for t in _interior_times(trajectory.duration_s):
        position, velocity, acceleration = trajectory.sample(float(t))
        before = trajectory.sample(float(t) - _STEP_S)
        after = trajectory.sample(float(t) + _STEP_S)
        np.testing.assert_allclose((after[0] - before[0]) / (2 * _STEP_S), velocity, atol=1e-6)
        np.testing.assert_allclose((after[1] - before[1]) / (2 * _STEP_S), acceleration, atol=1e-5)
        assert position.shape == velocity.shape == acceleration.shape == (3,)


BOUNDED = [name for name, trajectory in TRAJECTORIES.items() if trajectory.duration_s is not None]


@pytest.mark.parametrize("name", BOUNDED)
def test_after_the_end_the_final_point_is_held_at_rest(name: str) -> None:
    trajectory = TRAJECTORIES[name]
    end = trajectory.sample(trajectory.duration_s - 1e-9)[0]
    for t in (trajectory.duration_s, trajectory.duration_s + 5.0, 1e6):
        position, velocity, acceleration = trajectory.sample(t)
        np.testing.assert_allclose(position, end, atol=1e-6)
        assert not velocity.any() and not acceleration.any()


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_before_the_start_the_first_point_is_held_at_rest(name: str) -> None:
    trajectory = TRAJECTORIES[name]
    position, velocity, acceleration = trajectory.sample(-3.0)
    np.testing.assert_allclose(position, trajectory.sample(0.0)[0])
    assert not velocity.any() and not acceleration.any()


def test_paper_leader_is_equation_38() -> None:
    leader = paper_leader()
    for t in np.linspace(0.0, 60.0, 13):
        position, velocity, acceleration = leader.sample(float(t))
        w = 0.2
        np.testing.assert_allclose(position, [5 * math.sin(w * t), 5 * math.cos(w * t), 5], atol=1e-12)
        np.testing.assert_allclose(velocity, [5 * w * math.cos(w * t), -5 * w * math.sin(w * t), 0], atol=1e-12)
        np.testing.assert_allclose(
            acceleration, [-5 * w * w * math.sin(w * t), -5 * w * w * math.cos(w * t), 0], atol=1e-12
        )
    assert leader.duration_s is None


def test_waypoints_stop_at_every_point_and_peak_at_the_given_speed() -> None:
    points = ((0, 0, 1), (3, 0, 1), (3, 4, 1))
    trajectory = WaypointTrajectory(points, speed_mps=2.0)
    assert trajectory.duration_s == pytest.approx(15 / 8 * (3 + 4) / 2.0)
    joint = 15 / 8 * 3 / 2.0
    position, velocity, _ = trajectory.sample(joint)
    np.testing.assert_allclose(position, points[1], atol=1e-12)
    np.testing.assert_allclose(velocity, 0.0, atol=1e-12)
    speeds = [np.linalg.norm(trajectory.sample(t)[1]) for t in np.linspace(0, trajectory.duration_s, 2001)]
    assert max(speeds) == pytest.approx(2.0, rel=1e-4)


def test_waypoints_drop_repeated_points() -> None:
    trajectory = WaypointTrajectory(((0, 0, 1), (0, 0, 1), (2, 0, 1)), speed_mps=1.0)
    assert len(trajectory.points) == 2


def test_line_moves_at_its_velocity() -> None:
    trajectory = LineTrajectory((1, 2, 3), (0.5, 0, -0.1), duration_s=10.0)
    position, velocity, acceleration = trajectory.sample(4.0)
    np.testing.assert_allclose(position, [3.0, 2.0, 2.6])
    np.testing.assert_allclose(velocity, [0.5, 0, -0.1])
    assert not acceleration.any()


def test_gerono_lemniscate_crosses_its_center() -> None:
    trajectory = LemniscateTrajectory((1, 1, 3), 2.0, math.pi / 10)
    np.testing.assert_allclose(trajectory.sample(0.0)[0], [1, 1, 3], atol=1e-12)
    np.testing.assert_allclose(trajectory.sample(10.0)[0], [1, 1, 3], atol=1e-12)
    np.testing.assert_allclose(trajectory.sample(5.0)[0], [3, 1, 3], atol=1e-12)


@pytest.mark.parametrize(
    "build",
    [
        lambda: HoldTrajectory((0, 0)),
        lambda: HoldTrajectory((0, 0, math.nan)),
        lambda: LineTrajectory((0, 0, 0), (1, 0, 0), duration_s=0.0),
        lambda: CircleTrajectory((0, 0, 0), -1.0, 0.1),
        lambda: CircleTrajectory((0, 0, 0), 1.0, math.inf),
        lambda: LemniscateTrajectory((0, 0, 0), 0.0, 0.1),
        lambda: WaypointTrajectory(((0, 0, 0),), 1.0),
        lambda: WaypointTrajectory(((0, 0, 0), (0, 0, 0)), 1.0),
        lambda: WaypointTrajectory(((0, 0, 0), (1, 0, 0)), 0.0),
    ],
)
def test_bad_parameters_raise_value_error(build) -> None:
    with pytest.raises(ValueError):
        build()


def test_circle_speed_and_centripetal_acceleration_are_constant() -> None:
    circle = CircleTrajectory((0, 0, 2), 4.0, 0.5)
    for t in np.linspace(0.0, 30.0, 17):
        position, velocity, acceleration = circle.sample(float(t))
        assert np.linalg.norm(position - [0, 0, 2]) == pytest.approx(4.0)
        assert np.linalg.norm(velocity) == pytest.approx(2.0)
        assert np.linalg.norm(acceleration) == pytest.approx(1.0)
        assert float(np.dot(position - [0, 0, 2], velocity)) == pytest.approx(0.0, abs=1e-12)


def test_samples_are_fresh_arrays() -> None:
    hold = HoldTrajectory((1, 2, 3))
    first = hold.sample(0.0)[0]
    first[0] = 99.0
    assert hold.sample(0.0)[0][0] == 1.0


def test_moving_trajectories_already_move_at_time_zero() -> None:
    np.testing.assert_allclose(TRAJECTORIES["line"].sample(0.0)[1], [1.0, -0.5, 0.2])
    assert np.linalg.norm(TRAJECTORIES["circle"].sample(0.0)[1]) == pytest.approx(1.2)


# -- starts and stops at rest ---------------------------------------------------------------------


def _series(trajectory, t0: float, t1: float, dt: float = 1e-3):
    times = np.arange(t0, t1, dt)
    samples = [trajectory.sample(float(t)) for t in times]
    return times, *(np.array([s[k] for s in samples]) for k in range(3))


def test_a_line_leader_with_a_duration_no_longer_steps_its_velocity() -> None:
    line = LineTrajectory((0.0, 0.0, 5.0), (0.71, 0.0, 0.0), 10.0)
    leader = ramped(line, 2.0, None)
    assert leader.duration_s == pytest.approx(12.0)
    times, position, velocity, acceleration = _series(leader, -0.5, 13.0)
    dt = times[1] - times[0]
    assert np.abs(np.diff(velocity, axis=0)).max() < 0.71 * 1e-2  # no jump: the raw line steps 0.71 m/s
    assert np.abs(np.diff(line.sample(10.0 - 1e-9)[1] - line.sample(10.0)[1])).max() > 0.7
    assert np.abs(acceleration).max() <= 15.0 / 8.0 * 0.71 / 2.0 + 1e-9
    jerk = np.diff(acceleration, axis=0) / dt
    assert np.abs(jerk).max() <= 10.0 / np.sqrt(3.0) * 0.71 / 4.0 * 1.01
    np.testing.assert_allclose(velocity[0], 0.0)
    np.testing.assert_allclose(velocity[-1], 0.0)
    np.testing.assert_allclose(position[-1], (7.1, 0.0, 5.0))  # the same line, end to end
    np.testing.assert_allclose(np.gradient(position[:, 0], dt)[5:-5], velocity[5:-5, 0], atol=1e-4)
    np.testing.assert_allclose(np.gradient(velocity[:, 0], dt)[5:-5], acceleration[5:-5, 0], atol=1e-3)


def test_a_circle_starts_at_rest_and_a_mission_end_brings_it_to_rest_on_its_path() -> None:
    leader = ramped(paper_leader(), 2.0, 40.0)
    _, position, velocity, acceleration = _series(leader, 0.0, 41.0, 1e-2)
    np.testing.assert_allclose(velocity[0], 0.0)
    np.testing.assert_allclose(velocity[-1], 0.0)
    np.testing.assert_allclose(acceleration[-1], 0.0, atol=1e-12)
    radius = np.linalg.norm(position[:, :2], axis=1)
    np.testing.assert_allclose(radius, 5.0)  # still the paper's circle, only the speed ramps
    speeds = np.linalg.norm(velocity, axis=1)
    assert speeds.max() == pytest.approx(1.0)
    assert np.abs(np.diff(speeds)).max() < 0.02


def test_without_a_ramp_a_mission_end_still_stops_an_endless_leader() -> None:
    assert ramped(paper_leader(), 0.0, None) == paper_leader()
    stopped = ramped(paper_leader(), 0.0, 40.0)
    np.testing.assert_allclose(stopped.sample(0.0)[1], paper_leader().sample(0.0)[1])
    np.testing.assert_allclose(stopped.sample(45.0)[0], paper_leader().sample(40.0)[0])
    np.testing.assert_allclose(stopped.sample(45.0)[1], 0.0)


def test_the_papers_leader_can_start_at_full_speed_and_still_stop_smoothly() -> None:
    leader = ramped(paper_leader(), 2.0, 40.0, ramp_start=False)
    for t in (0.0, 10.0, 38.0):  # the paper's (38) itself until the stop ramp begins
        for got, expected in zip(leader.sample(t), paper_leader().sample(t)):
            np.testing.assert_allclose(got, expected, atol=1e-12)
    _, _, velocity, acceleration = _series(leader, 0.0, 41.0, 1e-3)
    assert np.abs(np.diff(velocity, axis=0)).max() < 2e-3  # no step at the end
    np.testing.assert_allclose(velocity[-1], 0.0)
    assert np.linalg.norm(acceleration, axis=1).max() <= 0.2 + 15.0 / 8.0 / 2.0  # centripetal + braking
    np.testing.assert_allclose(leader.sample(45.0)[0], paper_leader().sample(39.0)[0], atol=1e-12)
    own_end = ramped(paper_leader(20.0), 2.0, None, ramp_start=False)
    assert own_end.duration_s == pytest.approx(21.0)
    np.testing.assert_allclose(own_end.sample(30.0)[0], paper_leader().sample(20.0)[0], atol=1e-12)
