"""The closed loop of :func:`~ftf_offboard.paper.closed_loop.simulate_closed_loop` on the compiled
kernel: parameters laid out one row per vehicle, state arrays, records, and the run.

:func:`vehicle_rows` turns gains and parameters into rows; rows of several scenarios concatenate
(:func:`concatenate_rows`), which is how :mod:`ftf_offboard.paper.batch` flies many scenarios
in one kernel call. :func:`run_compiled` is the simulation itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from ftf_offboard.laws import (
    ActuatorLimits,
    AttitudeGains,
    ConsensusGains,
    Graph,
    ObserverGains,
    check_scheme,
)
from ftf_offboard.paper.kernel import closed_loop_steps, position_command_into
from ftf_offboard.paper.tables import disturbance_table, leader_table

RECORDED_VECTORS = ("positions", "velocities", "euler", "rates", "mu", "mu_limited", "thrust",
                    "attitude_desired", "disturbance_true", "disturbance_estimate")
"""Per-vehicle series of a :class:`~ftf_offboard.paper.closed_loop.ClosedLoopResult`, in the
order the kernel writes them."""


@dataclass(frozen=True)
class VehicleRows:
    """Every per-vehicle parameter of the cascade, one row per vehicle (n rows).

    ``kp``, ``kd`` (10); ``exponents`` ``(n, 2, 6)`` and ``term_count`` ``(n,)``: the sig terms
    of each vehicle's scheme over the columns of [e, ė]; ``attitude_weights``, ``beta_near``,
    ``beta_far`` ``(n, 6)`` of (27); ``observer_gains`` ``(n, 4)`` ρ1, ρ2, ρ3, α of (24);
    ``observed`` ``(n,)`` bool; ``mass`` kg ``(n,)``; ``effectiveness`` (l/J_1, l/J_2, c/J_3) and
    ``inertia`` kg·m² ``(n, 3)``; ``yaw`` ψ_d rad ``(n,)``.
    """

    kp: np.ndarray
    kd: np.ndarray
    exponents: np.ndarray
    term_count: np.ndarray
    attitude_weights: np.ndarray
    beta_near: np.ndarray
    beta_far: np.ndarray
    observer_gains: np.ndarray
    observed: np.ndarray
    mass: np.ndarray
    effectiveness: np.ndarray
    inertia: np.ndarray
    yaw: np.ndarray


def scheme_exponents(gains: ConsensusGains, scheme: str) -> tuple[np.ndarray, int]:
    """``(2, 6)`` exponents and the number of sig terms (10) sums for ``scheme``, as
    :func:`ftf_offboard.laws.consensus_acceleration` applies them."""
    near, far = gains.column_exponents
    ones = np.ones(6)
    if check_scheme(scheme) == "fixed_time":
        return np.stack([near, far]), 2
    if scheme == "finite_time":
        return np.stack([near, ones]), 1
    return np.stack([ones, ones]), 2


def consensus_rows(n: int, gains: ConsensusGains, scheme: str
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(kp ``(n,)``, kd ``(n,)``, exponents ``(n, 2, 6)``, term_count ``(n,)``): the law (10)
    of ``n`` vehicles flying ``gains`` and ``scheme``, as the kernels take it."""
    exponents, term_count = scheme_exponents(gains, scheme)
    return (np.broadcast_to(np.asarray(gains.kp, dtype=float), (n,)).copy(),
            np.broadcast_to(np.asarray(gains.kd, dtype=float), (n,)).copy(),
            np.broadcast_to(exponents, (n, 2, 6)).copy(), np.full(n, term_count, dtype=np.int64))


def graph_terms(graph: Graph, offsets: np.ndarray, offset_mean: np.ndarray) -> tuple:
    """(edges_i, edges_j, weights, pins, offsets, offset_mean) as the kernels take them."""
    return (graph.edges_i.astype(np.int64), graph.edges_j.astype(np.int64),
            np.ascontiguousarray(graph.weights), np.ascontiguousarray(graph.pins),
            np.ascontiguousarray(offsets), np.ascontiguousarray(offset_mean))


