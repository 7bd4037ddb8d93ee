"""The paper's whole cascade in one process, no sockets: the reference every other run is held to.

Each step of ``dt_s`` (firmware rate): position law (10) → limits → (23) (at ``control_period_s``
when given, held in between, as an offboard controller does), two differentiators (30) for
Θ̇_d and Θ̈_d, attitude law (27) with the observer's estimate (24), the observer update, then the
model (2), (3) advanced by :func:`ftf_offboard.model.semi_implicit_euler_step`. The thrust of
(23) is applied as commanded (the paper's model has no motor dynamics).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike

from ftf_offboard.laws import (
    PAPER_TIME_CONSTANT_S,
    ActuatorLimits,
    AttitudeGains,
    ConsensusGains,
    Graph,
    ObserverGains,
    attitude_torque,
    check_scheme,
    consensus_acceleration,
    differentiator_step,
    limit_acceleration,
    observer_step,
    thrust_attitude,
)
from ftf_offboard.metrics import formation_error_norms
from ftf_offboard.model import QuadrotorParams, QuadState, paper_disturbance, semi_implicit_euler_step
from ftf_offboard.paper.compiled_loop import run_compiled, vehicle_rows
from ftf_offboard.paper.kernel import DIVERGENCE_CHECK_STEPS

ENGINES = ("compiled", "numpy")
"""What :func:`simulate_closed_loop` runs on: the numba kernel, or the numpy reference."""

Disturbance = Callable[[float], np.ndarray]
"""Disturbance torque d(t) of (3): ``t`` s → ``(3,)`` (every vehicle) or ``(n, 3)`` N·m."""


class Leader(Protocol):
    """The virtual leader: p_d, ṗ_d, p̈_d, each ``(3,)``, at ``t`` seconds."""

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position m, velocity m/s, acceleration m/s² at time ``t``."""
        ...


