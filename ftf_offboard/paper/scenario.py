"""Section 4 of the paper: the scenario, every parameter (and why, where the paper is silent), the
runs, and the numbers they give. Figures are drawn by :mod:`ftf_offboard.paper.figures`, files
written by :mod:`ftf_offboard.paper.report`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ftf_offboard.laws import (
    ActuatorLimits,
    AttitudeGains,
    ConsensusGains,
    Graph,
    ObserverGains,
    check_scheme,
    observer_settling_bound,
)
from ftf_offboard.metrics import convergence_time
from ftf_offboard.model import PAPER_DISTURBANCE_RATE_BOUND_NMPS, QuadrotorParams, paper_disturbance
from ftf_offboard.paper.closed_loop import ClosedLoopResult, select_vehicles, simulate_closed_loop
from ftf_offboard.paper.sweep import SweepRow, convergence_sweep, initial_error_sum
from ftf_offboard.trajectories import CircleTrajectory, paper_leader

PAPER_OFFSETS_M = np.array([
    [0.0, 1.0, 0.0],
    [math.cos(5 * math.pi / 6), math.sin(-math.pi / 6), 0.0],
    [math.cos(-math.pi / 6), math.sin(-math.pi / 6), 0.0],
])
"""(37): a regular triangle on the unit circle in the horizontal plane, m, ``(3, 3)``."""

PAPER_INITIAL_POSITIONS_M = np.array([[-5.0, 2.0, 1.0], [2.0, -4.0, 0.0], [1.0, 3.0, 0.0]])
"""(39): initial positions of followers 1–3, m (attitudes zero; velocities not stated: zero)."""

PAPER_GRAPH = Graph.path(3, pinned=(0,))
"""Figure 1: a12 = a21 = 1, a23 = a32 = 1, b1 = 1 (a path 1–2–3 pinned at follower 1)."""

CONVERGENCE_THRESHOLDS_M = (1e-2, 1e-3)
"""Thresholds on max_i ‖e_i‖ for the reported convergence times, m."""

OBSERVER_THRESHOLD_RADPS2 = 1e-2
"""Threshold on |d/J − d̂'| for an observer axis's convergence time, rad/s²."""

LITERAL_DURATION_S = 4.0
"""How long the literal loop (no limits) is flown to show that it diverges, s."""

STEADY_STATE_WINDOW_S = 5.0
"""The steady-state error is the max of max_i ‖e_i‖ over the run's last this-many seconds."""


@dataclass(frozen=True)
class PaperSetup:
    """Every parameter of the reproduction. Defaults: the paper's values, and for what it leaves
    open the choices of :data:`OPEN_CHOICES` (each with its reason)."""

    consensus: ConsensusGains = ConsensusGains()
    attitude: AttitudeGains = AttitudeGains()
    observer: ObserverGains = ObserverGains()
    limits: ActuatorLimits = ActuatorLimits()
    params: QuadrotorParams = QuadrotorParams()
    scheme: str = "fixed_time"
    yaw_rad: float = 0.0
    duration_s: float = 25.0
    dt_s: float = 5e-4
    differentiator_tc_s: float = 0.01
    sweep_initial_sums_m: tuple[float, ...] = tuple(float(v) for v in np.geomspace(1.0, 1e4, 10))
    sweep_schemes: tuple[str, ...] = ("fixed_time", "finite_time", "linear")
    sweep_threshold_m: float = 1e-3
    sweep_duration_s: float = 40.0
    sweep_dt_s: float = 2e-3
    extension_initial_sums_m: tuple[float, ...] = (1e5, 1e6, 1e7, 1e8)
    leader: CircleTrajectory = field(default_factory=paper_leader)
    step_study: bool = False

    def __post_init__(self) -> None:
        check_scheme(self.scheme)
        for scheme in self.sweep_schemes:
            check_scheme(scheme)


OPEN_CHOICES: dict[str, str] = {
    "consensus.alpha1_prime": "α1' > 1 is not given; 5/4 mirrors α1 = 3/4 about 1 (SPEC.md's "
                              "example), keeping the far-field term mild.",
    "attitude.beta1_prime": "β1' > 1 is not given; equal to α1' as the paper sets β1 = α1.",
    "observer.alpha": "α > 1 is not given; 3/2 is the exponent of the uniform robust exact "
                      "differentiator (Cruz-Zavala, Moreno, Fridman 2011) that (24) generalizes.",
    "observer.rho3": "Not given; must exceed max|d/dt(d/J)| = 1.364 rad/s³ (pitch, Table 1); "
                     "2.5 leaves margin and meets ρ1/h(ρ1) > ρ3 + L2 of (25) on every axis.",
    "yaw_rad": "ψ_d is free in (23); 0 (facing East) held constant, so Θ̇_d and Θ̈_d have no "
               "yaw part.",
    "duration_s": "Not given; 25 s covers objective (5) within 20 s plus a 5 s steady-state "
                  "window.",
    "dt_s": "Not given; 0.5 ms fixed step (physics, observer, attitude loop, position loop): the "
            "observer's chatter residual (~11·dt rad/s²) is below 1e-2 rad/s² and the formation "
            "error floor sits well under 1e-3 m.",
    "integrator": "Semi-implicit Euler for (2), (3) and the Figure 7 double integrators; "
                  "forward Euler for the observer (24); backward Euler for the filters (30).",
    "initial_velocities": "Not stated in (39); zero.",
    "limits": "The paper has none, and its loop diverges from (39) without them (SPEC.md); PX4's "
              "multicopter defaults: tilt ≤ 45°, |μ + g e_z| ≤ 2g, μ_z + g ≥ 0.24g.",
    "sweep": "Figure 7's X(0) values and method are not given; 10 values log-spaced 1..1e4 m, "
             "double integrators as Theorem 1 is stated, threshold 1e-3 m, step 2 ms; the "
             "fixed-time law alone also at 1e5..1e8 m to show its bound.",
}
"""What the paper leaves open, and why each value was chosen: one line each."""


