"""Figure 7: convergence time of the position loop against the initial error X(0), per scheme.

Theorem 1 is stated for followers with double-integrator dynamics p̈_i = μ_i, so the sweep runs
the law (10) on double integrators (no attitude loop, no limits): that isolates what the theorem
claims. Every X(0) of the sweep is flown at once: the graph is :meth:`Graph.repeated`, one copy of
the scenario's graph per X(0), each copy pinned like the original, so one vectorized run per
scheme gives every point.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ftf_offboard.laws import SCHEMES, ConsensusGains, Graph, check_scheme, consensus_acceleration
from ftf_offboard.metrics import convergence_time, formation_error_norms
from ftf_offboard.paper.closed_loop import ENGINES, Leader
from ftf_offboard.paper.compiled_loop import consensus_rows, graph_terms
from ftf_offboard.paper.kernel import double_integrator_steps
from ftf_offboard.paper.tables import leader_table


def initial_error_sum(initial_positions: ArrayLike, leader_position: ArrayLike) -> float:
    """The paper's X(0) = Σ_i (|x_i(0) − x_d(0)| + |y_i(0) − y_d(0)| + |z_i(0) − z_d(0)|), m."""
    displacement = np.asarray(initial_positions, dtype=float) - np.asarray(leader_position)
    return float(np.abs(displacement).sum())


def scaled_initial_positions(base_positions: ArrayLike, leader_position: ArrayLike,
                             initial_sum: float) -> np.ndarray:
    """``(n, 3)`` positions along the directions of ``base_positions`` from the leader, scaled
    so that their X(0) equals ``initial_sum`` m."""
    base = np.asarray(base_positions, dtype=float)
    leader = np.asarray(leader_position, dtype=float)
    return leader + (base - leader) * (initial_sum / initial_error_sum(base, leader))


def simulate_double_integrators(initial_positions: ArrayLike, graph: Graph, offsets: ArrayLike,
                                trajectory: Leader, gains: ConsensusGains, scheme: str,
                                duration_s: float, dt_s: float, settled_m: float = 0.0,
                                engine: str = "compiled") -> tuple[np.ndarray, np.ndarray]:
    """p̈_i = μ_i of (10), from rest, semi-implicit Euler with step ``dt_s`` s.

    Stops early once every ‖e_i‖ is below ``settled_m`` (> 0 to use it): with no disturbance
    the error of (10) only decays from there. Returns ``(times (K,), error_norms (K, n))``
    with ‖e_i‖ of (11) in m, K ≤ duration/dt + 1. ``engine`` ``"compiled"`` runs
    :func:`ftf_offboard.paper.kernel.double_integrator_steps` (the same numbers),
    ``"numpy"`` the reference loop below.
    """
    check_scheme(scheme)
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; valid: {', '.join(ENGINES)}")
    if not (dt_s > 0.0 and duration_s > 0.0):
        raise ValueError(f"dt_s and duration_s must be > 0, got {dt_s}, {duration_s}")
    positions = np.array(initial_positions, dtype=float)
    offsets_array = np.asarray(offsets, dtype=float)
    velocities = np.zeros_like(positions)
    steps = int(round(duration_s / dt_s))
    times = np.arange(steps + 1) * dt_s
    norms = np.empty((steps + 1, positions.shape[0]))
    if engine == "compiled":
        n = positions.shape[0]
        offset_mean = np.broadcast_to(np.add.reduce(offsets_array, axis=0) / n, (n, 3))
        count = double_integrator_steps(
            positions, velocities, dt_s, leader_table(trajectory, times),
            graph_terms(graph, offsets_array, offset_mean), consensus_rows(n, gains, scheme),
            settled_m, norms, (np.empty((n, 6)), np.empty((n, 6)),
                               np.empty((graph.edges_i.size, 6)), np.empty((n, 3))))
        return times[:count], norms[:count]
    for k, t in enumerate(times):
        leader_position, leader_velocity, leader_acceleration = trajectory.sample(float(t))
        norms[k] = formation_error_norms(positions, offsets_array, leader_position)
        if norms[k].max() < settled_m:
            return times[:k + 1], norms[:k + 1]
        mu = consensus_acceleration(positions, velocities, graph, offsets_array, leader_position,
                                    leader_velocity, leader_acceleration, gains, scheme)
        velocities = velocities + dt_s * mu
        positions = positions + dt_s * velocities
    return times, norms


SETTLED_FRACTION = 0.01
"""A sweep run stops once every error is below this fraction of the threshold (two decades)."""


@dataclass(frozen=True)
class SweepRow:
    """One X(0) of Figure 7: the convergence time (s, ``None`` if not within the run) per scheme."""

    initial_sum_m: float
    convergence_times_s: dict[str, float | None]


def convergence_sweep(base_positions: ArrayLike, graph: Graph, offsets: ArrayLike,
                      trajectory: Leader, gains: ConsensusGains, initial_sums: Sequence[float],
                      schemes: Sequence[str] = SCHEMES, threshold_m: float = 1e-3,
                      duration_s: float = 40.0, dt_s: float = 1e-3,
                      progress: Callable[[str], None] | None = None,
                      engine: str = "compiled") -> list[SweepRow]:
    """Figure 7's table: for each X(0) in ``initial_sums`` (m) and each scheme, the first time
    after which max_i ‖e_i‖ stays below ``threshold_m`` (on double integrators, from rest, with
    initial positions along the directions of ``base_positions`` from p_d(0)). Each run stops
    once all its errors are below ``SETTLED_FRACTION·threshold_m``. ``engine`` as
    :func:`simulate_double_integrators`."""
    leader_start = trajectory.sample(0.0)[0]
    count = len(initial_sums)
    positions = np.concatenate([scaled_initial_positions(base_positions, leader_start, total)
                                for total in initial_sums])
    union = graph.repeated(count)
    union_offsets = np.tile(np.asarray(offsets, dtype=float), (count, 1))
    times_by_scheme: dict[str, list[float | None]] = {}
    for scheme in schemes:
        if progress is not None:
            progress(scheme)
        times, norms = simulate_double_integrators(positions, union, union_offsets, trajectory,
                                                   gains, scheme, duration_s, dt_s,
                                                   settled_m=threshold_m * SETTLED_FRACTION,
                                                   engine=engine)
        worst = norms.reshape(len(times), count, graph.n).max(axis=2)
        times_by_scheme[scheme] = [convergence_time(times, worst[:, c], threshold_m)
                                   for c in range(count)]
    return [SweepRow(float(total), {scheme: times_by_scheme[scheme][c] for scheme in schemes})
            for c, total in enumerate(initial_sums)]
