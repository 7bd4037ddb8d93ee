"""The compiled closed loop, double integrators and batch give the numpy reference's numbers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ftf_offboard.laws import SCHEMES, ConsensusGains, Graph, ObserverGains
from ftf_offboard.model import QuadrotorParams
from ftf_offboard.paper import PAPER_GRAPH, PAPER_INITIAL_POSITIONS_M, PAPER_OFFSETS_M
from ftf_offboard.paper.batch import Scenario, simulate_batch
from ftf_offboard.paper.closed_loop import ClosedLoopResult, simulate_closed_loop
from ftf_offboard.paper.sweep import (
    scaled_initial_positions,
    simulate_double_integrators,
)
from ftf_offboard.trajectories import LineTrajectory, paper_leader

TOLERANCE = {"rtol": 1e-9, "atol": 1e-9}
"""The kernels repeat the reference's operations in order (equal to the bit on the machine they
were written on); the tolerance leaves room for a libm that rounds one call differently."""


DIVERGING_TOLERANCE = {"rtol": 1e-7, "atol": 1e-9}
"""For a loop that diverges: it amplifies one differently rounded operation by its own growth
rate (measured: 1.5e-9 relative at −95 m/s, 0.35 s before the divergence, on an AVX-512 AMD
EPYC, where the other runs agree to 1e-9)."""


def assert_same_run(got: ClosedLoopResult, expected: ClosedLoopResult,
                    tolerance: dict[str, float] = TOLERANCE) -> None:
    assert got.diverged_at_s == expected.diverged_at_s
    for field in dataclasses.fields(ClosedLoopResult):
        value = getattr(expected, field.name)
        if isinstance(value, np.ndarray):
            np.testing.assert_allclose(getattr(got, field.name), value, equal_nan=True,
                                       err_msg=field.name, **tolerance)


def both_engines(**arguments: object) -> tuple[ClosedLoopResult, ClosedLoopResult]:
    arguments = {"initial_positions": PAPER_INITIAL_POSITIONS_M, "graph": PAPER_GRAPH,
                 "offsets": PAPER_OFFSETS_M, "trajectory": paper_leader(), "dt_s": 1e-3,
                 **arguments}
    return (simulate_closed_loop(**arguments, engine="compiled"),  # type: ignore[arg-type]
            simulate_closed_loop(**arguments, engine="numpy"))  # type: ignore[arg-type]


def test_section4_closed_loop_compiled_equals_reference() -> None:
    compiled, reference = both_engines(duration_s=1.5)
    assert_same_run(compiled, reference)
    assert compiled.times.size == 1501


def test_held_position_law_per_vehicle_observer_and_start_state() -> None:
    compiled, reference = both_engines(
        duration_s=1.0, control_period_s=0.02, observer=[True, False, True], record_every=3,
        initial_velocities=[[1.0, 0.0, 0.0], [0.0, -0.5, 0.2], [0.0, 0.0, 0.0]],
        yaw=[0.0, 0.3, -2.0], differentiator_tc_s=0.02)
    assert_same_run(compiled, reference)
    assert np.any(compiled.disturbance_estimate[-1, 0] != 0.0)
    assert np.all(compiled.disturbance_estimate[:, 1] == 0.0)


def test_literal_loop_without_limits_diverges_at_the_same_step() -> None:
    with np.errstate(over="ignore", invalid="ignore"):
        compiled, reference = both_engines(limits=None, duration_s=4.0, dt_s=5e-4,
                                           record_every=2)
    assert reference.diverged_at_s is not None
    assert_same_run(compiled, reference, DIVERGING_TOLERANCE)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_other_leaders_schemes_vehicles_and_disturbances(scheme: str) -> None:
    params = QuadrotorParams(mass=np.array([0.4, 0.5, 0.6]), arm_length=np.array([0.3, 0.35, 0.4]))
    per_vehicle = np.array([[0.001, 0.0, 0.0], [0.0, -0.002, 0.0], [0.0, 0.0, 0.003]])
    compiled, reference = both_engines(
        trajectory=LineTrajectory(start=(0.0, 0.0, 2.0), velocity=(0.5, 0.2, 0.0), duration_s=0.5),
        params=params, scheme=scheme, duration_s=0.8,
        gains=ConsensusGains(kp=np.array([3.0, 3.5, 4.0]), kd=4.5),
        disturbance=lambda t: per_vehicle * np.sin(t), observer_gains=ObserverGains(rho3=3.0))
    assert_same_run(compiled, reference)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_double_integrators_compiled_equals_reference(scheme: str) -> None:
    leader = paper_leader()
    positions = np.concatenate([scaled_initial_positions(PAPER_INITIAL_POSITIONS_M,
                                                         leader.sample(0.0)[0], total)
                                for total in (3.0, 300.0)])
    arguments = (positions, PAPER_GRAPH.repeated(2), np.tile(PAPER_OFFSETS_M, (2, 1)), leader,
                 ConsensusGains(), scheme, 20.0, 4e-3)
    times, norms = simulate_double_integrators(*arguments, settled_m=1e-5, engine="compiled")
    expected_times, expected = simulate_double_integrators(*arguments, settled_m=1e-5,
                                                           engine="numpy")
    assert times.size == expected_times.size
    np.testing.assert_allclose(norms, expected, **TOLERANCE)


def test_batch_equals_the_scenarios_run_one_by_one() -> None:
    shifted = PAPER_INITIAL_POSITIONS_M + [3.0, -1.0, 2.0]
    scenarios = [
        Scenario(PAPER_INITIAL_POSITIONS_M),
        Scenario(shifted, consensus=ConsensusGains(kp=2.0, kd=3.0, alpha1=0.6)),
        Scenario(PAPER_INITIAL_POSITIONS_M, observer_on=False, scheme="linear",
                 initial_velocities=np.ones((3, 3))),
        Scenario(shifted, consensus=ConsensusGains(kp=np.array([1.0, 2.0, 3.0])),
                 scheme="finite_time", observer=ObserverGains(rho1=8.0)),
    ]
    shared = {"graph": PAPER_GRAPH, "offsets": PAPER_OFFSETS_M, "trajectory": paper_leader(),
              "duration_s": 0.6, "dt_s": 1e-3, "record_every": 2}
    fractions: list[float] = []
    batch = simulate_batch(scenarios, **shared, progress=fractions.append)  # type: ignore[arg-type]
    assert len(batch) == len(scenarios) and fractions[-1] == 1.0
    for scenario, result in zip(scenarios, batch):
        alone = simulate_closed_loop(
            scenario.initial_positions, gains=scenario.consensus, scheme=scenario.scheme,
            observer=scenario.observer_on, observer_gains=scenario.observer,
            attitude_gains=scenario.attitude, initial_velocities=scenario.initial_velocities,
            engine="numpy", **shared)  # type: ignore[arg-type]
        assert_same_run(result, alone)
    assert not np.allclose(batch[0].positions, batch[1].positions)


def test_batch_on_a_ring_matches_a_single_run() -> None:
    n = 5
    angles = 2 * np.pi * np.arange(n) / n
    ring = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(n)])
    starts = [ring * 2 + [0.0, 0.0, 1.0], ring * 3]
    shared = {"graph": Graph.ring(n), "offsets": ring, "trajectory": paper_leader(),
              "duration_s": 0.3, "dt_s": 1e-3}
    batch = simulate_batch([Scenario(start) for start in starts], **shared)  # type: ignore[arg-type]
    for start, result in zip(starts, batch):
        assert_same_run(result, simulate_closed_loop(start, **shared))  # type: ignore[arg-type]


@pytest.mark.parametrize(("scenarios", "message"), [
    ([], "no scenarios"),
    ([Scenario(np.zeros((2, 3)))], "scenario 0: initial_positions has 2 vehicles"),
    ([Scenario(PAPER_INITIAL_POSITIONS_M, scheme="cubic")], "unknown consensus scheme"),
])
def test_batch_rejects_bad_scenarios(scenarios: list[Scenario], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        simulate_batch(scenarios, PAPER_GRAPH, PAPER_OFFSETS_M, paper_leader(), duration_s=0.1)


def test_unknown_engine_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown engine 'fortran'"):
        simulate_closed_loop(PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH, PAPER_OFFSETS_M,
                             paper_leader(), duration_s=0.1, engine="fortran")