@dataclass(frozen=True)
class PaperRun:
    """The outputs of :func:`run_paper`: the closed loops (with and without observer, and the
    literal loop without limits), the Figure 7 sweep and its fixed-time-only extension to
    larger X(0), the wall time, and with
    ``setup.step_study`` the closed loop (with observer) again at twice the step."""

    setup: PaperSetup
    with_observer: ClosedLoopResult
    without_observer: ClosedLoopResult
    without_limits: ClosedLoopResult
    sweep: list[SweepRow]
    wall_time_s: float
    extension: list[SweepRow] = field(default_factory=list)
    double_step: ClosedLoopResult | None = None


def run_paper(setup: PaperSetup = PaperSetup(),
              progress: Callable[[str], None] | None = None) -> PaperRun:
    """Run Section 4: the closed loop with and without the observer, then the Figure 7 sweep.

    The two closed loops fly in one vectorized run (two disjoint copies of the formation; the
    second copy's observer is off), which gives the same numbers as two runs at half the cost.
    The closed loops and the sweeps are independent: they run in two threads (the compiled
    kernels release the GIL), so on two cores the sweep costs no wall time.
    ``progress`` receives one-line messages (from both threads, interleaved).
    """
    say = progress or (lambda message: None)
    started = time.perf_counter()
    n = PAPER_GRAPH.n
    with ThreadPoolExecutor(max_workers=2) as pool:
        closed_loops = pool.submit(_closed_loops, setup, say)
        sweeps = pool.submit(_sweeps, setup, say)
        both, literal, double_step = closed_loops.result()
        sweep, extension = sweeps.result()
    return PaperRun(setup, select_vehicles(both, np.arange(n)),
                    select_vehicles(both, np.arange(n, 2 * n)), literal, sweep,
                    time.perf_counter() - started, extension, double_step)


def _closed_loops(setup: PaperSetup, say: Callable[[str], None]
                  ) -> tuple[ClosedLoopResult, ClosedLoopResult, ClosedLoopResult | None]:
    """The closed loop with and without observer (one run of two copies), the literal loop
    without limits, and with ``setup.step_study`` the closed loop at twice the step."""
    n = PAPER_GRAPH.n
    say(f"closed loop: {setup.duration_s:g} s at dt = {setup.dt_s:g} s, with and without "
        f"observer")
    both = simulate_closed_loop(
        np.tile(PAPER_INITIAL_POSITIONS_M, (2, 1)), PAPER_GRAPH.repeated(2),
        np.tile(PAPER_OFFSETS_M, (2, 1)), setup.leader, setup.consensus, setup.limits,
        params=setup.params, duration_s=setup.duration_s, dt_s=setup.dt_s,
        observer=np.repeat([True, False], n), disturbance=paper_disturbance,
        attitude_gains=setup.attitude, observer_gains=setup.observer, yaw=setup.yaw_rad,
        scheme=setup.scheme, differentiator_tc_s=setup.differentiator_tc_s,
        record_every=2, progress=lambda fraction: say(f"  closed loop {fraction:4.0%}"))
    say(f"literal loop without limits: up to {LITERAL_DURATION_S:g} s")
    with np.errstate(over="ignore", invalid="ignore"):
        literal = simulate_closed_loop(
            PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH, PAPER_OFFSETS_M, setup.leader,
            setup.consensus, None, params=setup.params, duration_s=LITERAL_DURATION_S,
            dt_s=setup.dt_s, disturbance=paper_disturbance, attitude_gains=setup.attitude,
            observer_gains=setup.observer, yaw=setup.yaw_rad, scheme=setup.scheme,
            differentiator_tc_s=setup.differentiator_tc_s, record_every=2)
    double_step = None
    if setup.step_study:
        say(f"step study: closed loop again at dt = {2 * setup.dt_s:g} s")
        double_step = simulate_closed_loop(
            PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH, PAPER_OFFSETS_M, setup.leader,
            setup.consensus, setup.limits, params=setup.params, duration_s=setup.duration_s,
            dt_s=2 * setup.dt_s, disturbance=paper_disturbance, attitude_gains=setup.attitude,
            observer_gains=setup.observer, yaw=setup.yaw_rad, scheme=setup.scheme,
            differentiator_tc_s=setup.differentiator_tc_s)
    return both, literal, double_step


