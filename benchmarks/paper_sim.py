"""Benchmark of the pure simulation and of each law: prints a table, compares with a baseline.

    OPENBLAS_NUM_THREADS=1 python benchmarks/paper_sim.py [--quick]

Rows: the Section 4 closed loop (wall time, steps per second), the same cascade on 100 and 1000
vehicles (ring graph, one pinned), and the per-call cost of each law at n = 3, 100, 1000. The
"× baseline" column divides by the cost of one numpy ufunc call on a (3, 3) array measured in the
same process, so runs on machines of different speed (or under different load) can be compared.
Timings are the best of a few repeats.
"""

from __future__ import annotations

import argparse
import os
import time
import timeit
from collections.abc import Callable

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from ftf_offboard.laws import (  # noqa: E402
    ActuatorLimits,
    AttitudeGains,
    ConsensusGains,
    Graph,
    ObserverGains,
    attitude_torque,
    consensus_acceleration,
    differentiator_step,
    limit_acceleration,
    observer_step,
    thrust_attitude,
)
from ftf_offboard.model import QuadrotorParams, QuadState, paper_disturbance, semi_implicit_euler_step  # noqa: E402
from ftf_offboard.paper import PAPER_GRAPH, PAPER_INITIAL_POSITIONS_M, PAPER_OFFSETS_M  # noqa: E402
from ftf_offboard.paper.closed_loop import simulate_closed_loop  # noqa: E402
from ftf_offboard.trajectories import paper_leader  # noqa: E402

STEP_S = 5e-4


def best_seconds(function: Callable[[], object], number: int, repeat: int = 3) -> float:
    """Best per-call time of ``function`` over ``repeat`` batches of ``number`` calls, s."""
    return min(timeit.repeat(function, number=number, repeat=repeat)) / number


def baseline_seconds() -> float:
    """One numpy ufunc call on a (3, 3) array: the floor every law pays per numpy call, s."""
    values = np.random.default_rng(0).normal(size=(3, 3))
    return best_seconds(lambda: np.sin(values), 20000, 5)


def closed_loop_row(n: int, duration_s: float) -> tuple[str, float, int]:
    """Wall time and step count of the closed loop on ``n`` vehicles for ``duration_s``."""
    if n == 3:
        positions, graph, offsets = PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH, PAPER_OFFSETS_M
        name = "Section 4 closed loop (n = 3)"
    else:
        angles = 2 * np.pi * np.arange(n) / n
        ring = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(n)]) * n / (2 * np.pi)
        positions, graph, offsets = ring + [0.0, 0.0, 1.0], Graph.ring(n), ring
        name = f"same cascade, ring graph (n = {n})"
    started = time.perf_counter()
    result = simulate_closed_loop(positions, graph, offsets, paper_leader(), duration_s=duration_s,
                                  dt_s=STEP_S, record_every=max(1, int(round(duration_s / STEP_S))))
    wall = time.perf_counter() - started
    assert result.diverged_at_s is None
    return name, wall, int(round(duration_s / STEP_S))


def law_calls(n: int) -> dict[str, Callable[[], object]]:
    """One representative call of each law on ``n`` vehicles."""
    rng = np.random.default_rng(n)
    positions, velocities = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    offsets = rng.normal(size=(n, 3))
    graph = Graph.ring(n) if n > 3 else PAPER_GRAPH
    gains, limits, params = ConsensusGains(), ActuatorLimits(), QuadrotorParams()
    leader = paper_leader().sample(1.0)
    mu = consensus_acceleration(positions, velocities, graph, offsets, *leader, gains)
    angles, rates = rng.normal(scale=0.1, size=(n, 3)), rng.normal(scale=0.1, size=(n, 3))
    state = QuadState(positions, velocities, angles, rates)
    thrust = np.full(n, params.mass * params.g)
    attitude, observer = AttitudeGains(), ObserverGains()
    return {
        "consensus_acceleration (10)": lambda: consensus_acceleration(
            positions, velocities, graph, offsets, *leader, gains),
        "limit_acceleration": lambda: limit_acceleration(mu, limits),
        "thrust_attitude (23)": lambda: thrust_attitude(mu, 0.0, params.mass),
        "differentiator_step (30)": lambda: differentiator_step(angles, rates, STEP_S),
        "observer_step (24)": lambda: observer_step(rates, angles, velocities, positions,
                                                    observer, STEP_S),
        "attitude_torque (27)": lambda: attitude_torque(
            angles, rates, rates, angles, velocities, positions, attitude, params.inertia,
            params.arm_length, params.yaw_coefficient),
        "model step (2),(3)": lambda: semi_implicit_euler_step(
            state, thrust, positions, paper_disturbance(1.0), params, STEP_S),
    }


def main() -> None:
    """Measure and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs, fewer repeats")
    args = parser.parse_args()
    baseline = baseline_seconds()
    print(f"baseline: one numpy ufunc call on (3, 3) = {baseline * 1e6:.2f} µs "
          f"(numpy {np.__version__})\n")
    print(f"{'closed loop (dt = 0.5 ms)':<38} {'sim s':>6} {'wall s':>8} {'steps/s':>9} "
          f"{'µs/step':>9} {'× baseline':>11}")
    for n, duration in ((3, 2.0 if args.quick else 5.0), (100, 0.5 if args.quick else 1.0),
                        (1000, 0.1 if args.quick else 0.25)):
        name, wall, steps = closed_loop_row(n, duration)
        per_step = wall / steps
        print(f"{name:<38} {duration:>6g} {wall:>8.2f} {steps / wall:>9.0f} "
              f"{per_step * 1e6:>9.0f} {per_step / baseline:>11.0f}")
    print(f"\n{'law, per call (µs)':<30}" + "".join(f"{f'n = {n}':>12}" for n in (3, 100, 1000))
          + f"{'× baseline @3':>15}")
    costs = {n: {name: best_seconds(call, 200 if args.quick else 1000, 3)
                 for name, call in law_calls(n).items()} for n in (3, 100, 1000)}
    for name in costs[3]:
        print(f"{name:<30}" + "".join(f"{costs[n][name] * 1e6:>12.1f}" for n in (3, 100, 1000))
              + f"{costs[3][name] / baseline:>15.1f}")


if __name__ == "__main__":
    main()
