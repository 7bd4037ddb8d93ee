"""Section 4 reproduced: objective (5), the step, the Figure 7 claim, the closed-loop runner."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ftf_offboard.cli import main
from ftf_offboard.formation import polygon_offsets
from ftf_offboard.laws import ActuatorLimits, ConsensusGains
from ftf_offboard.metrics import convergence_time
from ftf_offboard.paper import (
    PAPER_GRAPH,
    PAPER_INITIAL_POSITIONS_M,
    PAPER_OFFSETS_M,
    PaperSetup,
    paper_initial_error_sum,
)
from ftf_offboard.paper.closed_loop import ClosedLoopResult, select_vehicles, simulate_closed_loop
from ftf_offboard.paper.sweep import convergence_sweep, initial_error_sum, scaled_initial_positions
from ftf_offboard.trajectories import paper_leader

OBJECTIVE_M = 1e-2
COARSE_STEP_S = 2e-3
SWEEP_STEP_S = 4e-3


def _section4(dt_s: float, duration_s: float, **kwargs: object) -> ClosedLoopResult:
    return simulate_closed_loop(PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH, PAPER_OFFSETS_M,
                                paper_leader(), duration_s=duration_s, dt_s=dt_s, **kwargs)


FINE_STEP_S = 1e-3
HALVING_WINDOW_S = 10.0


@pytest.fixture(scope="module")
def section4() -> ClosedLoopResult:
    """Section 4 at a 1 ms step for 21 s."""
    return _section4(FINE_STEP_S, 21.0)


@pytest.fixture(scope="module")
def section4_half_step() -> ClosedLoopResult:
    """Section 4 at half that step, for the first 10 s (the error settles by about 8 s)."""
    return _section4(FINE_STEP_S / 2, HALVING_WINDOW_S)


def test_paper_constants_are_the_papers() -> None:
    assert np.allclose(PAPER_OFFSETS_M, polygon_offsets(3, 1.0))
    assert np.allclose(PAPER_OFFSETS_M.sum(axis=0), 0.0)
    assert paper_initial_error_sum(PaperSetup()) == pytest.approx(12 + 16 + 8)
    assert np.allclose(paper_leader().sample(0.0)[0], [0.0, 5.0, 5.0])


def test_objective_5_within_20_s_and_stays(section4: ClosedLoopResult) -> None:
    assert section4.diverged_at_s is None
    assert section4.max_error_norm[0] > 5.0
    settled = convergence_time(section4.times, section4.max_error_norm, OBJECTIVE_M)
    assert settled is not None and settled < 20.0
    assert np.all(section4.max_error_norm[section4.times >= settled] < OBJECTIVE_M)


def test_halving_the_step_moves_convergence_time_by_less_than_2_percent(
        section4: ClosedLoopResult, section4_half_step: ClosedLoopResult) -> None:
    window = section4.times <= HALVING_WINDOW_S + 1e-9
    step = convergence_time(section4.times[window], section4.max_error_norm[window], OBJECTIVE_M)
    half_step = convergence_time(section4_half_step.times, section4_half_step.max_error_norm,
                                 OBJECTIVE_M)
    assert step is not None and half_step is not None
    assert abs(step - half_step) / half_step < 0.02


def test_limits_are_respected_in_the_closed_loop(section4: ClosedLoopResult) -> None:
    limits = ActuatorLimits()
    specific = section4.mu_limited + [0.0, 0.0, 9.81]
    assert np.all(np.linalg.norm(specific, axis=2) <= limits.max_accel_mps2 * (1 + 1e-9))
    assert np.all(specific[..., 2] >= limits.min_vertical_accel_mps2 - 1e-9)
    assert np.all(section4.thrust <= 0.468 * limits.max_accel_mps2 * (1 + 1e-9))
    assert np.abs(section4.mu).max() > 50.0


def test_figure7_ratio_grows_with_initial_error() -> None:
    rows = convergence_sweep(PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH, PAPER_OFFSETS_M,
                             paper_leader(), ConsensusGains(), [10.0, 100.0, 1e3, 1e4],
                             schemes=("fixed_time", "finite_time"), threshold_m=1e-3,
                             duration_s=40.0, dt_s=SWEEP_STEP_S)
    ratios = []
    for row in rows:
        fixed, finite = row.convergence_times_s["fixed_time"], row.convergence_times_s["finite_time"]
        assert fixed is not None and finite is not None
        ratios.append(finite / fixed)
    assert all(later > earlier for earlier, later in zip(ratios, ratios[1:])), ratios
    assert ratios[-1] > 2.0, ratios


def test_fixed_time_convergence_levels_off_at_huge_initial_errors() -> None:
    """Fixed time: from X(0) = 1e6 to 1e8 each decade adds less, under 10 % by the last one
    (the finite-time scheme adds about 40 % per decade at 1e3..1e4)."""
    rows = convergence_sweep(PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH, PAPER_OFFSETS_M,
                             paper_leader(), ConsensusGains(), [1e6, 1e7, 1e8],
                             schemes=("fixed_time",), threshold_m=1e-3, duration_s=30.0,
                             dt_s=SWEEP_STEP_S)
    times = [row.convergence_times_s["fixed_time"] for row in rows]
    assert None not in times
    first, second, third = times  # type: ignore[misc]
    assert third - second < second - first
    assert (third - second) / second < 0.10


def test_scaled_initial_positions_hit_the_requested_sum() -> None:
    leader = paper_leader().sample(0.0)[0]
    for total in (1.0, 36.0, 1e4):
        positions = scaled_initial_positions(PAPER_INITIAL_POSITIONS_M, leader, total)
        assert initial_error_sum(positions, leader) == pytest.approx(total)


def test_two_copies_with_and_without_observer_equal_separate_runs() -> None:
    both = simulate_closed_loop(np.tile(PAPER_INITIAL_POSITIONS_M, (2, 1)),
                                PAPER_GRAPH.repeated(2), np.tile(PAPER_OFFSETS_M, (2, 1)),
                                paper_leader(), duration_s=0.5, dt_s=COARSE_STEP_S,
                                observer=np.repeat([True, False], 3))
    alone = _section4(COARSE_STEP_S, 0.5)
    unobserved = _section4(COARSE_STEP_S, 0.5, observer=False)
    assert np.allclose(select_vehicles(both, np.arange(3)).positions, alone.positions,
                       atol=1e-12)
    assert np.allclose(select_vehicles(both, np.arange(3, 6)).positions, unobserved.positions,
                       atol=1e-12)
    assert np.all(unobserved.disturbance_estimate == 0.0)
    assert np.any(alone.disturbance_estimate != 0.0)


def test_control_period_holds_the_position_law() -> None:
    result = _section4(1e-3, 0.1, control_period_s=0.01)
    mu = result.mu[:, 0, 0]
    assert np.all(mu[:10] == mu[0])
    assert mu[10] != mu[9]
    assert np.unique(mu).size == 11


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_without_limits_the_literal_loop_diverges() -> None:
    literal = _section4(COARSE_STEP_S, 3.0, limits=None)
    assert literal.diverged_at_s is not None or literal.max_error_norm[-1] > 1e3
    assert np.any(np.abs(literal.euler[:, :, 1]) > np.pi / 2)


@pytest.mark.parametrize("kwargs, message", [
    ({"dt_s": -1e-3}, "dt_s"),
    ({"duration_s": 0.0}, "duration_s"),
    ({"scheme": "sliding"}, "valid: fixed_time"),
    ({"control_period_s": 1e-4}, "control_period_s"),
])
def test_simulate_rejects_bad_arguments(kwargs: dict[str, object], message: str) -> None:
    arguments = {"dt_s": 1e-3, "duration_s": 0.01, **kwargs}
    with pytest.raises(ValueError, match=message):
        simulate_closed_loop(PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH, PAPER_OFFSETS_M,
                             paper_leader(), **arguments)  # type: ignore[arg-type]


def test_cli_bad_arguments_exit_2_with_one_line(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for arguments, named in ((["--dt", "-0.001"], "--dt"), (["--scheme", "sliding"], "--scheme"),
                             (["--duration", "nan"], "--duration"),
                             (["--sweep-points", "1"], "--sweep-points")):
        assert main(["paper", "--out", str(tmp_path / "out"), *arguments]) == 2
        message = capsys.readouterr().err.strip()
        assert named in message and "\n" not in message
    assert main(["paper", "--out", str(blocker / "inside")]) == 2
    assert "--out" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["paper", "--out", str(tmp_path), "--dt", "fast"])
    assert exit_info.value.code == 2


def test_cli_writes_every_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["paper", "--out", str(tmp_path), "--duration", "6", "--dt", "2e-3",
                 "--sweep-points", "3", "--sweep-dt", "5e-3", "--sweep-duration", "12",
                 "--step-study"])
    assert code == 0
    captured = capsys.readouterr()
    assert "closed loop" in captured.err and "sweep" in captured.err
    for name in ("fig2_trajectories.png", "fig3_positions.png", "fig4_attitudes.png",
                 "fig5_velocities.png", "fig6_rates.png", "fig7_convergence.png",
                 "fig8_formation_error.png", "fig9_observer.png", "results.md"):
        assert (tmp_path / name).stat().st_size > 1000, name
    results = json.loads((tmp_path / "results.json").read_text(),
                         parse_constant=lambda name: pytest.fail(f"non-JSON constant {name}"))
    assert results["parameters"]["dt_s"] == 2e-3
    assert set(results["open_choices"]) >= {"consensus.alpha1_prime", "observer.alpha",
                                            "observer.rho3", "yaw_rad", "duration_s", "dt_s"}
    rows = results["figure7"]["rows"]
    assert [row["X0_m"] for row in rows] == pytest.approx([1.0, 100.0, 1e4])
    assert rows[0]["fixed_time_s"] is not None and rows[-1]["finite_time_s"] is None
    assert "double integrators" in results["figure7"]["dynamics"]
    assert results["closed_loop_without_limits"]["diverged_at_s"] is not None
    assert [row["axis"] for row in results["observer"]["axes"]] == ["roll", "pitch", "yaw"]
    assert results["closed_loop_with_observer"]["max_error_at_start_m"] > 5.0
    assert [row["dt_s"] for row in results["step_study"]] == [2e-3, 4e-3]
    assert len(results["figure7"]["fixed_time_extension"]) == 4
    markdown = (tmp_path / "results.md").read_text()
    assert "Figure 7" in markdown and "bound (25)" in markdown and "not reached" in markdown
    assert "Step study" in markdown


def test_record_every_keeps_first_and_last_and_initial_velocities_are_used() -> None:
    still = _section4(COARSE_STEP_S, 0.05, record_every=7)
    moving = _section4(COARSE_STEP_S, 0.05, record_every=7,
                       initial_velocities=np.tile([1.0, 0.0, 0.0], (3, 1)))
    assert still.times[0] == 0.0 and still.times[-1] == pytest.approx(0.05)
    assert np.allclose(np.diff(still.times[:-1]), 7 * COARSE_STEP_S)
    assert np.allclose(moving.velocities[0, :, 0], 1.0)
    assert np.all(moving.positions[-1, :, 0] > still.positions[-1, :, 0])
