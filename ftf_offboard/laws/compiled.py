"""Compiled (numba) twins of the laws, for kernels that advance many steps per call.

The numpy functions of :mod:`ftf_offboard.laws` stay the reference; each function here computes
the same equation with the same operations in the same order, one vehicle at a time, writing
into ``out`` arrays so that a kernel allocates nothing per step (tests/test_laws_compiled.py
holds each to its reference). Parameters come per vehicle (``(n,)`` or ``(n, k)`` rows), so one
call can hold many scenarios with different gains. Compiled once per machine (``cache=True``:
the machine code is stored beside this file, or in numba's user cache when that is read-only).

Everything is ``(n, 3)`` unless said otherwise; equation numbers are the paper's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi


@njit(cache=True)
def sig_value(x: float, a: float) -> float:
    """sig^a(x) = sign(x)|x|^a with sig^a(0) = 0 and NaN kept NaN, as :func:`laws.sig`."""
    if x == 0.0:
        return 0.0
    if a == 1.0:
        return x
    magnitude = abs(x)
    power = math.sqrt(magnitude) if a == 0.5 else magnitude ** a
    return math.copysign(power, x)


@njit(cache=True)
def sign_value(x: float) -> float:
    """np.sign for one float: −1, 0, 1, NaN for NaN."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x


@njit(cache=True)
def wrap_angle_value(angle: float) -> float:
    """Angle wrapped to (−π, π] as :func:`ftf_offboard.frames.wrap_angle`."""
    wrapped = angle - TWO_PI * np.rint(angle * (1.0 / TWO_PI))
    return wrapped + TWO_PI if wrapped <= -math.pi else wrapped


@njit(cache=True)
def consensus_into(out: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                   offsets: np.ndarray, offset_mean: np.ndarray, leader_position: np.ndarray,
                   leader_velocity: np.ndarray, leader_acceleration: np.ndarray,
                   edges_i: np.ndarray, edges_j: np.ndarray, weights: np.ndarray,
                   pins: np.ndarray, kp: np.ndarray, kd: np.ndarray, exponents: np.ndarray,
                   term_count: np.ndarray, own: np.ndarray, sums: np.ndarray,
                   edge_terms: np.ndarray) -> None:
    """μ of (10) into ``out``. ``offset_mean`` ``(n, 3)``: Δ̄ of each vehicle's formation;
    ``kp``, ``kd`` ``(n,)``; ``exponents`` ``(n, 2, 6)`` and ``term_count`` ``(n,)`` the sig
    terms of each vehicle's scheme (an edge uses its first end's); ``own``, ``sums`` ``(n, 6)``
    and ``edge_terms`` ``(E, 6)`` scratch. Same order of operations as
    :func:`laws.consensus_acceleration` (whose ``bincount`` adds each vehicle's edges as first
    end, then as second end)."""
    n = positions.shape[0]
    for i in range(n):
        for c in range(3):
            own[i, c] = positions[i, c] - leader_position[c] - offsets[i, c] + offset_mean[i, c]
            own[i, 3 + c] = velocities[i, c] - leader_velocity[c]
    sums[:, :] = 0.0
    for e in range(edges_i.size):
        i, j = edges_i[e], edges_j[e]
        for c in range(6):
            difference = own[i, c] - own[j, c]
            term = sig_value(difference, exponents[i, 0, c])
            for t in range(1, term_count[i]):
                term += sig_value(difference, exponents[i, t, c])
            edge_terms[e, c] = term * weights[e]
            sums[i, c] += edge_terms[e, c]
    for e in range(edges_i.size):
        j = edges_j[e]
        for c in range(6):
            sums[j, c] += -edge_terms[e, c]
    for i in range(n):
        for c in range(6):
            term = sig_value(own[i, c], exponents[i, 0, c])
            for t in range(1, term_count[i]):
                term += sig_value(own[i, c], exponents[i, t, c])
            sums[i, c] = sums[i, c] + pins[i] * term
        for c in range(3):
            out[i, c] = (-kp[i] * sums[i, c] - kd[i] * sums[i, 3 + c]) + leader_acceleration[c]