def _sweeps(setup: PaperSetup, say: Callable[[str], None]) -> tuple[list[SweepRow], list[SweepRow]]:
    """Figure 7's sweep and its fixed-time-only extension to larger X(0)."""
    say(f"Figure 7 sweep: {len(setup.sweep_initial_sums_m)} values of X(0), schemes "
        f"{', '.join(setup.sweep_schemes)}")
    sweep = convergence_sweep(
        PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH, PAPER_OFFSETS_M, setup.leader, setup.consensus,
        setup.sweep_initial_sums_m, setup.sweep_schemes, setup.sweep_threshold_m,
        setup.sweep_duration_s, setup.sweep_dt_s,
        progress=lambda scheme: say(f"  sweep: {scheme}"))
    extension = convergence_sweep(
        PAPER_INITIAL_POSITIONS_M, PAPER_GRAPH, PAPER_OFFSETS_M, setup.leader, setup.consensus,
        setup.extension_initial_sums_m, ("fixed_time",), setup.sweep_threshold_m,
        setup.sweep_duration_s, setup.sweep_dt_s,
        progress=lambda scheme: say(f"  sweep extension to X(0) = "
                                    f"{max(setup.extension_initial_sums_m, default=0):g} m: {scheme}"))
    return sweep, extension


def observer_rate_bounds(params: QuadrotorParams) -> np.ndarray:
    """L2 per axis: the bound on |d/dt(d/J)| of Table 1's disturbances, rad/s³, ``(3,)``."""
    inertia = np.asarray(params.inertia, dtype=float).reshape(-1, 3)[0]
    return PAPER_DISTURBANCE_RATE_BOUND_NMPS / inertia


def closed_loop_summary(result: ClosedLoopResult) -> dict[str, object]:
    """Convergence times of max_i ‖e_i‖ at each threshold (s, or None) and the steady-state
    max error over the last :data:`STEADY_STATE_WINDOW_S` (m)."""
    worst = result.max_error_norm
    window = result.times >= result.times[-1] - STEADY_STATE_WINDOW_S
    return {
        "convergence_time_s": {f"{threshold:g}": convergence_time(result.times, worst, threshold)
                               for threshold in CONVERGENCE_THRESHOLDS_M},
        "steady_state_max_error_m": float(worst[window].max()),
        "steady_state_window_s": [float(result.times[-1] - STEADY_STATE_WINDOW_S),
                                  float(result.times[-1])],
        "max_error_at_start_m": float(worst[0]),
        "diverged_at_s": result.diverged_at_s,
    }


def observer_summary(result: ClosedLoopResult, setup: PaperSetup) -> list[dict[str, object]]:
    """Per axis: the time after which |d/J − d̂'| stays below :data:`OBSERVER_THRESHOLD_RADPS2`
    on every vehicle, beside the bound (25) for that axis's L2."""
    errors = np.abs(result.disturbance_true - result.disturbance_estimate).max(axis=1)
    window = result.times >= result.times[-1] - STEADY_STATE_WINDOW_S
    rows = []
    for axis, (name, rate_bound) in enumerate(zip(("roll", "pitch", "yaw"),
                                                  observer_rate_bounds(setup.params))):
        rows.append({
            "axis": name,
            "disturbance_rate_bound_radps3": float(rate_bound),
            "bound_25_s": observer_settling_bound(setup.observer, float(rate_bound)),
            "convergence_time_s": convergence_time(result.times, errors[:, axis],
                                                   OBSERVER_THRESHOLD_RADPS2),
            "steady_state_max_error_radps2": float(errors[window, axis].max()),
        })
    return rows


def literal_summary(result: ClosedLoopResult, g: float) -> dict[str, object]:
    """What happens without limits: the first time μ_z + g ≤ 0 (the arctan of (23) flips),
    the largest |pitch|, the error at the end of the record, and the divergence time."""
    flipped = np.flatnonzero((result.mu[..., 2] + g <= 0.0).any(axis=1))
    finite = np.isfinite(result.max_error_norm)
    return {
        "first_time_mu_z_plus_g_not_positive_s": (float(result.times[flipped[0]])
                                                  if flipped.size else None),
        "max_abs_pitch_deg": float(np.degrees(np.nanmax(np.abs(result.euler[finite, :, 1])))),
        "max_error_m_at_1s": float(result.max_error_norm[np.searchsorted(result.times, 1.0)]),
        "last_finite_max_error_m": float(result.max_error_norm[finite][-1]),
        "diverged_at_s": result.diverged_at_s,
        "simulated_s": float(result.times[-1]),
    }


def sweep_ratio(row: SweepRow) -> float | None:
    """finite-time / fixed-time convergence time of one Figure 7 row, if both converged."""
    fixed = row.convergence_times_s.get("fixed_time")
    finite = row.convergence_times_s.get("finite_time")
    return None if not fixed or finite is None else finite / fixed


def paper_initial_error_sum(setup: PaperSetup) -> float:
    """X(0) of the paper's own initial state (39), m."""
    return initial_error_sum(PAPER_INITIAL_POSITIONS_M, setup.leader.sample(0.0)[0])