def vehicle_rows(n: int, gains: ConsensusGains, scheme: str, attitude: AttitudeGains,
                 observer: ObserverGains, observed: object, params: object,
                 yaw: object) -> VehicleRows:
    """The rows of ``n`` vehicles flying one scenario: gains (``kp``, ``kd`` scalar or
    ``(n,)``), ``observed`` bool or ``(n,)``, ``params`` a QuadrotorParams, ``yaw`` rad."""
    kp, kd, exponents, term_count = consensus_rows(n, gains, scheme)
    weights, near, far = attitude.column_terms
    return VehicleRows(
        kp=kp, kd=kd, exponents=exponents, term_count=term_count,
        attitude_weights=np.broadcast_to(weights, (n, 6)).copy(),
        beta_near=np.broadcast_to(near, (n, 6)).copy(),
        beta_far=np.broadcast_to(far, (n, 6)).copy(),
        observer_gains=np.tile([observer.rho1, observer.rho2, observer.rho3, observer.alpha],
                               (n, 1)),
        observed=np.broadcast_to(np.asarray(observed, dtype=bool), (n,)).copy(),
        mass=np.broadcast_to(np.asarray(params.mass, dtype=float), (n,)).copy(),  # type: ignore[attr-defined]
        effectiveness=np.broadcast_to(params.effectiveness(), (n, 3)).copy(),  # type: ignore[attr-defined]
        inertia=np.broadcast_to(params.inertia_array, (n, 3)).copy(),  # type: ignore[attr-defined]
        yaw=np.broadcast_to(np.asarray(yaw, dtype=float), (n,)).copy())


def concatenate_rows(rows: list[VehicleRows]) -> VehicleRows:
    """The rows of several scenarios, vehicle after vehicle."""
    return VehicleRows(**{f.name: np.concatenate([getattr(r, f.name) for r in rows])
                          for f in fields(VehicleRows)})


def run_compiled(initial_positions: np.ndarray, initial_velocities: np.ndarray, graph: Graph,
                 offsets: np.ndarray, offset_mean: np.ndarray, trajectory: object,
                 rows: VehicleRows, limits: ActuatorLimits | None, g: float, steps: int,
                 dt: float, period: float, disturbance: Callable[[float], np.ndarray] | None,
                 differentiator_tc_s: float, every: int,
                 progress: Callable[[float], None] | None = None
                 ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, float | None]:
    """Fly ``steps`` steps of ``dt`` s; returns the recorded series (by name, ``(K, n, …)``),
    the times ``(K,)``, the leader positions ``(K, 3)`` and the divergence time (s or None).

    ``offset_mean`` ``(n, 3)``: Δ̄ of each vehicle's own formation. Arguments otherwise as
    :func:`~ftf_offboard.paper.closed_loop.simulate_closed_loop` (already checked there).
    """
    n = initial_positions.shape[0]
    times = np.arange(steps + 1) * dt
    leaders = leader_table(trajectory, times)
    torques = disturbance_table(disturbance, times, n)
    graph_offsets = graph_terms(graph, offsets, offset_mean)
    consensus = (rows.kp, rows.kd, rows.exponents, rows.term_count)
    limit_terms = ((False, 1.0, 2.0, 1.0, g) if limits is None else
                   (True, limits.min_vertical_accel_mps2, limits.max_accel_mps2,
                    math.tan(limits.max_tilt_rad), g))
    vehicle = (np.sin(rows.yaw), np.cos(rows.yaw), rows.mass, rows.effectiveness, rows.inertia,
               rows.attitude_weights, rows.beta_near, rows.beta_far, rows.observer_gains,
               rows.observed, float(differentiator_tc_s))
    euler = np.zeros((n, 3))
    euler[:, 2] = rows.yaw
    rates = np.zeros((n, 3))
    state = (initial_positions.copy(), initial_velocities.copy(), euler, rates, rates.copy(),
             np.zeros((n, 3)), np.empty((n, 3)), np.zeros((n, 3)))
    command = (np.empty((n, 3)), np.empty((n, 3)), np.empty(n), np.empty((n, 3)))
    command[3][:, 2] = rows.yaw
    scratch = (np.empty((n, 6)), np.empty((n, 6)), np.empty((graph.edges_i.size, 6)),
               *(np.empty((n, 3)) for _ in range(4)))
    position_command_into(*command, state[0], state[1], leaders[0], graph_offsets, consensus,
                          limit_terms, vehicle, scratch)
    state[6][:] = command[3]
    samples = steps // every + 2
    records = (np.empty(samples), *(np.empty((samples, n)) if name == "thrust"
                                    else np.empty((samples, n, 3)) for name in RECORDED_VECTORS),
               np.empty((samples, 3)))
    clock = np.array([period, 0.0])
    chunks = 10 if progress is not None else 1
    k = 0
    diverged_at_s = None
    for chunk in range(1, chunks + 1):
        stop = int(steps * chunk / chunks) + (1 if chunk == chunks else 0)
        k = closed_loop_steps(k, stop, steps, dt, period, clock, leaders, torques, graph_offsets,
                              consensus, limit_terms, vehicle, state, command, scratch, every,
                              records)
        if k < 0:
            diverged_at_s = (-k - 1) * dt
            break
        if progress is not None and chunk < chunks:
            progress(stop / steps)
    if progress is not None and diverged_at_s is None:
        progress(1.0)
    count = int(clock[1])
    series = {name: records[1 + index][:count] for index, name in enumerate(RECORDED_VECTORS)}
    return series, records[0][:count], records[-1][:count], diverged_at_s