@njit(cache=True)
def _maximum(a: float, b: float) -> float:
    """np.maximum for floats (NaN wins)."""
    return a if (a >= b or math.isnan(a)) else b


@njit(cache=True)
def _minimum(a: float, b: float) -> float:
    """np.minimum for floats (NaN wins)."""
    return a if (a <= b or math.isnan(a)) else b


@njit(cache=True)
def limit_into(out: np.ndarray, mu: np.ndarray, min_vertical: float, max_accel: float,
               tan_max_tilt: float, g: float) -> None:
    """:func:`laws.limit_acceleration` into ``out``: f_z clipped, then the horizontal part
    scaled to min(f_z tan(tilt), sqrt(max² − f_z²)). Limits in m/s²."""
    for i in range(mu.shape[0]):
        vertical = _minimum(_maximum(mu[i, 2] + g, min_vertical), max_accel)
        east, north = mu[i, 0], mu[i, 1]
        norm = math.hypot(east, north)
        largest = _minimum(vertical * tan_max_tilt, math.sqrt(max_accel ** 2 - vertical ** 2))
        scale = largest / norm if norm > largest else 1.0
        out[i, 0] = east * scale
        out[i, 1] = north * scale
        out[i, 2] = vertical - g


@njit(cache=True)
def thrust_attitude_into(thrust: np.ndarray, attitude: np.ndarray, mu: np.ndarray,
                         sin_yaw: np.ndarray, cos_yaw: np.ndarray, mass: np.ndarray,
                         g: float) -> None:
    """The map (23) into ``thrust`` ``(n,)`` N and ``attitude[:, :2]`` (φ_d, θ_d) rad, as
    :func:`laws.thrust_attitude`; ``sin_yaw``, ``cos_yaw``, ``mass`` ``(n,)``."""
    tiny = np.finfo(np.float64).tiny
    for i in range(mu.shape[0]):
        east, north = mu[i, 0], mu[i, 1]
        vertical = mu[i, 2] + g
        specific = math.sqrt(east * east + north * north + vertical * vertical)
        lateral = east * sin_yaw[i] - north * cos_yaw[i]
        forward = east * cos_yaw[i] + north * sin_yaw[i]
        ratio = lateral / _maximum(specific, tiny)
        attitude[i, 0] = math.asin(_minimum(_maximum(ratio, -1.0), 1.0))
        attitude[i, 1] = math.atan2(forward, vertical)
        thrust[i] = mass[i] * specific


@njit(cache=True)
def differentiator_into(state: np.ndarray, derivative: np.ndarray, value: np.ndarray,
                        dt: float, tc: float) -> None:
    """(30) by backward Euler, as :func:`laws.differentiator_step`, ``state`` updated in place."""
    for i in range(value.shape[0]):
        for c in range(value.shape[1]):
            updated = (tc * state[i, c] + dt * value[i, c]) / (tc + dt)
            state[i, c] = updated
            derivative[i, c] = (value[i, c] - updated) / tc


@njit(cache=True)
def attitude_torque_into(out: np.ndarray, angles: np.ndarray, rates: np.ndarray,
                         angles_desired: np.ndarray, rates_desired: np.ndarray,
                         accel_desired: np.ndarray, disturbance_estimate: np.ndarray,
                         weights: np.ndarray, near_zero: np.ndarray, far_from_zero: np.ndarray,
                         effectiveness: np.ndarray) -> None:
    """τ of (27) into ``out``, as :func:`laws.attitude_torque`; ``weights``, ``near_zero``,
    ``far_from_zero`` ``(n, 6)`` (ap, ad; β1, β2; β1', β2' per column of [Θ_d − Θ, Θ̇_d − Θ̇]),
    ``effectiveness`` ``(n, 3)`` (l/J_1, l/J_2, c/J_3)."""
    for i in range(angles.shape[0]):
        for c in range(3):
            angle_error = wrap_angle_value(angles_desired[i, c] - angles[i, c])
            rate_error = rates_desired[i, c] - rates[i, c]
            angle_term = weights[i, c] * (sig_value(angle_error, near_zero[i, c])
                                          + sig_value(angle_error, far_from_zero[i, c]))
            rate_term = weights[i, 3 + c] * (sig_value(rate_error, near_zero[i, 3 + c])
                                             + sig_value(rate_error, far_from_zero[i, 3 + c]))
            out[i, c] = ((accel_desired[i, c] + angle_term + rate_term
                          - disturbance_estimate[i, c]) / effectiveness[i, c])


