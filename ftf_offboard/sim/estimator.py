"""The error of PX4's EKF2 on SIH, as the built-in vehicle's telemetry can report it.

Measured on real PX4 v1.16 SIH flying the formation of ``sitl/px4_sitl_3.toml`` (three
instances; EKF2's LOCAL_POSITION_NED against SIH's ground truth, HIL_STATE_QUATERNION, both on
the GCS link at 50 Hz, 60 s of formation each; docs/inner-loop.md):

- the position error has standard deviations of about 0.18 m East, 0.12 m North and 0.24 m Up
  and decorrelates (1/e) in 4–6 s; it is smooth: what changes faster than 0.5 s is 4 mm, while
  what changes faster than 8 s is 0.035 m North, 0.07 m East and 0.06 m Up;
- EKF2's velocity is not the derivative of its positions: the two disagree by 0.27 m/s East,
  0.17 m/s North and 0.13 m/s Up (standard deviations), decorrelating in about 3 s.

The model has one part for each: a first-order Gauss-Markov process (the measured deviation and
decorrelation time) seen through a first-order smoothing lag of :data:`SIH_SMOOTHING_TIME_S`,
which keeps the position error as smooth as EKF2's (a raw Gauss-Markov process has increments
that a 50 Hz derivative turns into metres per second); and a Gauss-Markov disagreement added to
the position error's own rate to give the velocity error. Independent per axis and vehicle,
exact discretization over each telemetry step, seeded per vehicle so lockstep runs repeat.
"""

from __future__ import annotations

import math

import numpy as np

SIH_POSITION_SIGMA_ENU_M = np.array([0.18, 0.12, 0.24])
"""Standard deviation of the position error's Gauss-Markov process, East, North, Up, m."""
SIH_CORRELATION_TIME_S = 5.0
"""Decorrelation (1/e) time of the position error, s."""
SIH_SMOOTHING_TIME_S = 0.5
"""Time constant of the lag that smooths the position error, s."""
SIH_VELOCITY_DISAGREEMENT_SIGMA_ENU_MPS = np.array([0.27, 0.17, 0.13])
"""Standard deviation of the velocity error less the position error's rate, East, North, Up, m/s."""
SIH_VELOCITY_CORRELATION_TIME_S = 3.0
"""Decorrelation (1/e) time of that disagreement, s."""
ESTIMATOR_ERRORS = ("none", "sih")
"""``--estimator-error`` choices: the true state, or EKF2-on-SIH's error added to it."""


class EstimatorError:
    """Position and velocity errors of ``count`` vehicles' estimators (world ENU).

    Args:
        count: number of vehicles.
        seed: base of the per-vehicle random streams.
    """

    def __init__(self, count: int, seed: int = 0) -> None:
        self._rng = np.random.default_rng(seed)
        self._wander_m = self._rng.standard_normal((count, 3)) * SIH_POSITION_SIGMA_ENU_M
        self.position_m = self._wander_m.copy()
        self._disagreement_mps = self._rng.standard_normal((count, 3)) * SIH_VELOCITY_DISAGREEMENT_SIGMA_ENU_MPS
        self.velocity_mps = self._disagreement_mps.copy()
        self._time_s: float | None = None

    def advance(self, now_s: float) -> None:
        """Bring the processes to simulated time ``now_s`` (no change for a repeated time)."""
        if self._time_s is not None and now_s <= self._time_s:
            return
        dt = 0.0 if self._time_s is None else now_s - self._time_s
        self._time_s = now_s
        if dt == 0.0:
            return
        shape = self.position_m.shape
        self._wander_m = _gauss_markov_step(self._wander_m, SIH_POSITION_SIGMA_ENU_M, SIH_CORRELATION_TIME_S, dt,
                                            self._rng.standard_normal(shape))
        smoothing = 1.0 - math.exp(-dt / SIH_SMOOTHING_TIME_S)
        previous = self.position_m
        self.position_m = previous + smoothing * (self._wander_m - previous)
        self._disagreement_mps = _gauss_markov_step(self._disagreement_mps, SIH_VELOCITY_DISAGREEMENT_SIGMA_ENU_MPS,
                                                    SIH_VELOCITY_CORRELATION_TIME_S, dt,
                                                    self._rng.standard_normal(shape))
        self.velocity_mps = (self.position_m - previous) / dt + self._disagreement_mps


def _gauss_markov_step(value: np.ndarray, sigma: np.ndarray, correlation_time_s: float, dt: float,
                       noise: np.ndarray) -> np.ndarray:
    """One exact step of a first-order Gauss-Markov process of stationary deviation ``sigma``."""
    decay = math.exp(-dt / correlation_time_s)
    return decay * value + math.sqrt(1.0 - decay * decay) * sigma * noise
