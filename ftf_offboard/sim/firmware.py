"""The simulated vehicle's flight controller, vectorized over every vehicle in the process.

Two loops, as on PX4:

- the **attitude loop** (:class:`AttitudeLoop`, every physics step): differentiator (30)
  cascaded on the desired attitude (Θ_d → Θ̇_d → Θ̈_d), the fixed-time observer (24) and the
  fixed-time attitude law (27), all from :mod:`ftf_offboard.laws`, with torque limits;
- the **position loop** (:func:`position_control`, at the outer rate): a cascaded P
  (position → velocity) / P (velocity → acceleration) controller with PX4's gains and speed
  limits, turned into attitude and thrust by the paper's map (23) after
  :func:`~ftf_offboard.laws.limit_acceleration`. Hold, takeoff, land, return and
  SET_POSITION_TARGET_LOCAL_NED all fly through it.

Setpoints live in :class:`Setpoints`, one row per vehicle, written by the navigator.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ftf_offboard.frames import wrap_angle
from ftf_offboard.laws import (
    ActuatorLimits,
    AttitudeGains,
    ObserverGains,
    attitude_torque,
    differentiator_step,
    limit_acceleration,
    observer_step,
    thrust_attitude,
)
from ftf_offboard.model import QuadrotorParams, QuadState

KIND_IDLE = 0
"""Motors at zero thrust, attitude held level (armed on the ground, or disarmed)."""
KIND_ATTITUDE = 1
"""Offboard attitude + thrust (SET_ATTITUDE_TARGET with the attitude used)."""
KIND_RATES = 2
"""Offboard body rates + thrust: the desired attitude integrates the commanded rates."""
KIND_POSITION = 3
"""Position/velocity/acceleration setpoint through the position loop."""


def group_rows(keys: Sequence[Hashable]) -> list[tuple[Hashable, np.ndarray]]:
    """Vehicles grouped by equal ``keys``: [(key, row indices)], so a law with scalar gains
    runs once per distinct parameter set (usually once for the whole fleet)."""
    groups: dict[Hashable, list[int]] = {}
    for row, key in enumerate(keys):
        groups.setdefault(key, []).append(row)
    return [(key, np.array(rows)) for key, rows in groups.items()]


class Setpoints:
    """What each vehicle is asked to fly, one row per vehicle (world ENU, radians, 0..1 thrust).

    ``position``, ``velocity``, ``acceleration`` and ``yaw`` use NaN for "not controlled".
    """

    def __init__(self, n: int) -> None:
        self.kind = np.zeros(n, dtype=np.int8)
        self.attitude = np.zeros((n, 3))
        self.thrust = np.zeros(n)
        self.body_rates_flu = np.zeros((n, 3))
        self.position = np.full((n, 3), np.nan)
        self.velocity = np.full((n, 3), np.nan)
        self.acceleration = np.full((n, 3), np.nan)
        self.yaw = np.full(n, np.nan)
        self.climb_limit_mps = np.full(n, 3.0)
        self.descent_limit_mps = np.full(n, 1.5)

    def set_idle(self, row: int) -> None:
        """Zero thrust, level."""
        self.kind[row] = KIND_IDLE

    def set_attitude(self, row: int, euler_enu: np.ndarray, thrust: float) -> None:
        """Fly attitude ``euler_enu`` (roll, pitch, yaw) with normalized ``thrust``."""
        self.kind[row] = KIND_ATTITUDE
        self.attitude[row] = euler_enu
        self.thrust[row] = thrust

    def set_rates(self, row: int, body_rates_flu: np.ndarray, thrust: float, euler_now: np.ndarray) -> None:
        """Fly body rates (FLU, rad/s) with ``thrust``, starting from the attitude ``euler_now``."""
        if self.kind[row] != KIND_RATES:
            self.attitude[row] = euler_now
        self.kind[row] = KIND_RATES
        self.body_rates_flu[row] = body_rates_flu
        self.thrust[row] = thrust

    def set_position(
        self,
        row: int,
        position: Sequence[float],
        velocity: Sequence[float] = (math.nan,) * 3,
        acceleration: Sequence[float] = (math.nan,) * 3,
        yaw: float = math.nan,
        climb_limit_mps: float = 3.0,
        descent_limit_mps: float = 1.5,
    ) -> None:
        """Fly to ``position`` (NaN axes free) with feed-forward ``velocity``/``acceleration``."""
        self.kind[row] = KIND_POSITION
        self.position[row] = position
        self.velocity[row] = velocity
        self.acceleration[row] = acceleration
        self.yaw[row] = yaw
        self.climb_limit_mps[row] = climb_limit_mps
        self.descent_limit_mps[row] = descent_limit_mps


@dataclass(frozen=True)
class PositionGains:
    """PX4-named position-loop gains and limits of one vehicle (MPC_* parameters)."""

    xy_p: float = 0.95
    z_p: float = 1.0
    xy_vel_p: float = 1.8
    z_vel_p: float = 4.0
    xy_vel_max_mps: float = 12.0
    tilt_max_rad: float = math.radians(45.0)
    hover_thrust: float = 0.5

    @cached_property
    def position_gain_per_axis(self) -> np.ndarray:
        """(MPC_XY_P, MPC_XY_P, MPC_Z_P), 1/s, for the ENU axes."""
        return np.array([self.xy_p, self.xy_p, self.z_p])

    @cached_property
    def velocity_gain_per_axis(self) -> np.ndarray:
        """(MPC_XY_VEL_P, MPC_XY_VEL_P, MPC_Z_VEL_P), 1/s, for the ENU axes."""
        return np.array([self.xy_vel_p, self.xy_vel_p, self.z_vel_p])


def position_control(
    state: QuadState,
    rows: np.ndarray,
    setpoints: Setpoints,
    gains: PositionGains,
    params: QuadrotorParams,
    compiled: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Desired attitude ``(k, 3)`` and normalized thrust ``(k,)`` for the vehicles ``rows``.

    Velocity target v* = K_p (p_sp − p) + v_ff per axis (v_ff alone where the position is
    free; none where both are free), horizontal speed clipped to ``xy_vel_max_mps``, vertical
    to [−descent, climb] limits; acceleration μ = K_v (v* − v) + a_ff; then
    :func:`~ftf_offboard.laws.limit_acceleration` (tilt, thrust-to-weight 1/hover_thrust) and the
    map (23). A free yaw holds the current heading. ``compiled``: the same loop by its numba twin
    (:mod:`ftf_offboard.sim.position_kernel`; a few µs instead of about a hundred for a handful
    of vehicles, which a hovering vehicle's 100 Hz outer loop spends most of its time in).
    """
    positions = state.positions[rows]
    velocities = state.velocities[rows]
    position_sp = setpoints.position[rows]
    velocity_ff = setpoints.velocity[rows]
    acceleration_ff = setpoints.acceleration[rows]
    position_gain = gains.position_gain_per_axis
    velocity_gain = gains.velocity_gain_per_axis
    limits = ActuatorLimits(max_tilt_rad=gains.tilt_max_rad, max_accel_mps2=params.g / gains.hover_thrust)
    yaw_sp = setpoints.yaw[rows]
    yaw = np.where(np.isnan(yaw_sp), state.euler[rows, 2], yaw_sp)
    if compiled:
        from ftf_offboard.sim.position_kernel import position_control_compiled

        attitude, thrust_n = position_control_compiled(
            positions, velocities, position_sp, velocity_ff, acceleration_ff, setpoints.climb_limit_mps[rows],
            setpoints.descent_limit_mps[rows], yaw, position_gain, velocity_gain, gains.xy_vel_max_mps,
            limits.min_vertical_accel_mps2, limits.max_accel_mps2, limits.max_tilt_rad, params.mass, params.g)
        return attitude, thrust_n * gains.hover_thrust / (params.mass * params.g)
    position_free = np.isnan(position_sp)
    velocity_free = np.isnan(velocity_ff)
    velocity_target = np.where(position_free, 0.0, position_gain * (position_sp - positions))
    velocity_target += np.where(velocity_free, 0.0, velocity_ff)
    horizontal = np.hypot(velocity_target[:, 0], velocity_target[:, 1])
    scale = np.where(horizontal > gains.xy_vel_max_mps, gains.xy_vel_max_mps / np.maximum(horizontal, 1e-9), 1.0)
    velocity_target[:, :2] *= scale[:, None]
    velocity_target[:, 2] = np.clip(
        velocity_target[:, 2], -setpoints.descent_limit_mps[rows], setpoints.climb_limit_mps[rows]
    )
    controlled = ~(position_free & velocity_free)
    mu = np.where(controlled, velocity_gain * (velocity_target - velocities), 0.0)
    mu += np.where(np.isnan(acceleration_ff), 0.0, acceleration_ff)
    mu = limit_acceleration(mu, limits, params.g)
    thrust_n, roll, pitch = thrust_attitude(mu, yaw, params.mass, params.g)
    thrust = thrust_n * gains.hover_thrust / (params.mass * params.g)
    return np.stack([roll, pitch, yaw], axis=-1), thrust


