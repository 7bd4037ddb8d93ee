"""The inner-loop model and predictor: hand-derived values and invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftf_offboard.laws.inner_loop import (
    IDEAL_INNER_LOOP,
    INNER_LOOP_PRESETS,
    PX4_INNER_LOOP,
    InnerLoopModel,
    lagged_acceleration_step,
    predict_state,
)


def test_lag_step_is_the_exact_first_order_response() -> None:
    accel = np.zeros((1, 3))
    command = np.array([[1.0, -2.0, 0.5]])
    constants = np.array([0.1, 0.1, 0.05])
    result = lagged_acceleration_step(accel, command, 0.1, constants)
    expected = command * (1.0 - np.exp(-0.1 / constants))
    np.testing.assert_allclose(result, expected)
    # two half steps are one step: the discretization is exact, not Euler
    half = lagged_acceleration_step(lagged_acceleration_step(accel, command, 0.05, constants), command, 0.05, constants)
    np.testing.assert_allclose(half, result)


def test_zero_time_constant_follows_the_command_at_once() -> None:
    result = lagged_acceleration_step(np.ones((2, 3)), np.full((2, 3), 3.0), 0.02, np.zeros(3))
    np.testing.assert_array_equal(result, np.full((2, 3), 3.0))


def test_lag_step_rejects_a_negative_step() -> None:
    with pytest.raises(ValueError, match="dt"):
        lagged_acceleration_step(np.zeros((1, 3)), np.zeros((1, 3)), -0.01, np.ones(3))


def test_prediction_is_constant_acceleration_kinematics_per_axis() -> None:
    p = np.array([[1.0, 2.0, 3.0]])
    v = np.array([[0.5, -1.0, 0.0]])
    a = np.array([[2.0, 0.0, -4.0]])
    horizons = np.array([0.2, 0.2, 0.1])
    positions, velocities = predict_state(p, v, a, horizons)
    np.testing.assert_allclose(positions, [[1.0 + 0.1 + 0.04, 2.0 - 0.2, 3.0 - 0.02]])
    np.testing.assert_allclose(velocities, [[0.5 + 0.4, -1.0, -0.4]])


def test_presets_horizons() -> None:
    np.testing.assert_allclose(PX4_INNER_LOOP.horizons_s, [0.16, 0.16, 0.10])
    np.testing.assert_array_equal(IDEAL_INNER_LOOP.horizons_s, np.zeros(3))
    assert set(INNER_LOOP_PRESETS) == {"px4", "ideal"}


def test_a_vertical_dead_time_of_its_own_shortens_only_the_vertical_horizon() -> None:
    """ArduPilot tilts after 0.05 s but sets the thrust at once: x and y keep delay + tilt lag,
    z is its own dead time plus the thrust lag; without it z takes the common dead time."""
    model = InnerLoopModel(delay_s=0.05, tilt_time_constant_s=0.11, thrust_time_constant_s=0.02, thrust_delay_s=0.0)
    np.testing.assert_allclose(model.delays_s, [0.05, 0.05, 0.0])
    np.testing.assert_allclose(model.horizons_s, [0.16, 0.16, 0.02])
    np.testing.assert_allclose(InnerLoopModel(0.05, 0.11, 0.02).horizons_s, [0.16, 0.16, 0.07])


@pytest.mark.parametrize("value", [-0.1, math.nan, 3.0])
def test_model_rejects_implausible_constants(value: float) -> None:
    with pytest.raises(ValueError, match="delay_s"):
        InnerLoopModel(value, 0.1, 0.05)
    with pytest.raises(ValueError, match="thrust_delay_s"):
        InnerLoopModel(0.05, 0.1, 0.05, thrust_delay_s=value)
