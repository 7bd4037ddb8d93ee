"""Each compiled law (ftf_offboard.laws.compiled) gives the numbers of its numpy reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftf_offboard.laws import (
    SCHEMES,
    ActuatorLimits,
    AttitudeGains,
    ConsensusGains,
    Graph,
    ObserverGains,
    attitude_torque,
    compiled,
    consensus_acceleration,
    differentiator_step,
    limit_acceleration,
    observer_step,
    sig,
    thrust_attitude,
)
from ftf_offboard.model import QuadrotorParams, QuadState, semi_implicit_euler_step
from ftf_offboard.paper.compiled_loop import consensus_rows, graph_terms

N = 7
TOLERANCE = {"rtol": 1e-12, "atol": 1e-12}
"""Same operations in the same order: equal up to a rounding difference in a libm call."""


def random_rows(seed: int, scale: float = 1.0, shape: tuple[int, ...] = (N, 3)) -> np.ndarray:
    return np.random.default_rng(seed).normal(scale=scale, size=shape)


@pytest.mark.parametrize("exponent", [0.5, 0.75, 1.0, 1.25, 1.5, 6 / 7])
def test_sig_value_is_sig(exponent: float) -> None:
    values = np.concatenate([random_rows(1, 3.0).ravel(), [0.0, -0.0, 1e-300, -1e30, np.nan]])
    expected = sig(values, exponent)
    got = np.array([compiled.sig_value(float(x), exponent) for x in values])
    np.testing.assert_allclose(got, expected, equal_nan=True, **TOLERANCE)


def test_wrap_angle_value_is_wrap_angle() -> None:
    from ftf_offboard.frames import wrap_angle
    angles = np.concatenate([random_rows(2, 10.0).ravel(), [math.pi, -math.pi, 3 * math.pi]])
    got = np.array([compiled.wrap_angle_value(float(a)) for a in angles])
    np.testing.assert_allclose(got, wrap_angle(angles), **TOLERANCE)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_consensus_into_is_consensus_acceleration(scheme: str) -> None:
    graph = Graph(np.array([0, 1, 2, 3, 4, 5, 6, 0]), np.array([1, 2, 3, 4, 5, 6, 0, 3]),
                  np.array([1.0, 0.5, 2.0, 1.0, 1.5, 1.0, 0.7, 0.3]),
                  np.array([1.0, 0, 0, 2.0, 0, 0, 0]))
    gains = ConsensusGains(kp=np.linspace(1.0, 4.0, N), kd=4.5)
    positions, velocities, offsets = random_rows(3, 5.0), random_rows(4), random_rows(5)
    positions[2] = positions[1] - offsets[1] + offsets[2]  # one edge exactly on its offsets
    leader = (np.array([1.0, 2.0, 3.0]), np.array([0.5, -0.2, 0.0]), np.array([0.0, 0.1, -0.1]))
    expected = consensus_acceleration(positions, velocities, graph, offsets, *leader, gains,
                                      scheme)
    out = np.empty((N, 3))
    mean = np.broadcast_to(np.add.reduce(offsets, axis=0) / N, (N, 3))
    edges_i, edges_j, weights, pins, _, _ = graph_terms(graph, offsets, mean)
    compiled.consensus_into(out, positions, velocities, offsets, mean, *leader, edges_i, edges_j,
                            weights, pins,
                            *consensus_rows(N, gains, scheme), np.empty((N, 6)),
                            np.empty((N, 6)), np.empty((graph.edges_i.size, 6)))
    np.testing.assert_allclose(out, expected, **TOLERANCE)


def test_limit_into_is_limit_acceleration() -> None:
    limits = ActuatorLimits()
    mu = np.vstack([random_rows(6, 20.0), [[0.0, 0.0, 0.0], [1.0, 1.0, -30.0], [0, 0, 50.0]]])
    out = np.empty_like(mu)
    compiled.limit_into(out, mu, limits.min_vertical_accel_mps2, limits.max_accel_mps2,
                        math.tan(limits.max_tilt_rad), 9.81)
    np.testing.assert_allclose(out, limit_acceleration(mu, limits), **TOLERANCE)


def test_thrust_attitude_into_is_thrust_attitude() -> None:
    mu, yaw, mass = random_rows(7, 4.0), random_rows(8, 2.0, (N,)), np.linspace(0.4, 1.2, N)
    mu[0] = [0.0, 0.0, -9.81]
    thrust, attitude = np.empty(N), np.zeros((N, 3))
    compiled.thrust_attitude_into(thrust, attitude, mu, np.sin(yaw), np.cos(yaw), mass, 9.81)
    expected_thrust, roll, pitch = thrust_attitude(mu, yaw, mass)
    np.testing.assert_allclose(thrust, expected_thrust, **TOLERANCE)
    np.testing.assert_allclose(attitude[:, :2], np.column_stack([roll, pitch]), **TOLERANCE)


def test_differentiator_into_is_differentiator_step() -> None:
    state, value = random_rows(9), random_rows(10)
    expected_state, expected = differentiator_step(state, value, 5e-4, 0.01)
    derivative = np.empty((N, 3))
    compiled.differentiator_into(state, derivative, value, 5e-4, 0.01)
    np.testing.assert_allclose(state, expected_state, **TOLERANCE)
    np.testing.assert_allclose(derivative, expected, **TOLERANCE)


def test_attitude_torque_into_is_attitude_torque() -> None:
    gains, params = AttitudeGains(ap=2.0, beta1=0.6), QuadrotorParams()
    angles, desired = random_rows(11, 4.0), random_rows(12, 4.0)
    desired[0] = angles[0]
    rates, rates_desired, accel, estimate = (random_rows(s) for s in (13, 14, 15, 16))
    expected = attitude_torque(angles, rates, desired, rates_desired, accel, estimate, gains,
                               params.inertia, params.arm_length, params.yaw_coefficient)
    weights, near, far = (np.broadcast_to(row, (N, 6)) for row in gains.column_terms)
    out = np.empty((N, 3))
    compiled.attitude_torque_into(out, angles, rates, desired, rates_desired, accel, estimate,
                                  weights, near, far, np.broadcast_to(params.effectiveness(),
                                                                      (N, 3)))
    np.testing.assert_allclose(out, expected, **TOLERANCE)


def test_observer_into_is_observer_step() -> None:
    gains = ObserverGains(rho3=3.0, alpha=1.7)
    rate, estimate, disturbance, control = (random_rows(s) for s in (17, 18, 19, 20))
    estimate[0] = rate[0]
    expected_rate, expected_disturbance = observer_step(rate, estimate, disturbance, control,
                                                        gains, 5e-4)
    compiled.observer_into(estimate, disturbance, rate, control,
                           np.tile([gains.rho1, gains.rho2, gains.rho3, gains.alpha], (N, 1)),
                           5e-4)
    np.testing.assert_allclose(estimate, expected_rate, **TOLERANCE)
    np.testing.assert_allclose(disturbance, expected_disturbance, **TOLERANCE)


@pytest.mark.parametrize("per_vehicle", [False, True])
def test_model_step_into_is_semi_implicit_euler_step(per_vehicle: bool) -> None:
    params = QuadrotorParams(mass=np.linspace(0.4, 1.0, N))
    state = QuadState(random_rows(21), random_rows(22), random_rows(23, 0.5), random_rows(24))
    thrust, tau = np.linspace(3.0, 8.0, N), random_rows(25, 0.01)
    disturbance = random_rows(26, 0.003) if per_vehicle else np.array([0.003, -0.002, 0.001])
    expected = semi_implicit_euler_step(state, thrust, tau, disturbance, params, 5e-4)
    arrays = [np.array(getattr(state, name)) for name in ("positions", "velocities", "euler",
                                                           "rates")]
    compiled.model_step_into(*arrays, thrust, tau, np.atleast_2d(disturbance), params.mass,
                             np.broadcast_to(params.effectiveness(), (N, 3)),
                             np.broadcast_to(params.inertia_array, (N, 3)), params.g, 5e-4)
    for name, got in zip(("positions", "velocities", "euler", "rates"), arrays):
        np.testing.assert_allclose(got, getattr(expected, name), **TOLERANCE, err_msg=name)