@dataclass(frozen=True)
class AttitudeLoopGains:
    """The paper's attitude-loop constants for one vehicle (FTF_* parameters) and its torque limit."""

    attitude: AttitudeGains = AttitudeGains()
    observer: ObserverGains = ObserverGains()
    differentiator_tc_s: float = 0.01
    tau_max: float = 2.0
    rate_max_radps: tuple[float, float, float] = (math.radians(220.0), math.radians(220.0), math.radians(200.0))


class AttitudeLoop:
    """Differentiator (30) ×2, observer (24) and law (27) for every vehicle, one physics step at a time.

    Attributes:
        angles_desired: ``(n, 3)`` attitude setpoint Θ_d (ENU/FLU Euler, yaw continuous).
        filter_rate, filter_accel: states of the two cascaded filters (30).
        rate_estimate, disturbance_estimate: the observer's ω̂ and d̂' (24).
        tau: ``(n, 3)`` the last (limited) torque command.
    """

    def __init__(self, state: QuadState, params: QuadrotorParams, gains: Sequence[AttitudeLoopGains]) -> None:
        n = state.n
        self.params = params
        self.angles_desired = state.euler.copy()
        self.filter_rate = state.euler.copy()
        self.filter_accel = np.zeros((n, 3))
        self.rate_estimate = state.rates.copy()
        self.disturbance_estimate = np.zeros((n, 3))
        self.tau = np.zeros((n, 3))
        self._effectiveness = params.effectiveness()
        self.set_gains(gains)

    def set_gains(self, gains: Sequence[AttitudeLoopGains]) -> None:
        """Per-vehicle gains; vehicles sharing gains are computed together."""
        self._groups = group_rows(list(gains))
        self._single = len(self._groups) == 1
        self._tau_max = np.array([[g.tau_max] for g in gains])

    def set_desired(self, angles_desired: np.ndarray, yaw_now: np.ndarray) -> None:
        """New attitude setpoints; desired yaw is unwrapped next to the current yaw, so Θ_d is
        continuous for the differentiator and the law turns the short way."""
        desired = np.array(angles_desired, dtype=float)
        desired[:, 2] = yaw_now + wrap_angle(desired[:, 2] - yaw_now)
        self.angles_desired = desired

    def reset(self, rows: np.ndarray, state: QuadState) -> None:
        """Restart filters and observer of ``rows`` (boolean mask) at the current state: on the
        ground or with motors off nothing integrates, and liftoff starts without a kick."""
        self.filter_rate[rows] = self.angles_desired[rows]
        self.filter_accel[rows] = 0.0
        self.rate_estimate[rows] = state.rates[rows]
        self.disturbance_estimate[rows] = 0.0

    def step(self, state: QuadState, motors_on: np.ndarray, dt_s: float) -> np.ndarray:
        """One physics step of the loop: returns τ ``(n, 3)``, zero where motors are off."""
        if self._single:
            self._step_rows(state, None, self._groups[0][0], dt_s)  # type: ignore[arg-type]
        else:
            for key, rows in self._groups:
                self._step_rows(state, rows, key, dt_s)  # type: ignore[arg-type]
        tau = np.clip(self.tau, -self._tau_max, self._tau_max)
        tau[~motors_on] = 0.0
        self.tau = tau
        control_accel = self._effectiveness * tau
        if self._single:
            gains: AttitudeLoopGains = self._groups[0][0]  # type: ignore[assignment]
            self.rate_estimate, self.disturbance_estimate = observer_step(
                state.rates, self.rate_estimate, self.disturbance_estimate, control_accel, gains.observer, dt_s
            )
        else:
            for key, rows in self._groups:
                self.rate_estimate[rows], self.disturbance_estimate[rows] = observer_step(
                    state.rates[rows], self.rate_estimate[rows], self.disturbance_estimate[rows],
                    control_accel[rows], key.observer, dt_s,  # type: ignore[attr-defined]
                )
        return tau

    def _step_rows(self, state: QuadState, rows: np.ndarray | None, gains: AttitudeLoopGains, dt_s: float) -> None:
        select = slice(None) if rows is None else rows
        tc = gains.differentiator_tc_s
        filter_rate, rate_desired = differentiator_step(self.filter_rate[select], self.angles_desired[select], dt_s, tc)
        rate_max = np.asarray(gains.rate_max_radps)
        rate_desired = np.clip(rate_desired, -rate_max, rate_max)
        filter_accel, accel_desired = differentiator_step(self.filter_accel[select], rate_desired, dt_s, tc)
        authority = self._effectiveness * gains.tau_max
        accel_desired = np.clip(accel_desired, -authority, authority)
        self.filter_rate[select] = filter_rate
        self.filter_accel[select] = filter_accel
        inertia = np.atleast_2d(np.asarray(self.params.inertia, dtype=float))
        self.tau[select] = attitude_torque(
            state.euler[select], state.rates[select], self.angles_desired[select], rate_desired, accel_desired,
            self.disturbance_estimate[select], gains.attitude, inertia, self.params.arm_length,
            self.params.yaw_coefficient,
        )
