"""The control tick: (10) → limits → (23) → frames, checked against physics, not against itself."""

from __future__ import annotations

import numpy as np

from ftf_offboard import frames
from ftf_offboard.laws import ActuatorLimits, ConsensusGains, Graph
from ftf_offboard.supervisor.controller import Formation, Limits, compute_setpoints, tracking_formation

G = 9.81
OFFSETS = np.array([[0.0, 1.0, 0.0], [-np.sqrt(3) / 2, -0.5, 0.0], [np.sqrt(3) / 2, -0.5, 0.0]])
LEADER_AT_REST = (np.array([0.0, 0.0, 5.0]), np.zeros(3), np.zeros(3))


def _limits(n: int, hover: float = 0.5) -> Limits:
    return Limits(ActuatorLimits(), np.full(n, hover), np.full(n, 0.12), np.ones(n))


def _formation() -> Formation:
    return Formation(Graph.path(3), OFFSETS, np.zeros(3), ConsensusGains())


def test_in_formation_at_rest_the_tick_commands_level_hover() -> None:
    positions = LEADER_AT_REST[0] + OFFSETS
    setpoints = compute_setpoints(positions, np.zeros((3, 3)), _formation(), LEADER_AT_REST, np.zeros(3), _limits(3, 0.42))
    np.testing.assert_allclose(setpoints.errors, 0.0, atol=1e-12)
    np.testing.assert_allclose(setpoints.thrust, 0.42)
    np.testing.assert_allclose(setpoints.euler_enu[:, :2], 0.0, atol=1e-12)


def test_a_vehicle_west_of_its_slot_tilts_its_thrust_east_in_ned_terms() -> None:
    """The SET_ATTITUDE_TARGET quaternion (FRD → NED) rotates body-up thrust towards +East."""
    positions = LEADER_AT_REST[0] + OFFSETS
    positions[0, 0] -= 2.0
    yaw = np.full(3, 0.7)
    setpoints = compute_setpoints(positions, np.zeros((3, 3)), _formation(), LEADER_AT_REST, yaw, _limits(3))
    q = setpoints.quaternion_ned[0]
    w, x, y, z = q
    # third column of R(q) with the FRD z axis negated = thrust direction (body up) in NED
    body_up_ned = -np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    thrust_enu = frames.ned_to_enu(body_up_ned)
    assert thrust_enu[0] > 0.1, thrust_enu
    np.testing.assert_allclose(frames.euler_enu_from_quaternion_ned(q)[2], 0.7, atol=1e-9)
    assert setpoints.mu[0, 0] > 0.0


def test_limits_bound_tilt_and_thrust_whatever_the_error() -> None:
    positions = LEADER_AT_REST[0] + OFFSETS
    positions[:, 0] += np.array([-500.0, 300.0, 0.0])
    positions[2, 2] -= 400.0
    setpoints = compute_setpoints(positions, np.zeros((3, 3)), _formation(), LEADER_AT_REST, np.zeros(3), _limits(3))
    tilt = np.arccos(np.cos(setpoints.euler_enu[:, 0]) * np.cos(setpoints.euler_enu[:, 1]))
    assert np.all(tilt <= ActuatorLimits().max_tilt_rad + 1e-9)
    assert np.all((setpoints.thrust >= 0.12) & (setpoints.thrust <= 1.0))


def test_tracking_formation_is_one_independent_tracking_law_per_vehicle() -> None:
    starts = np.array([[-5.0, 2.0, 1.0], [2.0, -4.0, 0.0], [1.0, 3.0, 0.0]])
    centre = starts.mean(axis=0)
    formation = tracking_formation(3, starts - centre, ConsensusGains())
    leader = (centre + np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3))
    positions = starts.copy()
    positions[1] += (0.3, 0.0, 0.0)
    setpoints = compute_setpoints(positions, np.zeros((3, 3)), formation, leader, np.zeros(3), _limits(3))
    np.testing.assert_allclose(setpoints.errors, positions - starts - (0.0, 0.0, 1.0), atol=1e-12)
    alone = compute_setpoints(positions[1:2], np.zeros((1, 3)), tracking_formation(1, np.zeros((1, 3)), ConsensusGains()),
                              (leader[0] + formation.offsets[1], leader[1], leader[2]), np.zeros(1), _limits(1))
    np.testing.assert_allclose(setpoints.mu[1], alone.mu[0], atol=1e-9)
