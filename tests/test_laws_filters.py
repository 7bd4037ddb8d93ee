"""The differentiator (30), the observer (24), its bound (25), the attitude law (27)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftf_offboard.laws import (
    AttitudeGains,
    ObserverGains,
    attitude_torque,
    differentiator_step,
    observer_derivatives,
    observer_settling_bound,
    observer_step,
)
from ftf_offboard.metrics import convergence_time
from ftf_offboard.model import paper_disturbance

INERTIA = np.array([0.0020, 0.0022, 0.0030])


def test_differentiator_starts_quiet_and_follows_a_ramp_exactly() -> None:
    dt, slope = 0.01, 2.0
    state, derivative = differentiator_step(np.array([1.0]), np.array([1.0]), dt)
    assert derivative[0] == 0.0
    for k in range(1, 200):
        state, derivative = differentiator_step(state, np.array([1.0 + slope * k * dt]), dt)
    assert np.isclose(derivative[0], slope, rtol=1e-9)


def test_differentiator_first_step_hand_value() -> None:
    state, derivative = differentiator_step(np.zeros(2), np.array([1.0, -2.0]), 0.01, tc=0.01)
    assert np.allclose(state, [0.5, -1.0])
    assert np.allclose(derivative, [50.0, -100.0])


def test_differentiator_rejects_bad_step() -> None:
    with pytest.raises(ValueError, match="dt"):
        differentiator_step(0.0, 1.0, -0.01)


def test_observer_derivatives_hand_values() -> None:
    gains = ObserverGains(rho1=6.0, rho2=3.0, rho3=2.5, alpha=1.5)
    d_rate, d_dist = observer_derivatives(np.array([[1.0, -4.0, 0.0]]), np.zeros((1, 3)),
                                          np.full((1, 3), 0.5), np.full((1, 3), 2.0), gains)
    assert np.allclose(d_rate, [[11.5, 2.5 - 12.0 - 24.0, 2.5]])
    assert np.allclose(d_dist, [[2.5, -2.5, 0.0]])


def test_observer_step_is_forward_euler() -> None:
    gains = ObserverGains()
    rate_estimate, dist_estimate = observer_step(np.ones((1, 3)), np.zeros((1, 3)),
                                                 np.zeros((1, 3)), np.zeros((1, 3)), gains, 0.1)
    assert np.allclose(rate_estimate, 0.9)
    assert np.allclose(dist_estimate, 0.25)


def test_bound_minimizer_and_conditions() -> None:
    gains = ObserverGains()
    bound = observer_settling_bound(gains, 1.364)
    low, high = gains.rho3 - 1.364, gains.rho3 + 1.364
    h = 1 / 6 + (2 * math.e / (low * 6)) ** (1 / 3)
    k = 1 + 1 / (low * (1 / high - h / 6))
    for epsilon in np.geomspace(1e-3, 10, 200):
        assert bound <= 1 / (3 * 0.5 * epsilon ** 0.5) + 2 * epsilon ** 0.5 * k / 6 + 1e-12
    assert 3.0 < bound < 3.6
    with pytest.raises(ValueError, match="rho3 > L2"):
        observer_settling_bound(gains, 3.0)
    with pytest.raises(ValueError, match="rho1/h"):
        observer_settling_bound(ObserverGains(rho1=2.0), 1.364)


def test_observer_error_below_1e2_after_bound_with_table1_disturbances() -> None:
    gains = ObserverGains()
    dt, duration = 5e-4, 10.0
    rate_bound = np.array([0.003 * 0.8, 0.002 * 1.5, 0.005 * 0.5]) / INERTIA
    bounds = [observer_settling_bound(gains, bound) for bound in rate_bound]
    rate = np.array([[0.3, -0.2, 0.1]])
    rate_estimate = rate.copy()
    dist_estimate = np.zeros((1, 3))
    worst_after_bound = np.zeros(3)
    for k in range(int(duration / dt)):
        t = k * dt
        control = np.array([[np.sin(2 * t), np.cos(t), -0.5 * np.sin(3 * t)]])
        true_disturbance = paper_disturbance(t) / INERTIA
        error = np.abs(true_disturbance - dist_estimate[0])
        worst_after_bound = np.where(t >= np.array(bounds), np.maximum(worst_after_bound, error),
                                     worst_after_bound)
        rate_estimate, dist_estimate = observer_step(rate, rate_estimate, dist_estimate, control,
                                                     gains, dt)
        rate = rate + dt * (control + true_disturbance * np.ones((1, 3)))
    assert np.all(worst_after_bound > 0) and np.all(worst_after_bound < 1e-2)


def test_attitude_torque_hand_values() -> None:
    gains = AttitudeGains()
    zeros = np.zeros((1, 3))
    tau = attitude_torque(zeros, zeros, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]),
                          zeros, np.array([[0.0, 0.0, 2.0]]), gains, INERTIA, 0.35, 2.2)
    assert np.allclose(tau, [[7.0 * 0.0020 / 0.35, 9.0 * 0.0022 / 0.35, -2.0 * 0.0030 / 2.2]])


def test_attitude_yaw_error_wraps_the_short_way() -> None:
    gains = AttitudeGains()
    zeros = np.zeros((1, 3))
    tau = attitude_torque(np.array([[0.0, 0.0, -math.pi + 0.1]]), zeros,
                          np.array([[0.0, 0.0, math.pi - 0.1]]), zeros, zeros, zeros, gains,
                          INERTIA, 0.35, 2.2)
    expected = -3.5 * (0.2 ** 0.75 + 0.2 ** 1.25) * 0.0030 / 2.2
    assert np.isclose(tau[0, 2], expected)


def test_attitude_per_vehicle_parameters() -> None:
    gains = AttitudeGains()
    zeros = np.zeros((2, 3))
    tau = attitude_torque(zeros, zeros, zeros, zeros, np.ones((2, 3)), zeros, gains,
                          np.array([INERTIA, 2 * INERTIA]), np.array([0.35, 0.7]),
                          np.array([2.2, 4.4]))
    assert np.allclose(tau[0], tau[1])
    assert np.allclose(tau[0], INERTIA / [0.35, 0.35, 2.2])


def test_attitude_gains_validation_and_exponents() -> None:
    assert np.isclose(AttitudeGains().beta2, 6 / 7)
    with pytest.raises(ValueError, match="beta1_prime"):
        AttitudeGains(beta1_prime=0.9)


def test_observer_settles_within_bound_from_any_initial_rate_error() -> None:
    """Fixed time in σ1(0): rate errors of 1, 100 and 1e4 rad/s all settle before (25)."""
    gains = ObserverGains()
    dt = 5e-4
    rate_bounds = np.array([0.003 * 0.8, 0.002 * 1.5, 0.005 * 0.5]) / INERTIA
    bounds = np.array([observer_settling_bound(gains, bound) for bound in rate_bounds])
    rate = np.zeros((3, 3))
    rate_estimate = rate - np.array([1.0, 1e2, 1e4])[:, None]
    dist_estimate = np.zeros((3, 3))
    times = np.arange(int((bounds.max() + 1.0) / dt)) * dt
    errors = np.empty((times.size, 3, 3))
    for k, t in enumerate(times):
        true_disturbance = paper_disturbance(t) / INERTIA
        errors[k] = np.abs(true_disturbance - dist_estimate)
        rate_estimate, dist_estimate = observer_step(rate, rate_estimate, dist_estimate,
                                                     np.zeros((3, 3)), gains, dt)
        rate = rate + dt * true_disturbance
    for start in range(3):
        for axis in range(3):
            settled = convergence_time(times, errors[:, start, axis], 1e-2)
            assert settled is not None and settled < bounds[axis], (start, axis, settled)
