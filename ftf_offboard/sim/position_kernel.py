"""The built-in vehicle's position loop compiled: :func:`~ftf_offboard.sim.firmware.position_control`
as one scalar loop over the vehicles, which numba compiles.

The numpy function stays the reference (``tests/sim/test_position_kernel.py`` holds this to it
with NaN-free and NaN axes, speed and tilt limits): velocity target v* = K_p (p_sp − p) + v_ff
per axis, horizontal speed clipped to MPC_XY_VEL_MAX, vertical to [−descent, climb];
μ = K_v (v* − v) + a_ff; then the limit and the map (23) by their compiled twins
(:mod:`ftf_offboard.laws.compiled`). A hovering vehicle spends most of its 100 Hz outer loop
here, where numpy's per-call cost, not the arithmetic, dominates for a handful of vehicles.
"""

from __future__ import annotations

import math

import numpy as np

from ftf_offboard.laws import compiled as compiled_laws
from ftf_offboard.sim.px4_kernel import AVAILABLE, compile_kernel

__all__ = ["AVAILABLE", "acceleration_demand_into", "position_control_compiled"]

_HORIZONTAL_SPEED_FLOOR_MPS = 1e-9
"""Divisor floor of the horizontal speed clip, m/s (as in the numpy reference)."""


@compile_kernel
def acceleration_demand_into(mu: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                             position_sp: np.ndarray, velocity_ff: np.ndarray, acceleration_ff: np.ndarray,
                             climb_limit_mps: np.ndarray, descent_limit_mps: np.ndarray,
                             position_gain: np.ndarray, velocity_gain: np.ndarray,
                             xy_vel_max_mps: float) -> None:
    """μ ``(k, 3)`` m/s² before the limits, for rows already selected (NaN = axis free)."""
    target = np.empty(3)
    for i in range(mu.shape[0]):
        for axis in range(3):
            value = 0.0
            if not math.isnan(position_sp[i, axis]):
                value = position_gain[axis] * (position_sp[i, axis] - positions[i, axis])
            if not math.isnan(velocity_ff[i, axis]):
                value += velocity_ff[i, axis]
            target[axis] = value
        horizontal = math.hypot(target[0], target[1])
        if horizontal > xy_vel_max_mps:
            scale = xy_vel_max_mps / max(horizontal, _HORIZONTAL_SPEED_FLOOR_MPS)
            target[0] *= scale
            target[1] *= scale
        target[2] = min(max(target[2], -descent_limit_mps[i]), climb_limit_mps[i])
        for axis in range(3):
            free = math.isnan(position_sp[i, axis]) and math.isnan(velocity_ff[i, axis])
            value = 0.0 if free else velocity_gain[axis] * (target[axis] - velocities[i, axis])
            if not math.isnan(acceleration_ff[i, axis]):
                value += acceleration_ff[i, axis]
            mu[i, axis] = value


def position_control_compiled(positions: np.ndarray, velocities: np.ndarray, position_sp: np.ndarray,
                              velocity_ff: np.ndarray, acceleration_ff: np.ndarray,
                              climb_limit_mps: np.ndarray, descent_limit_mps: np.ndarray, yaw: np.ndarray,
                              position_gain: np.ndarray, velocity_gain: np.ndarray, xy_vel_max_mps: float,
                              min_vertical_mps2: float, max_accel_mps2: float, max_tilt_rad: float,
                              mass_kg: float, g: float) -> tuple[np.ndarray, np.ndarray]:
    """Desired attitude ``(k, 3)`` (roll, pitch, yaw rad) and thrust ``(k,)`` N of the selected
    rows; every array ``(k, …)`` and C-contiguous."""
    count = len(yaw)
    mu = np.empty((count, 3))
    acceleration_demand_into(mu, positions, velocities, position_sp, velocity_ff, acceleration_ff,
                             climb_limit_mps, descent_limit_mps, position_gain, velocity_gain, xy_vel_max_mps)
    limited = np.empty_like(mu)
    compiled_laws.limit_into(limited, mu, min_vertical_mps2, max_accel_mps2, math.tan(max_tilt_rad), g)
    attitude = np.empty_like(mu)
    attitude[:, 2] = yaw
    thrust_n = np.empty(count)
    compiled_laws.thrust_attitude_into(thrust_n, attitude, limited, np.sin(yaw), np.cos(yaw),
                                       np.full(count, float(mass_kg)), g)
    return attitude, thrust_n
