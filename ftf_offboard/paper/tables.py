"""The leader and the disturbance sampled once per step, for the compiled kernels.

A kernel cannot call back into Python at every step, so p_d, ṗ_d, p̈_d and d(t) are sampled
beforehand at t = k·dt. The paper's circle (38) is sampled in one numpy expression (the same
formula as :meth:`ftf_offboard.trajectories.CircleTrajectory.sample`, which stays the reference),
and so is Table 1's disturbance (:func:`ftf_offboard.model.paper_disturbance` takes an array of
times as it is); any other leader or disturbance is called once per step.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ftf_offboard.model import paper_disturbance
from ftf_offboard.trajectories import CircleTrajectory


def leader_table(trajectory: object, times: np.ndarray) -> np.ndarray:
    """``(K, 3, 3)``: rows p_d (m), ṗ_d (m/s), p̈_d (m/s²) of ``trajectory`` at each of ``times``
    ``(K,)`` s (any object with ``sample(t) -> (p, v, a)``)."""
    if type(trajectory) is CircleTrajectory and trajectory.duration_s is None and (
            times.size == 0 or times.min() >= 0.0):
        return _circle_table(trajectory, times)
    table = np.empty((times.size, 3, 3))
    for k, t in enumerate(times.tolist()):
        table[k] = trajectory.sample(t)  # type: ignore[attr-defined]
    return table


def _circle_table(circle: CircleTrajectory, times: np.ndarray) -> np.ndarray:
    """:meth:`CircleTrajectory.sample` at every t ≥ 0 of ``times`` (no end time), vectorized."""
    angle = circle.angular_rate_rad_s * times + circle.phase_rad
    cosine, sine = np.cos(angle), np.sin(angle)
    omega, radius = circle.angular_rate_rad_s, circle.radius_m
    center = np.array(circle.center)
    table = np.zeros((times.size, 3, 3))
    table[:, 0, 0] = center[0] + radius * cosine
    table[:, 0, 1] = center[1] + radius * sine
    table[:, 0, 2] = center[2] + radius * 0.0
    table[:, 1, 0] = radius * omega * -sine
    table[:, 1, 1] = radius * omega * cosine
    table[:, 2, 0] = -radius * omega ** 2 * cosine
    table[:, 2, 1] = -radius * omega ** 2 * sine
    return table


def disturbance_table(disturbance: Callable[[float], np.ndarray] | None, times: np.ndarray,
                      n: int) -> np.ndarray:
    """``(K, m, 3)`` torques d(t) in N·m at each of ``times``: m = 1 when ``disturbance``
    returns ``(3,)`` (every vehicle) or is ``None`` (zeros), m = n when it returns ``(n, 3)``."""
    if disturbance is None:
        return np.zeros((times.size, 1, 3))
    if disturbance is paper_disturbance:
        return np.ascontiguousarray(paper_disturbance(times).T[:, None, :])  # type: ignore[arg-type]
    first = np.asarray(disturbance(float(times[0])), dtype=float) if times.size else np.zeros(3)
    rows = 1 if first.shape == (3,) else n
    if first.shape not in ((3,), (n, 3)):
        raise ValueError(f"disturbance(t) must return (3,) or ({n}, 3), got {first.shape}")
    table = np.empty((times.size, rows, 3))
    for k, t in enumerate(times.tolist()):
        table[k] = np.asarray(disturbance(t), dtype=float).reshape(rows, 3)
    return table
