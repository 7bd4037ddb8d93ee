"""The quadrotor model of the paper: position dynamics (2), attitude dynamics (3), a stepper.

World frame ENU (z up), Z-Y-X Euler angles (φ, θ, ψ), as in :mod:`ftf_offboard.frames`. All
functions are vectorized over n vehicles and accept per-vehicle parameters. Nothing here knows
about the paper's scenario except the default values of Table 1 and :func:`paper_disturbance`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from ftf_offboard.laws.attitude import control_effectiveness
from ftf_offboard.laws.thrust import STANDARD_GRAVITY_MPS2

TABLE1_INERTIA_KGM2 = (0.0020, 0.0022, 0.0030)
"""Table 1: J = diag(J_1, J_2, J_3), kg·m²."""


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters, defaults from Table 1 of the paper.

    ``mass`` kg (scalar or ``(n,)``), ``inertia`` kg·m² (``(3,)`` or ``(n, 3)``), ``arm_length`` l
    in m and ``yaw_coefficient`` c (force-to-moment factor) scalars or ``(n,)``, ``g`` m/s².
    """

    mass: float | np.ndarray = 0.468
    inertia: tuple[float, float, float] | np.ndarray = TABLE1_INERTIA_KGM2
    arm_length: float | np.ndarray = 0.35
    yaw_coefficient: float | np.ndarray = 2.2
    g: float = STANDARD_GRAVITY_MPS2

    def __post_init__(self) -> None:
        for name in ("mass", "inertia", "arm_length", "yaw_coefficient"):
            if np.any(np.asarray(getattr(self, name), dtype=float) <= 0.0):
                raise ValueError(f"QuadrotorParams: {name} must be > 0")

    def effectiveness(self) -> np.ndarray:
        """(l/J_1, l/J_2, c/J_3): angular acceleration per unit torque command, ``(3,)`` or
        ``(n, 3)``, computed once and read-only."""
        return self._effectiveness

    @cached_property
    def _effectiveness(self) -> np.ndarray:
        """Cache of :meth:`effectiveness`, read-only."""
        values = control_effectiveness(self.inertia, self.arm_length, self.yaw_coefficient)
        values.setflags(write=False)
        return values

    @cached_property
    def inertia_array(self) -> np.ndarray:
        """``inertia`` as a read-only float array, ``(3,)`` or ``(n, 3)`` kg·m² (computed once)."""
        values = np.array(self.inertia, dtype=float)
        values.setflags(write=False)
        return values


def paper_disturbance(t: float) -> np.ndarray:
    """Table 1's disturbance torques at time ``t`` s, ``(3,)`` N·m (roll, pitch, yaw):
    d_1 = 0.003 sin(0.8t + 5), d_2 = 0.002 cos(1.5t + 3), d_3 = 0.005 sin(0.5t + 2)."""
    return np.array([0.003 * np.sin(0.8 * t + 5.0), 0.002 * np.cos(1.5 * t + 3.0),
                     0.005 * np.sin(0.5 * t + 2.0)])


PAPER_DISTURBANCE_BOUND_NM = np.array([0.003, 0.002, 0.005])
"""Amplitude of :func:`paper_disturbance` per axis, N·m (L1 once divided by J)."""

PAPER_DISTURBANCE_RATE_BOUND_NMPS = np.array([0.003 * 0.8, 0.002 * 1.5, 0.005 * 0.5])
"""Bound on |ḋ| of :func:`paper_disturbance` per axis, N·m/s (L2 once divided by J)."""