@dataclass(frozen=True)
class ClosedLoopResult:
    """A recorded closed-loop run; K recorded samples of n vehicles.

    ``times`` ``(K,)`` s; ``positions``, ``velocities`` ``(K, n, 3)`` m, m/s; ``euler`` (φ, θ, ψ)
    and ``rates`` ``(K, n, 3)`` rad, rad/s; ``error_norms`` ``(K, n)`` ‖e_i‖ of (11), m;
    ``leader_positions`` ``(K, 3)`` m; ``mu`` ``(K, n, 3)`` the law (10) before limits and
    ``mu_limited`` after (what (23) received), m/s²; ``thrust`` ``(K, n)`` N;
    ``attitude_desired`` ``(K, n, 3)`` rad; ``disturbance_true`` and ``disturbance_estimate``
    ``(K, n, 3)``: d/J and the observer's d̂', rad/s² (the estimate is zero without observer).
    ``diverged_at_s``: time (within :data:`DIVERGENCE_CHECK_STEPS` steps) at which the state
    stopped being finite (the run stops there), else None.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    euler: np.ndarray
    rates: np.ndarray
    error_norms: np.ndarray
    leader_positions: np.ndarray
    mu: np.ndarray
    mu_limited: np.ndarray
    thrust: np.ndarray
    attitude_desired: np.ndarray
    disturbance_true: np.ndarray
    disturbance_estimate: np.ndarray
    diverged_at_s: float | None

    @property
    def max_error_norm(self) -> np.ndarray:
        """``(K,)`` max_i ‖e_i‖, m: the quantity objective (5) drives to zero."""
        return self.error_norms.max(axis=1)


def select_vehicles(result: ClosedLoopResult, vehicles: ArrayLike) -> ClosedLoopResult:
    """The same run restricted to ``vehicles`` (indices or a slice-like index array)."""
    index = np.asarray(vehicles)
    return ClosedLoopResult(
        times=result.times, leader_positions=result.leader_positions,
        diverged_at_s=result.diverged_at_s,
        **{name: getattr(result, name)[:, index] for name in (
            "positions", "velocities", "euler", "rates", "error_norms", "mu", "mu_limited",
            "thrust", "attitude_desired", "disturbance_true", "disturbance_estimate")})


class _Recorder:
    """Preallocated arrays filled every ``record_every`` steps."""

    def __init__(self, samples: int, n: int) -> None:
        self.count = 0
        self.times = np.empty(samples)
        self.vectors = {name: np.empty((samples, n, 3)) for name in (
            "positions", "velocities", "euler", "rates", "mu", "mu_limited", "attitude_desired",
            "disturbance_true", "disturbance_estimate")}
        self.thrust = np.empty((samples, n))
        self.leader_positions = np.empty((samples, 3))

    def record(self, t: float, state: QuadState, leader_position: np.ndarray,
               thrust: np.ndarray, **vectors: np.ndarray) -> None:
        """Store one sample."""
        k = self.count
        self.times[k] = t
        for name, value in (("positions", state.positions), ("velocities", state.velocities),
                            ("euler", state.euler), ("rates", state.rates), *vectors.items()):
            self.vectors[name][k] = value
        self.thrust[k] = thrust
        self.leader_positions[k] = leader_position
        self.count += 1

    def result(self, offsets: np.ndarray, diverged_at_s: float | None) -> ClosedLoopResult:
        """The recorded samples as a :class:`ClosedLoopResult`, error norms computed here."""
        k = self.count
        positions = self.vectors["positions"][:k]
        error_norms = formation_error_norms(positions, offsets, self.leader_positions[:k])
        return ClosedLoopResult(
            times=self.times[:k], error_norms=error_norms, thrust=self.thrust[:k],
            leader_positions=self.leader_positions[:k], diverged_at_s=diverged_at_s,
            **{name: value[:k] for name, value in self.vectors.items()})


class _PositionCommand(NamedTuple):
    """One evaluation of the position loop, held until the next: (10), limits, (23)."""

    mu: np.ndarray
    mu_limited: np.ndarray
    thrust: np.ndarray
    attitude: np.ndarray


def _position_command(state: QuadState, leader: tuple[np.ndarray, np.ndarray, np.ndarray],
                      graph: Graph, offsets: np.ndarray, gains: ConsensusGains, scheme: str,
                      limits: ActuatorLimits | None, params: QuadrotorParams,
                      yaw: np.ndarray) -> _PositionCommand:
    """μ of (10), saturated by ``limits`` (unless ``None``), mapped by (23) to T_d and Θ_d."""
    mu = consensus_acceleration(state.positions, state.velocities, graph, offsets, *leader,
                                gains, scheme)
    mu_limited = mu if limits is None else limit_acceleration(mu, limits, params.g)
    thrust, roll, pitch = thrust_attitude(mu_limited, yaw, params.mass, params.g)
    attitude = np.empty((len(yaw), 3))
    attitude[:, 0], attitude[:, 1], attitude[:, 2] = roll, pitch, yaw
    return _PositionCommand(mu, mu_limited, thrust, attitude)


def _check_positive(name: str, value: float) -> float:
    """``value`` as a float if finite and > 0, else ValueError naming ``name``."""
    number = float(value)
    if not (math.isfinite(number) and number > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return number


def check_timing(duration_s: float, dt_s: float, control_period_s: float | None,
                 record_every: int) -> tuple[int, float, float, int]:
    """(steps, dt s, position-loop period s, record_every) of a run, checked as
    :func:`simulate_closed_loop` documents them; ValueError naming a bad one."""
    duration = _check_positive("duration_s", duration_s)
    dt = _check_positive("dt_s", dt_s)
    period = dt if control_period_s is None else _check_positive("control_period_s",
                                                                 control_period_s)
    if period < dt * (1 - 1e-9):
        raise ValueError(f"control_period_s ({period}) must be >= dt_s ({dt})")
    if int(record_every) < 1:
        raise ValueError(f"record_every must be >= 1, got {record_every}")
    return int(round(duration / dt)), dt, period, int(record_every)


def simulate_closed_loop(
    initial_positions: ArrayLike,
    graph: Graph,
    offsets: ArrayLike,
    trajectory: Leader,
    gains: ConsensusGains = ConsensusGains(),
    limits: ActuatorLimits | None = ActuatorLimits(),
    *,
    params: QuadrotorParams = QuadrotorParams(),
    duration_s: float = 30.0,
    dt_s: float = 5e-4,
    control_period_s: float | None = None,
    observer: bool | ArrayLike = True,
    disturbance: Disturbance | None = paper_disturbance,
    attitude_gains: AttitudeGains = AttitudeGains(),
    observer_gains: ObserverGains = ObserverGains(),
    yaw: ArrayLike = 0.0,
    scheme: str = "fixed_time",
    differentiator_tc_s: float = PAPER_TIME_CONSTANT_S,
    initial_velocities: ArrayLike | None = None,
    record_every: int = 1,
    progress: Callable[[float], None] | None = None,
    engine: str = "compiled",
) -> ClosedLoopResult:
    """Fly n quadrotors (model (2), (3)) under the paper's cascade and record the run.

    ``initial_positions`` ``(n, 3)`` m, level and still (``initial_velocities`` ``(n, 3)`` m/s
    optional); ``graph``, ``offsets`` ``(n, 3)`` m and ``gains``/``scheme`` as in
    :func:`ftf_offboard.laws.consensus_acceleration`; ``trajectory`` any object with
    ``sample(t) -> (p, v, a)``. ``limits`` saturate μ before (23); ``None`` applies (23) to the
    raw μ as the paper does (it diverges from the paper's initial state: SPEC.md).
    ``dt_s`` is the fixed step of the physics, the observer and the attitude loop;
    ``control_period_s`` (≥ ``dt_s``), when given, zero-order-holds T_d, φ_d, θ_d between
    evaluations of the position loop at t = 0, P, 2P, …, else it runs every step.
    ``observer=False`` runs (27) with d̂' = 0; an ``(n,)`` bool array chooses per vehicle.
    ``disturbance`` d(t) in N·m (``None``: none).
    ``yaw`` ψ_d rad, scalar or ``(n,)``, held constant. ``record_every`` keeps every k-th step
    (the first and last step are always kept). ``progress`` is called with the completed
    fraction about every 10 %. ``engine``: ``"compiled"`` runs the numba kernel of
    :mod:`ftf_offboard.paper.kernel` (same numbers within floating-point rounding, about 100×
    faster at n = 3), ``"numpy"`` the reference loop below, one call of each law per step.
    Raises ValueError on bad arguments.
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; valid: {', '.join(ENGINES)}")
    positions = np.array(initial_positions, dtype=float).reshape(-1, 3)
    n = positions.shape[0]
    offsets_array = np.array(offsets, dtype=float).reshape(-1, 3)
    if graph.n != n or offsets_array.shape[0] != n:
        raise ValueError(f"initial_positions has {n} vehicles, graph {graph.n}, offsets "
                         f"{offsets_array.shape[0]}")
    check_scheme(scheme)
    steps, dt, period, every = check_timing(duration_s, dt_s, control_period_s, record_every)
    velocities = (np.zeros_like(positions) if initial_velocities is None
                  else np.array(initial_velocities, dtype=float).reshape(n, 3))
    state = QuadState(positions, velocities, np.zeros((n, 3)), np.zeros((n, 3)))
    yaw_desired = np.broadcast_to(np.asarray(yaw, dtype=float), (n,)).copy()
    state.euler[:, 2] = yaw_desired
    inertia = np.atleast_2d(np.asarray(params.inertia, dtype=float))
    effectiveness = params.effectiveness()
    observed = np.broadcast_to(np.asarray(observer, dtype=bool), (n,))[:, None]
    any_observed = bool(observed.any())
    rate_estimate = state.rates.copy()
    disturbance_estimate = np.zeros((n, 3))
    if engine == "compiled":
        return _simulate_compiled(state, graph, offsets_array, trajectory, gains, scheme, limits,
                                  params, steps, dt, period, observed[:, 0], disturbance,
                                  attitude_gains, observer_gains, yaw_desired,
                                  differentiator_tc_s, every, progress)
    recorder = _Recorder(steps // every + 2, n)
    command = _position_command(state, trajectory.sample(0.0), graph, offsets_array, gains,
                                scheme, limits, params, yaw_desired)
    next_tick_s = period
    attitude_filter = command.attitude.copy()
    rate_filter = np.zeros((n, 3))
    progress_marks = {int(steps * k / 10) for k in range(1, 11)}
    diverged_at_s: float | None = None
    for k in range(steps + 1):
        t = k * dt
        leader = trajectory.sample(t)
        if t >= next_tick_s - 1e-9 * dt:
            command = _position_command(state, leader, graph, offsets_array, gains, scheme,
                                        limits, params, yaw_desired)
            next_tick_s += period
        attitude_filter, rate_desired = differentiator_step(attitude_filter, command.attitude,
                                                            dt, differentiator_tc_s)
        rate_filter, accel_desired = differentiator_step(rate_filter, rate_desired, dt,
                                                         differentiator_tc_s)
        torque_disturbance = (np.zeros(3) if disturbance is None
                              else np.asarray(disturbance(t), dtype=float))
        tau = attitude_torque(state.euler, state.rates, command.attitude, rate_desired,
                              accel_desired, disturbance_estimate, attitude_gains,
                              params.inertia, params.arm_length, params.yaw_coefficient)
        if k % every == 0 or k == steps:
            recorder.record(t, state, leader[0], command.thrust, mu=command.mu,
                            mu_limited=command.mu_limited, attitude_desired=command.attitude,
                            disturbance_true=torque_disturbance / inertia,
                            disturbance_estimate=disturbance_estimate)
        if k % DIVERGENCE_CHECK_STEPS == 0 and not (np.isfinite(state.positions).all()
                                                    and np.isfinite(state.rates).all()):
            diverged_at_s = t
            break
        if k == steps:
            break
        if any_observed:
            rate_estimate, estimate = observer_step(state.rates, rate_estimate,
                                                    disturbance_estimate, effectiveness * tau,
                                                    observer_gains, dt)
            disturbance_estimate = np.where(observed, estimate, 0.0)
        state = semi_implicit_euler_step(state, command.thrust, tau, torque_disturbance, params,
                                         dt)
        if progress is not None and k + 1 in progress_marks:
            progress((k + 1) / steps)
    return recorder.result(offsets_array, diverged_at_s)


def _simulate_compiled(state: QuadState, graph: Graph, offsets: np.ndarray, trajectory: Leader,
                       gains: ConsensusGains, scheme: str, limits: ActuatorLimits | None,
                       params: QuadrotorParams, steps: int, dt: float, period: float,
                       observed: np.ndarray, disturbance: Disturbance | None,
                       attitude_gains: AttitudeGains, observer_gains: ObserverGains,
                       yaw: np.ndarray, differentiator_tc_s: float, every: int,
                       progress: Callable[[float], None] | None) -> ClosedLoopResult:
    """:func:`simulate_closed_loop` on the compiled kernel (arguments already checked)."""
    n = state.n
    rows = vehicle_rows(n, gains, scheme, attitude_gains, observer_gains, observed, params, yaw)
    offset_mean = np.broadcast_to(np.add.reduce(offsets, axis=0) / len(offsets), (n, 3)).copy()
    series, times, leader_positions, diverged_at_s = run_compiled(
        state.positions, state.velocities, graph, offsets, offset_mean, trajectory, rows,
        limits, params.g, steps, dt, period, disturbance, differentiator_tc_s, every, progress)
    return ClosedLoopResult(
        times=times, leader_positions=leader_positions, diverged_at_s=diverged_at_s,
        error_norms=formation_error_norms(series["positions"], offsets, leader_positions),
        **series)
