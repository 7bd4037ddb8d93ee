"""Benchmark of the pure simulation and of each law: prints tables, compares with baselines.

    OPENBLAS_NUM_THREADS=1 python benchmarks/paper_sim.py [--quick]

Tables: (1) the compiled engine against the numpy reference run in the same process: Section 4's
25 s closed loop, the same cascade on 100 and 1000 vehicles (ring graph, one pinned), the Figure 7
double integrators, and the whole ``ftf-offboard paper`` (in this process, and as a fresh
``python -m ftf_offboard paper`` whose time includes the interpreter, the imports and loading
the compiled kernels from numba's cache); (2) ``simulate_batch`` against the same runs one by
one; (3) memory (tracemalloc peak) per vehicle and per run; (4) the per-call cost of each numpy
law at n = 3, 100, 1000 against one numpy ufunc call on a (3, 3) array. Timings are wall time,
best of a few repeats; the machine's load (``os.getloadavg``) is printed with them.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import timeit
import tracemalloc
from collections.abc import Callable
from pathlib import Path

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
from ftf_offboard.paper import PAPER_GRAPH, PAPER_INITIAL_POSITIONS_M, PAPER_OFFSETS_M, PaperSetup, run_paper  # noqa: E402
from ftf_offboard.paper.batch import Scenario, simulate_batch  # noqa: E402
from ftf_offboard.paper.closed_loop import simulate_closed_loop  # noqa: E402
from ftf_offboard.paper.sweep import convergence_sweep  # noqa: E402
from ftf_offboard.trajectories import paper_leader  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
STEP_S = 5e-4


def best_seconds(function: Callable[[], object], number: int, repeat: int = 3) -> float:
    """Best per-call time of ``function`` over ``repeat`` batches of ``number`` calls, s."""
    return min(timeit.repeat(function, number=number, repeat=repeat)) / number


def baseline_seconds() -> float:
    """One numpy ufunc call on a (3, 3) array: the floor every law pays per numpy call, s."""
    values = np.random.default_rng(0).normal(size=(3, 3))
    return best_seconds(lambda: np.sin(values), 20000, 5)


def scenario(n: int) -> tuple[str, np.ndarray, Graph, np.ndarray]:
    """Name, start, graph and offsets of the closed loop on ``n`` vehicles (3: Section 4)."""
    if n == 3:
        return ("Section 4 closed loop (n = 3)", PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH,
                PAPER_OFFSETS_M)
    angles = 2 * np.pi * np.arange(n) / n
    ring = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(n)]) * n / (2 * np.pi)
    return f"same cascade, ring graph (n = {n})", ring + [0.0, 0.0, 1.0], Graph.ring(n), ring


def closed_loop_seconds(n: int, duration_s: float, engine: str, record_every: int = 0) -> float:
    """Wall time of the closed loop on ``n`` vehicles for ``duration_s`` (best of 2 compiled)."""
    _, positions, graph, offsets = scenario(n)
    every = record_every or max(1, int(round(duration_s / STEP_S)))

    def run() -> None:
        result = simulate_closed_loop(positions, graph, offsets, paper_leader(),
                                      duration_s=duration_s, dt_s=STEP_S, record_every=every,
                                      engine=engine)
        assert result.diverged_at_s is None

    return min(timeit.repeat(run, number=1, repeat=2 if engine == "compiled" else 1))


def speed_table(quick: bool) -> None:
    """Compiled against numpy, same runs, same process."""
    print(f"{'compiled vs numpy (dt = 0.5 ms)':<40} {'sim s':>6} {'numpy s':>8} {'compiled s':>11} "
          f"{'speed-up':>9} {'µs/step':>8}")
    for n, duration, reference in ((3, 25.0, 5.0 if quick else 25.0), (100, 1.0, 0.25),
                                   (1000, 0.25, 0.05)):
        name = scenario(n)[0]
        compiled = closed_loop_seconds(n, duration, "compiled", record_every=2 if n == 3 else 0)
        numpy = closed_loop_seconds(n, reference, "numpy", record_every=2 if n == 3 else 0)
        numpy *= duration / reference
        note = "" if reference == duration else f" (numpy: {reference:g} s, scaled)"
        print(f"{name:<40} {duration:>6g} {numpy:>8.2f} {compiled:>11.3f} {numpy / compiled:>8.0f}× "
              f"{compiled / (duration / STEP_S) * 1e6:>8.1f}{note}")
    setup = PaperSetup()
    sums = setup.sweep_initial_sums_m[:4] if quick else setup.sweep_initial_sums_m
    timings = {}
    for engine in ("numpy", "compiled"):
        started = time.perf_counter()
        convergence_sweep(PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH, PAPER_OFFSETS_M, paper_leader(),
                          setup.consensus, sums, setup.sweep_schemes, setup.sweep_threshold_m,
                          setup.sweep_duration_s, setup.sweep_dt_s, engine=engine)
        timings[engine] = time.perf_counter() - started
    print(f"{f'Figure 7 sweep ({len(sums)} X(0) × 3 schemes)':<40} {'':>6} {timings['numpy']:>8.2f} "
          f"{timings['compiled']:>11.3f} {timings['numpy'] / timings['compiled']:>8.0f}×")
    if not quick:
        paper_table()


def paper_table() -> None:
    """The whole Section 4 reproduction: run_paper alone, and the command in a fresh process."""
    started = time.perf_counter()
    run_paper(PaperSetup())
    compiled = time.perf_counter() - started
    print(f"{'run_paper (every simulation of paper)':<40} {'':>6} {'':>8} {compiled:>11.3f}")
    with tempfile.TemporaryDirectory() as out:
        command = [sys.executable, "-m", "ftf_offboard", "paper", "--out", out, "--quiet"]
        environment = {**os.environ, "PYTHONPATH": str(REPO)}
        walls = []
        for _ in range(2):
            started = time.perf_counter()
            subprocess.run(command, check=True, env=environment, stdout=subprocess.DEVNULL)
            walls.append(time.perf_counter() - started)
    print(f"{'python -m ftf_offboard paper (fresh)':<40} {'':>6} {'':>8} {min(walls):>11.3f}  "
          "(interpreter, imports, cached kernels, figures, results)")


def batch_table(quick: bool) -> None:
    """simulate_batch of many start states against the same runs one by one (compiled)."""
    count, duration = (20, 2.0) if quick else (100, 5.0)
    rng = np.random.default_rng(1)
    starts = [PAPER_INITIAL_POSITIONS_M + rng.normal(scale=2.0, size=(3, 3)) for _ in range(count)]
    shared = {"graph": PAPER_GRAPH, "offsets": PAPER_OFFSETS_M, "trajectory": paper_leader(),
              "duration_s": duration, "dt_s": STEP_S, "record_every": 100}
    batch = min(timeit.repeat(lambda: simulate_batch([Scenario(start) for start in starts],
                                                     **shared),  # type: ignore[arg-type]
                              number=1, repeat=2))
    started = time.perf_counter()
    for start in starts[:max(2, count // 10)]:
        simulate_closed_loop(start, **shared)  # type: ignore[arg-type]
    one_by_one = (time.perf_counter() - started) / max(2, count // 10) * count
    started = time.perf_counter()
    simulate_closed_loop(starts[0], **shared, engine="numpy")  # type: ignore[arg-type]
    numpy = (time.perf_counter() - started) * count
    print(f"\n{f'batch: {count} start states × {duration:g} s':<40} {'numpy s':>8} {'one by one s':>13} "
          f"{'batch s':>8} {'per run ms':>11}")
    print(f"{'simulate_batch vs runs one by one':<40} {numpy:>8.1f} {one_by_one:>13.2f} {batch:>8.2f} "
          f"{batch / count * 1e3:>11.1f}")


def memory_table() -> None:
    """tracemalloc peak of compiled runs: per vehicle (one run) and per run (a batch)."""
    print(f"\n{'memory (tracemalloc peak)':<48} {'peak MB':>8} {'per unit':>12}")
    for n, steps in ((100, 2000), (1000, 2000)):
        _, positions, graph, offsets = scenario(n)
        tracemalloc.start()
        simulate_closed_loop(positions, graph, offsets, paper_leader(), duration_s=steps * STEP_S,
                             dt_s=STEP_S, record_every=steps)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        print(f"{f'closed loop, n = {n}, {steps} steps, 2 samples kept':<48} {peak / 1e6:>8.2f} "
              f"{peak / n / 1e3:>8.2f} kB/vehicle")
    steps = 2000
    for every in (1, 100):
        _, positions, graph, offsets = scenario(3)
        tracemalloc.start()
        simulate_closed_loop(positions, graph, offsets, paper_leader(), duration_s=steps * STEP_S,
                             dt_s=STEP_S, record_every=every)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        samples = steps // every + 1
        print(f"{f'closed loop, n = 3, {steps} steps, {samples} samples kept':<48} {peak / 1e6:>8.2f} "
              f"{peak / (3 * samples):>8.0f} B/vehicle/sample")
    count = 100
    tracemalloc.start()
    simulate_batch([Scenario(PAPER_INITIAL_POSITIONS_M)] * count, PAPER_GRAPH, PAPER_OFFSETS_M,
                   paper_leader(), duration_s=steps * STEP_S, dt_s=STEP_S, record_every=steps)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(f"{f'batch of {count} Section 4 runs, {steps} steps, 2 samples':<48} {peak / 1e6:>8.2f} "
          f"{peak / count / 1e3:>8.2f} kB/run")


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
    """Measure and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs, fewer repeats")
    args = parser.parse_args()
    baseline = baseline_seconds()
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} cores; "
          f"numpy {np.__version__}")
    simulate_closed_loop(PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH, PAPER_OFFSETS_M, paper_leader(),
                         duration_s=0.01)  # loads (or, the first time, compiles) the kernels
    speed_table(args.quick)
    batch_table(args.quick)
    memory_table()
    print(f"\nbaseline: one numpy ufunc call on (3, 3) = {baseline * 1e6:.2f} µs")
    print(f"{'numpy law, per call (µs)':<30}" + "".join(f"{f'n = {n}':>12}" for n in (3, 100, 1000))
          + f"{'× baseline @3':>15}")
    costs = {n: {name: best_seconds(call, 200 if args.quick else 1000, 3)
                 for name, call in law_calls(n).items()} for n in (3, 100, 1000)}
    for name in costs[3]:
        print(f"{name:<30}" + "".join(f"{costs[n][name] * 1e6:>12.1f}" for n in (3, 100, 1000))
              + f"{costs[3][name] / baseline:>15.1f}")


if __name__ == "__main__":
    main()