def position_acceleration(thrust: ArrayLike, euler: ArrayLike, mass: ArrayLike,
                          g: float = STANDARD_GRAVITY_MPS2) -> np.ndarray:
    """Translational acceleration (2), ``(n, 3)`` m/s²: (T/m)·R(φ, θ, ψ) e_z − g e_z.

    ``thrust`` T ≥ 0 in N, ``(n,)``; ``euler`` (φ, θ, ψ) rad ``(n, 3)``; ``mass`` kg, scalar or
    ``(n,)``.
    """
    angles = np.asarray(euler, dtype=float)
    sines, cosines = np.sin(angles), np.cos(angles)
    sin_roll, sin_pitch, sin_yaw = sines[..., 0], sines[..., 1], sines[..., 2]
    cos_roll, cos_pitch, cos_yaw = cosines[..., 0], cosines[..., 1], cosines[..., 2]
    specific = np.asarray(thrust, dtype=float) / np.asarray(mass, dtype=float)
    acceleration = np.empty(angles.shape)
    tilt_part = cos_roll * sin_pitch
    acceleration[..., 0] = specific * (tilt_part * cos_yaw + sin_roll * sin_yaw)
    acceleration[..., 1] = specific * (tilt_part * sin_yaw - sin_roll * cos_yaw)
    acceleration[..., 2] = specific * cos_roll * cos_pitch - g
    return acceleration


def angular_acceleration(tau: ArrayLike, disturbance: ArrayLike,
                         params: QuadrotorParams) -> np.ndarray:
    """Euler-angle accelerations (3), ``(n, 3)`` rad/s²: ((lτ_1 + d_1)/J_1, (lτ_2 + d_2)/J_2,
    (cτ_3 + d_3)/J_3). ``tau`` ``(n, 3)`` torque commands; ``disturbance`` N·m ``(3,)`` (the
    same on every vehicle) or ``(n, 3)``."""
    return (params.effectiveness() * np.asarray(tau, dtype=float)
            + np.asarray(disturbance, dtype=float) / params.inertia_array)


@dataclass
class QuadState:
    """State of n vehicles, each field ``(n, 3)``: positions m, velocities m/s (ENU), Euler
    angles (φ, θ, ψ) rad (yaw not wrapped: it is integrated continuously), Euler-angle rates
    rad/s (the paper's model (3) is written directly in Euler angles)."""

    positions: np.ndarray
    velocities: np.ndarray
    euler: np.ndarray
    rates: np.ndarray

    def __post_init__(self) -> None:
        self.positions = np.array(self.positions, dtype=float).reshape(-1, 3)
        shape = self.positions.shape
        for name in ("velocities", "euler", "rates"):
            array = np.array(getattr(self, name), dtype=float)
            if array.shape != shape:
                raise ValueError(f"QuadState: {name} has shape {array.shape}, expected {shape}")
            setattr(self, name, array)

    @classmethod
    def at_rest(cls, positions: ArrayLike, yaw: ArrayLike = 0.0) -> QuadState:
        """Vehicles at ``positions`` ``(n, 3)``, level, still, heading ``yaw`` rad."""
        points = np.array(positions, dtype=float).reshape(-1, 3)
        euler = np.zeros_like(points)
        euler[:, 2] = yaw
        return cls(points, np.zeros_like(points), euler, np.zeros_like(points))

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return int(self.positions.shape[0])


def semi_implicit_euler_step(state: QuadState, thrust: ArrayLike, tau: ArrayLike,
                             disturbance: ArrayLike, params: QuadrotorParams,
                             dt: float) -> QuadState:
    """Advance (2) and (3) by ``dt`` s with semi-implicit (symplectic) Euler; returns a new state.

    Velocities and rates first, from the accelerations at the start of the step, then positions
    and angles from the updated velocities and rates. Explicit (no solve), one evaluation per
    step, first order, and stable on the undamped oscillations a plain forward Euler amplifies.
    Inputs are held over the step (zero-order hold): ``thrust`` N ``(n,)``, ``tau`` ``(n, 3)``,
    ``disturbance`` N·m ``(3,)`` or ``(n, 3)``. The observer's sign term chatters at the step,
    so results depend on ``dt``; 1 ms or less is what the paper's scenario uses.
    """
    if not dt > 0.0:
        raise ValueError(f"semi_implicit_euler_step: dt must be > 0, got {dt}")
    acceleration = position_acceleration(thrust, state.euler, params.mass, params.g)
    angular = angular_acceleration(tau, disturbance, params)
    velocities = state.velocities + dt * acceleration
    rates = state.rates + dt * angular
    return QuadState(state.positions + dt * velocities, velocities,
                     state.euler + dt * rates, rates)
