"""The ``px4`` personality's physics steps compiled: many steps of every vehicle in one call.

:func:`advance_px4` does exactly what :meth:`Fleet._physics_step_px4
<ftf_offboard.sim.fleet.Fleet>` does once per physics step — PX4's attitude P, rate PID and
allocation on each IMU sample (:mod:`ftf_offboard.sim.px4_inner`), SIH's motor lag, motor
forces and rigid body (:mod:`ftf_offboard.sim.sih`), the paper's disturbances, the ground contact
(:mod:`ftf_offboard.sim.physics`) and the integrator reset of resting vehicles — for ``steps``
consecutive steps, as scalar loops that numba compiles. The numpy functions stay the reference:
``tests/sim/test_px4_kernel.py`` flies both and compares every state array.

The kernel is compiled on first use (and cached on disk by numba); :data:`AVAILABLE` is False
when numba is not installed, and the fleet then steps with numpy.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ftf_offboard.sim.px4_inner import _ALLOCATION_FLU, INTEGRAL_FADE_RADPS
from ftf_offboard.sim.sih import _MOMENT_SIGNS_FLU, BODY_RATE_LIMIT_RADPS

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; the numpy path is the fallback
    numba = None

AVAILABLE = numba is not None
"""True when numba is importable and the compiled steps can be used."""

_CONTROL_EPSILON_S = 1e-9
"""An IMU sample falls due when the time to the next one is below this (as in ``Px4InnerLoop.step``)."""


def compile_kernel(function: Any) -> Any:
    """``function`` compiled by numba (cached on disk, no fast-math: the numpy reference's
    rounding), or ``function`` itself when numba is not installed."""
    return numba.njit(cache=True, fastmath=False, nogil=True)(function) if AVAILABLE else function


@compile_kernel
def _quaternion_multiply(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    out[0] = aw * bw - ax * bx - ay * by - az * bz
    out[1] = aw * bx + ax * bw + ay * bz - az * by
    out[2] = aw * by - ax * bz + ay * bw + az * bx
    out[3] = aw * bz + ax * by - ay * bx + az * bw


@compile_kernel
def _quaternion_from_euler(roll: float, pitch: float, yaw: float, out: np.ndarray) -> None:
    cr, cp, cy = math.cos(0.5 * roll), math.cos(0.5 * pitch), math.cos(0.5 * yaw)
    sr, sp, sy = math.sin(0.5 * roll), math.sin(0.5 * pitch), math.sin(0.5 * yaw)
    out[0] = cr * cp * cy + sr * sp * sy
    out[1] = sr * cp * cy - cr * sp * sy
    out[2] = cr * sp * cy + sr * cp * sy
    out[3] = cr * cp * sy - sr * sp * cy


@compile_kernel
def _clip(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


@compile_kernel
def _low_pass_factor(cutoff_hz: float, dt_s: float) -> float:
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


@compile_kernel
def _attitude_rate_setpoint(euler: np.ndarray, desired: np.ndarray, gain_p: np.ndarray, yaw_weight: float,
                            rate_max: np.ndarray, out: np.ndarray) -> None:
    """``px4_inner.attitude_rate_setpoint`` for one vehicle."""
    q = np.empty(4)
    q_d = np.empty(4)
    _quaternion_from_euler(euler[0], euler[1], euler[2], q)
    _quaternion_from_euler(desired[0], desired[1], desired[2], q_d)
    zx, zy, zz = 2.0 * (q[0] * q[2] + q[1] * q[3]), 2.0 * (q[2] * q[3] - q[0] * q[1]), (
        q[0] * q[0] - q[1] * q[1] - q[2] * q[2] + q[3] * q[3])
    dx, dy, dz = 2.0 * (q_d[0] * q_d[2] + q_d[1] * q_d[3]), 2.0 * (q_d[2] * q_d[3] - q_d[0] * q_d[1]), (
        q_d[0] * q_d[0] - q_d[1] * q_d[1] - q_d[2] * q_d[2] + q_d[3] * q_d[3])
    reduced = np.empty(4)
    reduced[0] = 1.0 + (zx * dx + zy * dy + zz * dz)
    reduced[1] = zy * dz - zz * dy
    reduced[2] = zz * dx - zx * dz
    reduced[3] = zx * dy - zy * dx
    norm = math.sqrt(reduced[0] ** 2 + reduced[1] ** 2 + reduced[2] ** 2 + reduced[3] ** 2)
    for k in range(4):
        reduced[k] = reduced[k] / max(norm, 1e-9) if norm > 1e-9 else 0.0
    q_reduced = np.empty(4)
    if reduced[0] == 0.0 or max(abs(reduced[1]), abs(reduced[2])) > 1.0 - 1e-5:
        q_reduced[:] = q_d
    else:
        _quaternion_multiply(reduced, q, q_reduced)
    conjugate = np.empty(4)
    conjugate[0], conjugate[1], conjugate[2], conjugate[3] = q_reduced[0], -q_reduced[1], -q_reduced[2], -q_reduced[3]
    mix = np.empty(4)
    _quaternion_multiply(conjugate, q_d, mix)
    if mix[0] < 0.0:
        for k in range(4):
            mix[k] = -mix[k]
    weight = _clip(yaw_weight, 0.0, 1.0)
    yaw_part = np.zeros(4)
    yaw_part[0] = math.cos(weight * math.acos(_clip(mix[0], -1.0, 1.0)))
    yaw_part[3] = math.sin(weight * math.asin(_clip(mix[3], -1.0, 1.0)))
    target = np.empty(4)
    _quaternion_multiply(q_reduced, yaw_part, target)
    conjugate[0], conjugate[1], conjugate[2], conjugate[3] = q[0], -q[1], -q[2], -q[3]
    error = np.empty(4)
    _quaternion_multiply(conjugate, target, error)
    sign = -1.0 if error[0] < 0.0 else 1.0
    yaw_gain = gain_p[2] / max(weight, 1e-4) if weight > 1e-4 else gain_p[2]
    out[0] = _clip(2.0 * sign * error[1] * gain_p[0], -rate_max[0], rate_max[0])
    out[1] = _clip(2.0 * sign * error[2] * gain_p[1], -rate_max[1], rate_max[1])
    out[2] = _clip(2.0 * sign * error[3] * yaw_gain, -rate_max[2], rate_max[2])


@compile_kernel
def _allocate(torque: np.ndarray, thrust: float, allocation: np.ndarray, out: np.ndarray) -> None:
    """``px4_inner.allocate`` for one vehicle."""
    roll_pitch = np.empty(4)
    for j in range(4):
        roll_pitch[j] = torque[0] * allocation[0, j] + torque[1] * allocation[1, j]
    span = roll_pitch.max() - roll_pitch.min()
    scale = min(1.0, 1.0 / max(span, 1e-9))
    for j in range(4):
        roll_pitch[j] *= scale
    base = _clip(thrust, 0.0, 1.0)
    base = base - max(0.0, (base + roll_pitch.max()) - 1.0)
    low = base + roll_pitch.min()
    shrink = _clip(base / max(base - low, 1e-9) if low < 0.0 else 1.0, 0.0, 1.0)
    room = math.inf
    for j in range(4):
        out[j] = base + shrink * roll_pitch[j]
    for j in range(4):
        yaw = torque[2] * allocation[2, j]
        if yaw > 0.0:
            room = min(room, (1.0 - out[j]) / yaw)
        elif yaw < 0.0:
            room = min(room, out[j] / -yaw)
    yaw_scale = _clip(room, 0.0, 1.0)
    for j in range(4):
        out[j] = _clip(out[j] + yaw_scale * torque[2] * allocation[2, j], 0.0, 1.0)


@compile_kernel
def _advance_px4(
    steps: int, now_us: int, step_us: int, control_period_s: float, until_control_s: float, g: float,
    positions: np.ndarray, velocities: np.ndarray, euler: np.ndarray, rates: np.ndarray, in_contact: np.ndarray,
    ground_z: np.ndarray, disturbance_scale: np.ndarray,
    angles_desired: np.ndarray, rates_override: np.ndarray, rate_setpoint: np.ndarray, rate_filtered: np.ndarray,
    accel_filtered: np.ndarray, integral: np.ndarray, torque: np.ndarray, motors: np.ndarray, commands: np.ndarray,
    pending: np.ndarray, thrust_command: np.ndarray, motors_on: np.ndarray,
    attitude_p: np.ndarray, yaw_weight: np.ndarray, rate_p: np.ndarray, rate_i: np.ndarray, rate_d: np.ndarray,
    integral_limit: np.ndarray, rate_max: np.ndarray, gyro_cutoff: np.ndarray, derivative_cutoff: np.ndarray,
    yaw_cutoff: np.ndarray,
    mass: np.ndarray, inertia: np.ndarray, thrust_max: np.ndarray, moment_per_command: np.ndarray, drag: np.ndarray,
    angular_damping: np.ndarray, motor_tau: np.ndarray,
    allocation: np.ndarray, moment_signs: np.ndarray, fade_radps: float, rate_limit: float, epsilon_s: float,
) -> float:
    n = positions.shape[0]
    dt_s = step_us / 1_000_000.0
    rate_sp = np.empty(3)
    new_torque = np.empty(3)
    for k in range(steps):
        t_s = (now_us + k * step_us) / 1_000_000.0
        d_roll = 0.003 * math.sin(0.8 * t_s + 5.0)
        d_pitch = 0.002 * math.cos(1.5 * t_s + 3.0)
        d_yaw = 0.005 * math.sin(0.5 * t_s + 2.0)
        until_control_s -= dt_s
        control = until_control_s <= epsilon_s
        if control:
            until_control_s += control_period_s
        period = control_period_s
        for i in range(n):
            if control:
                for j in range(4):
                    commands[i, j] = pending[i, j]
                _attitude_rate_setpoint(euler[i], angles_desired[i], attitude_p[i], yaw_weight[i], rate_max[i],
                                        rate_sp)
                gyro_alpha = _low_pass_factor(gyro_cutoff[i], period)
                derivative_alpha = _low_pass_factor(derivative_cutoff[i], period)
                for a in range(3):
                    if math.isfinite(rates_override[i, a]):
                        rate_sp[a] = rates_override[i, a]
                    rate_setpoint[i, a] = rate_sp[a]
                    previous = rate_filtered[i, a]
                    filtered = previous + gyro_alpha * (rates[i, a] - previous)
                    rate_filtered[i, a] = filtered
                    derivative = (filtered - previous) / period
                    accel_filtered[i, a] += derivative_alpha * (derivative - accel_filtered[i, a])
                    error = rate_sp[a] - filtered
                    new_torque[a] = rate_p[i, a] * error + integral[i, a] - rate_d[i, a] * accel_filtered[i, a]
                    fade = max(0.0, 1.0 - (error / fade_radps) ** 2)
                    integral[i, a] = _clip(integral[i, a] + fade * rate_i[i, a] * error * period,
                                           -integral_limit[i, a], integral_limit[i, a])
                yaw_alpha = _low_pass_factor(yaw_cutoff[i], period)
                new_torque[2] = torque[i, 2] + yaw_alpha * (new_torque[2] - torque[i, 2])
                for a in range(3):
                    torque[i, a] = _clip(new_torque[a], -1.0, 1.0)
                _allocate(torque[i], thrust_command[i], allocation, pending[i])
            thrust = 0.0
            m_roll = 0.0
            m_pitch = 0.0
            m_yaw = 0.0
            lag = dt_s / motor_tau[i]
            for j in range(4):
                if not motors_on[i]:
                    commands[i, j] = 0.0
                motors[i, j] = motors[i, j] + lag * (commands[i, j] - motors[i, j])
                thrust += motors[i, j]
                m_roll += motors[i, j] * moment_signs[j, 0]
                m_pitch += motors[i, j] * moment_signs[j, 1]
                m_yaw += motors[i, j] * moment_signs[j, 2]
            thrust *= thrust_max[i]
            p, q, r = rates[i, 0], rates[i, 1], rates[i, 2]
            ixx, iyy, izz = inertia[i, 0], inertia[i, 1], inertia[i, 2]
            damping = angular_damping[i]
            moment_x = moment_per_command[i, 0] * m_roll + d_roll * disturbance_scale[i, 0] - damping * p - (
                (izz - iyy) * q * r)
            moment_y = moment_per_command[i, 1] * m_pitch + d_pitch * disturbance_scale[i, 1] - damping * q - (
                (ixx - izz) * r * p)
            moment_z = moment_per_command[i, 2] * m_yaw + d_yaw * disturbance_scale[i, 2] - damping * r - (
                (iyy - ixx) * p * q)
            p = _clip(p + dt_s * moment_x / ixx, -rate_limit, rate_limit)
            q = _clip(q + dt_s * moment_y / iyy, -rate_limit, rate_limit)
            r = _clip(r + dt_s * moment_z / izz, -rate_limit, rate_limit)
            roll, pitch, yaw = euler[i, 0], euler[i, 1], euler[i, 2]
            sin_roll, cos_roll = math.sin(roll), math.cos(roll)
            sin_pitch, cos_pitch = math.sin(pitch), math.cos(pitch)
            sin_yaw, cos_yaw = math.sin(yaw), math.cos(yaw)
            specific = thrust / mass[i]
            tilt = cos_roll * sin_pitch
            drag_per_mass = drag[i] / mass[i]
            vx = velocities[i, 0] + dt_s * (specific * (tilt * cos_yaw + sin_roll * sin_yaw)
                                            - drag_per_mass * velocities[i, 0])
            vy = velocities[i, 1] + dt_s * (specific * (tilt * sin_yaw - sin_roll * cos_yaw)
                                            - drag_per_mass * velocities[i, 1])
            vz = velocities[i, 2] + dt_s * (specific * cos_roll * cos_pitch - g - drag_per_mass * velocities[i, 2])
            turn = q * sin_roll + r * cos_roll
            euler[i, 0] = roll + dt_s * (p + turn * math.tan(pitch))
            euler[i, 1] = pitch + dt_s * (q * cos_roll - r * sin_roll)
            euler[i, 2] = yaw + dt_s * (turn / cos_pitch)
            positions[i, 0] += dt_s * vx
            positions[i, 1] += dt_s * vy
            positions[i, 2] += dt_s * vz
            below = positions[i, 2] <= ground_z[i]
            if below:
                positions[i, 2] = ground_z[i]
                vx = vy = vz = 0.0
                euler[i, 0] = 0.0
                euler[i, 1] = 0.0
                p = q = r = 0.0
            velocities[i, 0], velocities[i, 1], velocities[i, 2] = vx, vy, vz
            rates[i, 0], rates[i, 1], rates[i, 2] = p, q, r
            in_contact[i] = below
            if below or not motors_on[i]:
                for a in range(3):
                    integral[i, a] = 0.0
                    torque[i, a] = 0.0
                    accel_filtered[i, a] = 0.0
    return until_control_s


def advance_px4(fleet: Any, steps: int) -> None:
    """Advance ``fleet`` (a :class:`~ftf_offboard.sim.fleet.Fleet` flying ``px4``) by ``steps``
    physics steps from its clock's now, in place; the clock itself is not moved."""
    loop, dynamics, airframe = fleet.px4_loop, fleet.dynamics, fleet._airframe
    state = dynamics.state
    if loop.commands is loop._pending:
        loop.commands = loop.commands.copy()
    loop._until_control_s = _advance_px4(
        steps, fleet.clock.now_us, fleet.clock.step_us, loop._control_period_s, loop._until_control_s,
        fleet.model.g, state.positions, state.velocities, state.euler, state.rates, dynamics.in_contact,
        dynamics.ground_z_m, dynamics.disturbance_scale, loop.angles_desired, loop.rates_override,
        loop.rate_setpoint, loop.rate_filtered, loop.accel_filtered, loop.integral, loop.torque, loop.motors,
        loop.commands, loop._pending, fleet.thrust_command, fleet.motors_on, loop._attitude_p, loop._yaw_weight,
        loop._rate_p, loop._rate_i, loop._rate_d, loop._integral_limit, loop._rate_max, loop._gyro_cutoff_hz[:, 0],
        loop._derivative_cutoff_hz[:, 0], loop._yaw_cutoff_hz, airframe.mass_kg, airframe.inertia_kgm2, airframe.thrust_max_n,
        airframe.moment_per_command_frd, airframe.drag_nspm, airframe.angular_damping_nmsprad, airframe.motor_tau_s,
        _ALLOCATION_FLU, _MOMENT_SIGNS_FLU, INTEGRAL_FADE_RADPS, BODY_RATE_LIMIT_RADPS, _CONTROL_EPSILON_S,
    )
