"""The yaw reference: the leader's heading, held while it stops, turned at a bounded rate."""

from __future__ import annotations

import math

import numpy as np

from ftf_offboard.frames import wrap_angle
from ftf_offboard.trajectories import WaypointTrajectory, paper_leader, ramped
from ftf_offboard.yaw import first_heading, rate_limited, track_heading

SQUARE = WaypointTrajectory(((0.0, 0.0, 5.0), (10.0, 0.0, 5.0), (10.0, 10.0, 5.0), (0.0, 10.0, 5.0)), 2.0)
"""East, then North, then West: a 90° corner at every waypoint, where the leader stops."""
DT_S = 0.02
MAX_RATE_RAD_S = math.radians(45.0)


def _yaw_along(leader: WaypointTrajectory, start_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """ψ_d at 50 Hz along ``leader`` as the supervisor computes it: the track heading, rate-limited."""
    times = np.arange(0.0, leader.duration_s + 5.0, DT_S)
    command = np.array([start_rad])
    held = start_rad
    out = []
    for t in times:
        held = track_heading(leader.sample(float(t))[1], held)
        command = rate_limited(command, np.array([held]), MAX_RATE_RAD_S * DT_S)
        out.append(command[0])
    return times, np.array(out)


def test_a_waypoints_leader_gives_the_takeoff_its_first_segment_heading() -> None:
    assert SQUARE.sample(0.0)[1].tolist() == [0.0, 0.0, 0.0]  # no heading at t = 0
    assert first_heading(SQUARE) == 0.0  # East
    assert abs(first_heading(ramped(paper_leader(), 2.0, None))) < 0.01  # (38) starts heading East
    assert first_heading(WaypointTrajectory(((0.0, 0.0, 5.0), (0.0, 0.0, 9.0)), 1.0)) is None


def test_along_a_waypoints_leader_yaw_holds_at_each_stop_and_turns_at_the_bounded_rate() -> None:
    times, yaw = _yaw_along(SQUARE, first_heading(SQUARE))
    steps = np.abs(wrap_angle(np.diff(yaw)))
    assert steps.max() <= MAX_RATE_RAD_S * DT_S + 1e-12  # never a 90° jump
    corners = [0.0, math.pi / 2, math.pi]
    for heading in corners:  # every segment's heading is reached and held
        assert np.any(np.abs(wrap_angle(yaw - heading)) < 1e-9), heading
    np.testing.assert_allclose(yaw[-1], math.pi)  # stopped at the end: the last heading is held
    reached_north = times[np.argmax(np.abs(wrap_angle(yaw - math.pi / 2)) < 1e-9)]
    first_corner_s = SQUARE._segment_starts_s[1]
    assert reached_north - first_corner_s >= (math.pi / 2) / MAX_RATE_RAD_S - 2 * DT_S


def test_the_rate_limit_turns_the_short_way_round() -> None:
    current = np.array([math.radians(170.0), 0.0, 1.0])
    target = np.array([math.radians(-170.0), math.radians(90.0), 1.0])
    turned = rate_limited(current, target, math.radians(5.0))
    np.testing.assert_allclose(np.degrees(turned), [175.0, 5.0, np.degrees(1.0)])
