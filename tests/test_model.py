"""The model (2), (3), its stepper and the metrics: hand-derived values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftf_offboard.metrics import convergence_time, formation_error_norms
from ftf_offboard.model import (
    QuadrotorParams,
    QuadState,
    angular_acceleration,
    paper_disturbance,
    position_acceleration,
    semi_implicit_euler_step,
)

PARAMS = QuadrotorParams()


def test_table1_defaults() -> None:
    assert PARAMS.mass == 0.468 and PARAMS.arm_length == 0.35 and PARAMS.g == 9.81
    assert PARAMS.yaw_coefficient == 2.2
    assert np.allclose(PARAMS.inertia, [0.0020, 0.0022, 0.0030])
    with pytest.raises(ValueError, match="mass"):
        QuadrotorParams(mass=0.0)


def test_paper_disturbance_values() -> None:
    assert np.allclose(paper_disturbance(0.0),
                       [0.003 * math.sin(5), 0.002 * math.cos(3), 0.005 * math.sin(2)])
    assert np.allclose(paper_disturbance(2.0),
                       [0.003 * math.sin(6.6), 0.002 * math.cos(6), 0.005 * math.sin(3)])


def test_hover_thrust_balances_gravity() -> None:
    accel = position_acceleration(np.array([0.468 * 9.81]), np.zeros((1, 3)), 0.468)
    assert np.allclose(accel, 0.0)


def test_pitch_forward_accelerates_along_heading() -> None:
    euler = np.array([[0.0, math.pi / 6, math.pi / 2]])
    accel = position_acceleration(np.array([2.0]), euler, 1.0)
    assert np.allclose(accel, [[0.0, 1.0, math.sqrt(3) - 9.81]], atol=1e-12)


def test_angular_acceleration_hand_values() -> None:
    tau = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.001]])
    accel = angular_acceleration(tau, np.array([0.0, 0.0022, 0.0]), PARAMS)
    assert np.allclose(accel, [[175.0, 1.0, 0.0], [0.0, 1.0, 2.2 * 0.001 / 0.0030]])


def test_semi_implicit_euler_from_rest_under_constant_acceleration() -> None:
    state = QuadState.at_rest(np.zeros((1, 3)))
    thrust = np.array([2 * 0.468 * 9.81])
    dt, steps = 0.01, 10
    for _ in range(steps):
        state = semi_implicit_euler_step(state, thrust, np.zeros((1, 3)), np.zeros(3), PARAMS, dt)
    assert np.isclose(state.velocities[0, 2], 9.81 * steps * dt)
    assert np.isclose(state.positions[0, 2], 9.81 * dt ** 2 * steps * (steps + 1) / 2)
    assert np.allclose(state.euler, 0.0)


def test_state_validation_and_rest() -> None:
    state = QuadState.at_rest([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]], yaw=0.5)
    assert state.n == 2 and np.allclose(state.euler[:, 2], 0.5)
    with pytest.raises(ValueError, match="velocities"):
        QuadState(np.zeros((2, 3)), np.zeros((3, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="dt"):
        semi_implicit_euler_step(state, np.zeros(2), np.zeros((2, 3)), np.zeros(3), PARAMS, 0.0)


def test_formation_error_norms_hand_values() -> None:
    offsets = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    norms = formation_error_norms(np.array([[1.0, 3.0, 0.0], [-1.0, 0.0, 4.0]]), offsets,
                                  [0.0, 0.0, 0.0])
    assert np.allclose(norms, [3.0, 4.0])
    series = formation_error_norms(np.zeros((5, 2, 3)), offsets, np.zeros((5, 3)))
    assert series.shape == (5, 2) and np.allclose(series, 1.0)


def test_convergence_time_cases() -> None:
    times = [0.0, 1.0, 2.0, 3.0]
    assert convergence_time(times, [5.0, 0.1, 2.0, 0.1], 1.0) == 3.0
    assert convergence_time(times, [0.1, 0.1, 0.1, 0.1], 1.0) == 0.0
    assert convergence_time(times, [0.1, 0.1, 0.1, 1.0], 1.0) is None
    assert convergence_time([], [], 1.0) is None
    with pytest.raises(ValueError, match="1-D"):
        convergence_time(times, [1.0], 1.0)


def test_per_vehicle_parameters() -> None:
    params = QuadrotorParams(mass=np.array([0.5, 1.0]), inertia=np.array([[0.002] * 3, [0.004] * 3]),
                             arm_length=np.array([0.25, 0.5]), yaw_coefficient=2.0)
    hover = position_acceleration(np.array([0.5 * 9.81, 1.0 * 9.81]), np.zeros((2, 3)),
                                  params.mass)
    assert np.allclose(hover, 0.0)
    accel = angular_acceleration(np.ones((2, 3)), np.zeros(3), params)
    assert np.allclose(accel, [[125.0, 125.0, 1000.0], [125.0, 125.0, 500.0]])
