"""Many pure closed-loop runs at once: gain sweeps, start-state sweeps, scheme comparisons.

Every :class:`Scenario` of a batch flies the same graph, formation, leader, limits, vehicle and
step; what differs (start state, gains of (10), (27), (24), scheme, observer on or off) becomes
per-vehicle rows of one compiled kernel call over the disjoint union of the runs' graphs
(:meth:`Graph.repeated`), so the cost per run is the kernel's per-vehicle cost, with no Python
per step or per run. Each result is the :class:`ClosedLoopResult` that
:func:`simulate_closed_loop` gives for that scenario alone (tests/test_paper_compiled.py).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from ftf_offboard.laws import (
    PAPER_TIME_CONSTANT_S,
    ActuatorLimits,
    AttitudeGains,
    ConsensusGains,
    Graph,
    ObserverGains,
    check_scheme,
)
from ftf_offboard.metrics import formation_error_norms
from ftf_offboard.model import QuadrotorParams, paper_disturbance
from ftf_offboard.paper.closed_loop import (
    ClosedLoopResult,
    Disturbance,
    Leader,
    check_timing,
    select_vehicles,
)
from ftf_offboard.paper.compiled_loop import (
    concatenate_rows,
    run_compiled,
    vehicle_rows,
)


@dataclass(frozen=True)
class Scenario:
    """One run of a batch: what may differ from the other runs.

    ``initial_positions`` ``(n, 3)`` m (level, still unless ``initial_velocities`` ``(n, 3)``
    m/s); ``consensus`` (``kp``, ``kd`` scalars or ``(n,)``), ``attitude``, ``observer`` gains;
    ``observer_on`` False runs (27) with d̂' = 0; ``scheme`` one of
    :data:`ftf_offboard.laws.SCHEMES`.
    """

    initial_positions: ArrayLike
    consensus: ConsensusGains = ConsensusGains()
    attitude: AttitudeGains = AttitudeGains()
    observer: ObserverGains = ObserverGains()
    observer_on: bool = True
    scheme: str = "fixed_time"
    initial_velocities: ArrayLike | None = None


def simulate_batch(
    scenarios: Sequence[Scenario],
    graph: Graph,
    offsets: ArrayLike,
    trajectory: Leader,
    limits: ActuatorLimits | None = ActuatorLimits(),
    *,
    params: QuadrotorParams = QuadrotorParams(),
    duration_s: float = 30.0,
    dt_s: float = 5e-4,
    control_period_s: float | None = None,
    disturbance: Disturbance | None = paper_disturbance,
    yaw: float = 0.0,
    differentiator_tc_s: float = PAPER_TIME_CONSTANT_S,
    record_every: int = 1,
    progress: Callable[[float], None] | None = None,
) -> list[ClosedLoopResult]:
    """Fly every scenario on ``graph`` (n vehicles, ``offsets`` ``(n, 3)`` m) in one compiled
    run; returns one :class:`ClosedLoopResult` per scenario, in order.

    Shared arguments as :func:`~ftf_offboard.paper.closed_loop.simulate_closed_loop`
    (``params`` with scalar or ``(n,)`` fields, ``yaw`` ψ_d rad, ``disturbance`` returning
    ``(3,)``). The runs are advanced together, so if one stops being finite the batch stops
    there: every result then ends at that time with ``diverged_at_s`` set. Raises ValueError on
    bad arguments, naming the scenario.
    """
    if not scenarios:
        raise ValueError("simulate_batch: no scenarios")
    steps, dt, period, every = check_timing(duration_s, dt_s, control_period_s, record_every)
    offsets_array = np.array(offsets, dtype=float).reshape(-1, 3)
    n = graph.n
    if offsets_array.shape[0] != n:
        raise ValueError(f"offsets has {offsets_array.shape[0]} vehicles, graph {n}")
    starts, speeds, rows = [], [], []
    for index, scenario in enumerate(scenarios):
        positions = np.array(scenario.initial_positions, dtype=float).reshape(-1, 3)
        if positions.shape[0] != n:
            raise ValueError(f"scenario {index}: initial_positions has {positions.shape[0]} "
                             f"vehicles, graph {n}")
        check_scheme(scenario.scheme)
        starts.append(positions)
        speeds.append(np.zeros((n, 3)) if scenario.initial_velocities is None
                      else np.array(scenario.initial_velocities, dtype=float).reshape(n, 3))
        rows.append(vehicle_rows(n, scenario.consensus, scenario.scheme, scenario.attitude,
                                 scenario.observer, scenario.observer_on, params, yaw))
    count = len(scenarios)
    tiled = np.tile(offsets_array, (count, 1))
    offset_mean = np.tile(np.add.reduce(offsets_array, axis=0) / n, (count * n, 1))
    series, times, leader_positions, diverged_at_s = run_compiled(
        np.concatenate(starts), np.concatenate(speeds), graph.repeated(count), tiled,
        offset_mean, trajectory, concatenate_rows(rows), limits, params.g, steps, dt, period,
        disturbance, differentiator_tc_s, every, progress)
    whole = ClosedLoopResult(times=times, leader_positions=leader_positions,
                             diverged_at_s=diverged_at_s,
                             error_norms=np.empty((times.size, count * n)), **series)
    runs = [select_vehicles(whole, np.arange(index * n, (index + 1) * n))
            for index in range(count)]
    return [replace(run, error_norms=formation_error_norms(run.positions, offsets_array,
                                                           leader_positions))
            for run in runs]