@njit(cache=True)
def observer_into(rate_estimate: np.ndarray, disturbance_estimate: np.ndarray,
                  rate: np.ndarray, control_accel: np.ndarray, gains: np.ndarray,
                  dt: float) -> None:
    """(24) by forward Euler, as :func:`laws.observer_step`, both estimates updated in place;
    ``gains`` ``(n, 4)``: ρ1, ρ2, ρ3, α of each vehicle."""
    for i in range(rate.shape[0]):
        rho1, rho2, rho3, alpha = gains[i, 0], gains[i, 1], gains[i, 2], gains[i, 3]
        for c in range(3):
            error = rate[i, c] - rate_estimate[i, c]
            d_rate = (control_accel[i, c] + disturbance_estimate[i, c]
                      + rho1 * sig_value(error, 0.5) + rho2 * sig_value(error, alpha))
            rate_estimate[i, c] = rate_estimate[i, c] + dt * d_rate
            disturbance_estimate[i, c] = disturbance_estimate[i, c] + dt * (rho3 * sign_value(error))


@njit(cache=True)
def model_step_into(positions: np.ndarray, velocities: np.ndarray, euler: np.ndarray,
                    rates: np.ndarray, thrust: np.ndarray, tau: np.ndarray,
                    disturbance: np.ndarray, mass: np.ndarray, effectiveness: np.ndarray,
                    inertia: np.ndarray, g: float, dt: float) -> None:
    """(2), (3) by semi-implicit Euler, as :func:`ftf_offboard.model.semi_implicit_euler_step`,
    the state updated in place; ``disturbance`` ``(1, 3)`` (every vehicle) or ``(n, 3)`` N·m,
    ``mass`` ``(n,)``, ``effectiveness`` and ``inertia`` ``(n, 3)``."""
    shared = disturbance.shape[0] == 1
    for i in range(positions.shape[0]):
        row = 0 if shared else i
        sin_roll, sin_pitch, sin_yaw = (math.sin(euler[i, 0]), math.sin(euler[i, 1]),
                                        math.sin(euler[i, 2]))
        cos_roll, cos_pitch, cos_yaw = (math.cos(euler[i, 0]), math.cos(euler[i, 1]),
                                        math.cos(euler[i, 2]))
        specific = thrust[i] / mass[i]
        tilt_part = cos_roll * sin_pitch
        acceleration_x = specific * (tilt_part * cos_yaw + sin_roll * sin_yaw)
        acceleration_y = specific * (tilt_part * sin_yaw - sin_roll * cos_yaw)
        acceleration_z = specific * cos_roll * cos_pitch - g
        velocities[i, 0] = velocities[i, 0] + dt * acceleration_x
        velocities[i, 1] = velocities[i, 1] + dt * acceleration_y
        velocities[i, 2] = velocities[i, 2] + dt * acceleration_z
        for c in range(3):
            angular = effectiveness[i, c] * tau[i, c] + disturbance[row, c] / inertia[i, c]
            rates[i, c] = rates[i, c] + dt * angular
            positions[i, c] = positions[i, c] + dt * velocities[i, c]
            euler[i, c] = euler[i, c] + dt * rates[i, c]
