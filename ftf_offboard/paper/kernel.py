"""Compiled kernels that advance the pure simulations many steps per call (numba, ``cache=True``).

:func:`closed_loop_steps` is the loop of :func:`ftf_offboard.paper.closed_loop.simulate_closed_loop`
step for step (same order: position loop at its ticks, differentiators (30), attitude law (27),
record, divergence check, observer (24), model (2), (3)), built from
:mod:`ftf_offboard.laws.compiled`; :func:`double_integrator_steps` is the loop of
:func:`ftf_offboard.paper.sweep.simulate_double_integrators`. Both read the leader and the
disturbance from tables sampled beforehand (:mod:`ftf_offboard.paper.tables`), keep their state
in arrays the caller owns (so a run can be advanced in chunks, e.g. for progress) and allocate
nothing per step. Per-vehicle parameters are rows, so one call can fly many scenarios at once.
The two kernels release the GIL, so independent runs can share cores from Python threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ftf_offboard.laws.compiled import (
    attitude_torque_into,
    consensus_into,
    differentiator_into,
    limit_into,
    model_step_into,
    observer_into,
    thrust_attitude_into,
)

DIVERGENCE_CHECK_STEPS = 50
"""The state is checked for non-finite values every this-many steps (the run then stops)."""


@njit(cache=True)
def position_command_into(mu: np.ndarray, mu_limited: np.ndarray, thrust: np.ndarray,
                          attitude: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                          leader: np.ndarray, graph_offsets: tuple, consensus: tuple,
                          limits: tuple, vehicle: tuple, scratch: tuple) -> None:
    """(10) → limits (unless ``limits[0]`` is False) → (23): the command held to the next tick.

    ``leader`` ``(3, 3)`` rows p_d, ṗ_d, p̈_d; ``graph_offsets`` (edges_i, edges_j, weights,
    pins, offsets, offset_mean); ``consensus`` (kp, kd, exponents, term_count); ``limits``
    (apply, min_vertical, max_accel, tan_max_tilt, g); ``vehicle`` (sin_yaw, cos_yaw, mass, …).
    """
    edges_i, edges_j, weights, pins, offsets, offset_mean = graph_offsets
    kp, kd, exponents, term_count = consensus
    apply, min_vertical, max_accel, tan_max_tilt, g = limits
    sin_yaw, cos_yaw, mass = vehicle[0], vehicle[1], vehicle[2]
    own, sums, edge_terms = scratch[0], scratch[1], scratch[2]
    consensus_into(mu, positions, velocities, offsets, offset_mean, leader[0], leader[1],
                   leader[2], edges_i, edges_j, weights, pins, kp, kd, exponents, term_count,
                   own, sums, edge_terms)
    if apply:
        limit_into(mu_limited, mu, min_vertical, max_accel, tan_max_tilt, g)
    else:
        mu_limited[:, :] = mu
    thrust_attitude_into(thrust, attitude, mu_limited, sin_yaw, cos_yaw, mass, g)


@njit(cache=True)
def _all_finite(positions: np.ndarray, rates: np.ndarray) -> bool:
    for i in range(positions.shape[0]):
        for c in range(3):
            if not (math.isfinite(positions[i, c]) and math.isfinite(rates[i, c])):
                return False
    return True


@njit(cache=True, nogil=True)
def closed_loop_steps(k_start: int, k_stop: int, steps: int, dt: float, period: float,
                      clock: np.ndarray, leader_table: np.ndarray,
                      disturbance_table: np.ndarray, graph_offsets: tuple, consensus: tuple,
                      limits: tuple, vehicle: tuple, state: tuple, command: tuple,
                      scratch: tuple, every: int, records: tuple) -> int:
    """Advance steps ``k_start`` … ``k_stop − 1`` of the closed loop; returns the next step,
    ``steps + 1`` once the run is over, or ``−(k + 1)`` if the state was not finite at step k.

    ``clock`` ``(2,)``: the next position-loop tick (s) and the record count. ``leader_table``
    ``(steps + 1, 3, 3)``; ``disturbance_table`` ``(steps + 1, m, 3)`` N·m, m = 1 (shared) or n.
    ``vehicle``: (sin_yaw, cos_yaw, mass, effectiveness, inertia, attitude weights, β near,
    β far, observer gains, observed, tc); ``state``: (positions, velocities, euler, rates,
    rate_estimate, disturbance_estimate, attitude_filter, rate_filter); ``command``: (mu,
    mu_limited, thrust, attitude); ``scratch``: (own, sums, edge_terms, rate_desired,
    accel_desired, tau, control_accel); ``records``: (times, positions, velocities, euler, rates, mu,
    mu_limited, thrust, attitude, disturbance_true, disturbance_estimate, leader_positions).
    """
    positions, velocities, euler, rates = state[0], state[1], state[2], state[3]
    rate_estimate, disturbance_estimate = state[4], state[5]
    attitude_filter, rate_filter = state[6], state[7]
    mu, mu_limited, thrust, attitude = command
    effectiveness, inertia = vehicle[3], vehicle[4]
    weights, near_zero, far_from_zero = vehicle[5], vehicle[6], vehicle[7]
    observer_gains, observed, tc = vehicle[8], vehicle[9], vehicle[10]
    mass, g = vehicle[2], limits[4]
    rate_desired, accel_desired = scratch[3], scratch[4]
    tau, control_accel = scratch[5], scratch[6]
    n = positions.shape[0]
    any_observed = False
    for i in range(n):
        any_observed = any_observed or observed[i]
    shared = disturbance_table.shape[1] == 1
    for k in range(k_start, k_stop):
        t = k * dt
        leader = leader_table[k]
        if t >= clock[0] - 1e-9 * dt:
            position_command_into(mu, mu_limited, thrust, attitude, positions, velocities,
                                  leader, graph_offsets, consensus, limits, vehicle, scratch)
            clock[0] += period
        differentiator_into(attitude_filter, rate_desired, attitude, dt, tc)
        differentiator_into(rate_filter, accel_desired, rate_desired, dt, tc)
        attitude_torque_into(tau, euler, rates, attitude, rate_desired, accel_desired,
                             disturbance_estimate, weights, near_zero, far_from_zero,
                             effectiveness)
        if k % every == 0 or k == steps:
            r = int(clock[1])
            records[0][r] = t
            records[1][r] = positions
            records[2][r] = velocities
            records[3][r] = euler
            records[4][r] = rates
            records[5][r] = mu
            records[6][r] = mu_limited
            records[7][r] = thrust
            records[8][r] = attitude
            for i in range(n):
                row = 0 if shared else i
                for c in range(3):
                    records[9][r, i, c] = disturbance_table[k, row, c] / inertia[i, c]
            records[10][r] = disturbance_estimate
            records[11][r] = leader[0]
            clock[1] += 1.0
        if k % DIVERGENCE_CHECK_STEPS == 0 and not _all_finite(positions, rates):
            return -(k + 1)
        if k == steps:
            return steps + 1
        if any_observed:
            for i in range(n):
                for c in range(3):
                    control_accel[i, c] = effectiveness[i, c] * tau[i, c]
            observer_into(rate_estimate, disturbance_estimate, rates, control_accel,
                          observer_gains, dt)
            for i in range(n):
                if not observed[i]:
                    disturbance_estimate[i, :] = 0.0
        model_step_into(positions, velocities, euler, rates, thrust, tau, disturbance_table[k],
                        mass, effectiveness, inertia, g, dt)
    return k_stop


@njit(cache=True, nogil=True)
def double_integrator_steps(positions: np.ndarray, velocities: np.ndarray, dt: float,
                            leader_table: np.ndarray, graph_offsets: tuple, consensus: tuple,
                            settled_m: float, norms: np.ndarray, scratch: tuple) -> int:
    """p̈_i = μ_i of (10) from the given state, one step per row of ``leader_table``
    ``(K, 3, 3)``; ‖e_i‖ of (11) into ``norms`` ``(K, n)`` before each step. Stops once every
    ‖e_i‖ < ``settled_m``; returns the number of rows of ``norms`` filled."""
    n = positions.shape[0]
    offsets, offset_mean = graph_offsets[4], graph_offsets[5]
    edges_i, edges_j, weights, pins = (graph_offsets[0], graph_offsets[1], graph_offsets[2],
                                       graph_offsets[3])
    kp, kd, exponents, term_count = consensus
    own, sums, edge_terms, mu = scratch[0], scratch[1], scratch[2], scratch[3]
    for k in range(leader_table.shape[0]):
        leader = leader_table[k]
        largest = -np.inf
        for i in range(n):
            total = 0.0
            for c in range(3):
                error = positions[i, c] - leader[0, c] - offsets[i, c] + offset_mean[i, c]
                total += error * error
            norms[k, i] = math.sqrt(total)
            if not norms[k, i] <= largest:
                largest = norms[k, i]
        if largest < settled_m:
            return k + 1
        consensus_into(mu, positions, velocities, offsets, offset_mean, leader[0], leader[1],
                       leader[2], edges_i, edges_j, weights, pins, kp, kd, exponents,
                       term_count, own, sums, edge_terms)
        for i in range(n):
            for c in range(3):
                velocities[i, c] = velocities[i, c] + dt * mu[i, c]
                positions[i, c] = positions[i, c] + dt * velocities[i, c]
    return leader_table.shape[0]
