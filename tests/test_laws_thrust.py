"""Actuator limits and the map (23): hand values and hypothesis properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ftf_offboard.laws import ActuatorLimits, limit_acceleration, normalized_thrust, thrust_attitude
from ftf_offboard.model import position_acceleration

G = 9.81
MASS = 0.468
finite = st.floats(-200.0, 200.0, allow_nan=False)
accelerations = arrays(np.float64, st.tuples(st.integers(1, 5), st.just(3)), elements=finite)
yaws = st.floats(-4.0, 4.0, allow_nan=False)


def test_hover_maps_to_level_weight() -> None:
    thrust, roll, pitch = thrust_attitude(np.zeros((1, 3)), 0.0, MASS)
    assert np.allclose([thrust[0], roll[0], pitch[0]], [MASS * G, 0.0, 0.0])


def test_forward_acceleration_pitches_45_degrees() -> None:
    thrust, roll, pitch = thrust_attitude(np.array([[G, 0.0, 0.0]]), 0.0, MASS)
    assert np.isclose(pitch[0], math.pi / 4) and np.isclose(roll[0], 0.0)
    assert np.isclose(thrust[0], MASS * G * math.sqrt(2.0))


def test_lateral_acceleration_rolls_negative_toward_plus_y() -> None:
    _, roll, pitch = thrust_attitude(np.array([[0.0, G, 0.0]]), 0.0, MASS)
    assert np.isclose(roll[0], -math.pi / 4) and np.isclose(pitch[0], 0.0)


def test_yaw_rotates_the_decomposition() -> None:
    _, roll, pitch = thrust_attitude(np.array([[0.0, G, 0.0]]), math.pi / 2, MASS)
    assert np.isclose(pitch[0], math.pi / 4) and np.isclose(roll[0], 0.0, atol=1e-12)


def test_free_fall_is_defined_and_level() -> None:
    thrust, roll, pitch = thrust_attitude(np.array([[0.0, 0.0, -G]]), 0.3, MASS)
    assert thrust[0] == 0.0 and roll[0] == 0.0 and pitch[0] == 0.0


def test_normalized_thrust_mass_cancels() -> None:
    assert np.allclose(normalized_thrust(np.zeros((2, 3)), 0.5), [0.5, 0.5])
    assert np.isclose(normalized_thrust(np.array([[0.0, 0.0, G]]), 0.4)[0], 0.8)


def test_limits_default_values_and_validation() -> None:
    limits = ActuatorLimits()
    assert np.isclose(limits.max_tilt_rad, math.radians(45))
    assert np.isclose(limits.max_accel_mps2, 2 * G)
    assert np.isclose(limits.min_vertical_accel_mps2, 0.24 * G)
    with pytest.raises(ValueError, match="max_tilt_rad"):
        ActuatorLimits(max_tilt_rad=2.0)
    with pytest.raises(ValueError, match="min_vertical"):
        ActuatorLimits(min_vertical_accel_mps2=0.0)
    with pytest.raises(ValueError, match="max_accel"):
        ActuatorLimits(max_accel_mps2=1.0, min_vertical_accel_mps2=2.0)


def test_limit_hand_values() -> None:
    limits = ActuatorLimits()
    mu = np.array([[100.0, 0.0, 0.0], [0.0, 0.0, 100.0], [0.0, 0.0, -100.0], [1.0, -1.0, 0.5]])
    limited = limit_acceleration(mu, limits)
    assert np.allclose(limited[0], [G, 0.0, 0.0])
    assert np.allclose(limited[1], [0.0, 0.0, G])
    assert np.allclose(limited[2], [0.0, 0.0, 0.24 * G - G])
    assert np.array_equal(limited[3], mu[3])
    assert np.array_equal(mu[0], [100.0, 0.0, 0.0])


def test_limit_ceiling_trims_horizontal_first() -> None:
    limits = ActuatorLimits(max_tilt_rad=math.radians(80))
    limited = limit_acceleration(np.array([[300.0, 400.0, 1.5 * G]]), limits)
    specific = limited[0] + [0.0, 0.0, G]
    assert np.isclose(np.linalg.norm(specific), 2 * G)
    assert np.isclose(specific[2], 2 * G)
    assert np.allclose(specific[:2], 0.0)


@settings(max_examples=200, deadline=None)
@given(accelerations, yaws)
def test_thrust_attitude_inverts_model_position_dynamics(mu: np.ndarray, yaw: float) -> None:
    thrust, roll, pitch = thrust_attitude(mu, yaw, MASS)
    euler = np.stack([roll, pitch, np.full_like(roll, yaw)], axis=-1)
    reconstructed = position_acceleration(thrust, euler, MASS)
    defined = thrust > 1e-6
    assert np.allclose(reconstructed[defined], mu[defined], atol=1e-8 * (1 + np.abs(mu).max()))


@settings(max_examples=200, deadline=None)
@given(accelerations, st.floats(0.1, 1.5), st.floats(1.1 * G, 4 * G), st.floats(0.05, 0.9))
def test_limits_are_respected(mu: np.ndarray, tilt: float, ceiling: float,
                              floor_fraction: float) -> None:
    limits = ActuatorLimits(max_tilt_rad=tilt, max_accel_mps2=ceiling,
                            min_vertical_accel_mps2=floor_fraction * G)
    specific = limit_acceleration(mu, limits) + [0.0, 0.0, G]
    horizontal = np.hypot(specific[:, 0], specific[:, 1])
    assert np.all(specific[:, 2] >= limits.min_vertical_accel_mps2 - 1e-9)
    assert np.all(np.linalg.norm(specific, axis=1) <= ceiling * (1 + 1e-9))
    assert np.all(np.arctan2(horizontal, specific[:, 2]) <= tilt + 1e-9)
    _, roll, pitch = thrust_attitude(specific - [0.0, 0.0, G], 0.7, MASS)
    assert np.all(np.abs(pitch) < math.pi / 2)
    again = limit_acceleration(specific - [0.0, 0.0, G], limits)
    assert np.allclose(again, specific - [0.0, 0.0, G])


def test_per_vehicle_yaw_and_mass() -> None:
    mu = np.array([[G, 0.0, 0.0], [G, 0.0, 0.0]])
    thrust, roll, pitch = thrust_attitude(mu, np.array([0.0, math.pi / 2]), np.array([1.0, 2.0]))
    assert np.allclose(thrust, [G * math.sqrt(2), 2 * G * math.sqrt(2)])
    assert np.allclose(pitch, [math.pi / 4, 0.0], atol=1e-12)
    assert np.allclose(roll, [0.0, math.pi / 4])
