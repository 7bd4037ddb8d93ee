"""The built-in vehicle's model of EKF2's error on SIH: its statistics, and its repeatability."""

from __future__ import annotations

import math

import numpy as np

from ftf_offboard.sim.estimator import (
    SIH_CORRELATION_TIME_S,
    SIH_POSITION_SIGMA_ENU_M,
    SIH_SMOOTHING_TIME_S,
    SIH_VELOCITY_DISAGREEMENT_SIGMA_ENU_MPS,
    EstimatorError,
)


def _samples(seed: int, steps: int = 20000, dt: float = 0.02, count: int = 50) -> tuple[np.ndarray, np.ndarray]:
    error = EstimatorError(count, seed)
    positions = np.empty((steps, count, 3))
    velocities = np.empty((steps, count, 3))
    for k in range(steps):
        error.advance(k * dt)
        positions[k], velocities[k] = error.position_m, error.velocity_mps
    return positions, velocities


def test_deviations_and_correlation_time_are_the_models() -> None:
    """The smoothing lag keeps τ/(τ + τ_s) of the process's variance; the correlation at one
    decorrelation time is still about 1/e."""
    positions, _ = _samples(1)
    smoothed = SIH_POSITION_SIGMA_ENU_M * math.sqrt(SIH_CORRELATION_TIME_S / (SIH_CORRELATION_TIME_S + SIH_SMOOTHING_TIME_S))
    np.testing.assert_allclose(positions.std(axis=(0, 1)), smoothed, rtol=0.1)
    lag = int(SIH_CORRELATION_TIME_S / 0.02)
    east = positions[:, :, 0]
    correlation = (east[:-lag] * east[lag:]).mean() / (east * east).mean()
    assert abs(correlation - math.exp(-1.0)) < 0.1


def test_the_position_error_is_smooth_and_the_velocity_disagrees_with_its_rate() -> None:
    """As EKF2's: what the position error does faster than 0.5 s is millimetres (a raw
    Gauss-Markov process would move centimetres per 20 ms step), and the velocity error less the
    position error's rate has the measured disagreement's deviation."""
    positions, velocities = _samples(2, steps=5000)
    window = 25
    kernel = np.ones(window) / window
    east = positions[:, 0, 0] - positions[:, 0, 0].mean()
    fast = (east - np.convolve(east, kernel, "same"))[window:-window]
    assert fast.std() < 0.01
    rate = np.diff(positions, axis=0) / 0.02
    disagreement = velocities[1:] - rate
    np.testing.assert_allclose(disagreement.std(axis=(0, 1)), SIH_VELOCITY_DISAGREEMENT_SIGMA_ENU_MPS, rtol=0.15)


def test_same_seed_same_errors_and_a_repeated_time_changes_nothing() -> None:
    a, _ = _samples(7, steps=50)
    b, _ = _samples(7, steps=50)
    np.testing.assert_array_equal(a, b)
    error = EstimatorError(2, 3)
    error.advance(1.0)
    before = error.position_m.copy()
    error.advance(1.0)
    error.advance(0.5)
    np.testing.assert_array_equal(error.position_m, before)
