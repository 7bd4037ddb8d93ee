"""``ftf-offboard check CONFIG.toml``: validate a config and print what it describes.

Nothing connects, unless ``--live`` asks to hear the vehicles (:mod:`ftf_offboard.check_live`). The report lists the vehicles, the graph (connected? who hears the leader?),
the offsets Δ_i, the gains, the limits and the settling times: the paper's bound (25) for the
vehicles' observer where one exists, and, for the consensus law (10), whose fixed settling
time T* the paper proves but gives no formula for, the time the graph's slowest mode
λ_min(L + B) implies (with a plain warning when it is small: long rings, few pins) and a
*measured* convergence time of (10) on a double-integrator model sampled at the control rate.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Iterator

import numpy as np

from ftf_offboard import aio
from ftf_offboard.margins import (
    HORIZONTAL_AXIS,
    VERTICAL_AXIS,
    graph_eigenvalues,
    linearized_gains,
    loop_margins,
    mode_time_constant,
)
from ftf_offboard.check_live import DEFAULT_LIVE_WAIT_S, MAX_LIVE_WAIT_S, live_lines, unplaced_message
from ftf_offboard.config import FlightConfig, VehicleConfig, load_config
from ftf_offboard.errors import UsageError
from ftf_offboard.laws import (
    ActuatorLimits,
    ConsensusGains,
    Graph,
    ObserverGains,
    consensus_acceleration,
    limit_acceleration,
    observer_settling_bound,
)
from ftf_offboard.metrics import convergence_time, formation_error_norms
from ftf_offboard.model import PAPER_DISTURBANCE_RATE_BOUND_NMPS, QuadrotorParams
from ftf_offboard.slots import assign_slots, slot_points
from ftf_offboard.supervisor.link_outages import OUTAGE_WINDOW_S
from ftf_offboard.supervisor.listen import listen
from ftf_offboard.trajectories import RampedTrajectory, Trajectory

HOMES_KNOWN = "at rest at each vehicle's takeoff point"
"""How :func:`initial_positions` describes a start from every vehicle's configured home."""
DEFAULT_THRESHOLD_M = 0.05
"""Formation error ‖e_i‖ below which a vehicle counts as converged, metres."""
DEFAULT_HORIZON_S = 60.0
"""Length of the measurement run, seconds."""
MAX_HORIZON_S = 3600.0
"""Longest measurement run ``--horizon`` accepts, seconds."""
SLOW_MODE_EIGENVALUE = 0.1
"""λ_min(L + B) below which ``check`` warns that the graph's slow mode sets the formation time:
a tenth of one pin per vehicle (a 3-vehicle path pinned at one end has 0.198; a ring with one pin
0.052 at 10 vehicles, 0.0034 at 50: λ_min falls as 1/n²)."""


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare ``check``'s arguments."""
    parser.add_argument("config", help="the TOML flight config to check")
    parser.add_argument(
        "--offline", action="store_true",
        help="skip the checks that touch this machine (binding udpin ports, serial devices)",
    )
    parser.add_argument(
        "--threshold", type=float, default=DEFAULT_THRESHOLD_M, metavar="M",
        help=f"formation error for the measured convergence time, metres (default {DEFAULT_THRESHOLD_M})",
    )
    parser.add_argument(
        "--horizon", type=float, default=DEFAULT_HORIZON_S, metavar="S",
        help=f"length of the measurement run, seconds (default {DEFAULT_HORIZON_S:g})",
    )
    parser.add_argument(
        "--live", type=float, nargs="?", const=DEFAULT_LIVE_WAIT_S, default=None, metavar="S",
        help=f"also listen to the vehicles on the config's links for up to S seconds (default "
             f"{DEFAULT_LIVE_WAIT_S:g}) and print their positions, separations and slot assignment; "
             "nothing is sent but stream requests; exit code 1 if a vehicle is not heard",
    )


def run(args: argparse.Namespace) -> int:
    """Validate ``args.config`` (UsageError on the first problem) and print the report."""
    if not (math.isfinite(args.threshold) and args.threshold > 0.0):
        raise UsageError(f"--threshold: expected a number > 0, got {args.threshold:g}")
    if not (math.isfinite(args.horizon) and 0.0 < args.horizon <= MAX_HORIZON_S):
        raise UsageError(f"--horizon: expected a number in (0, {MAX_HORIZON_S:g}], got {args.horizon:g}")
    if args.live is not None:
        if args.offline:
            raise UsageError("--live: listens on the config's links, which --offline leaves alone; give one of them")
        if not (math.isfinite(args.live) and 0.0 < args.live <= MAX_LIVE_WAIT_S):
            raise UsageError(f"--live: expected a wait in (0, {MAX_LIVE_WAIT_S:g}] s, got {args.live:g}")
    config = load_config(args.config, probe_ports=not args.offline)
    probed = "not checked (--offline)" if args.offline else "udpin ports free, serial devices present"
    for line in report_lines(config, threshold_m=args.threshold, horizon_s=args.horizon, connections=probed):
        print(line)
    if args.live is None:
        return 0
    heard = aio.run(listen(config, args.live))
    for line in live_lines(config, heard, args.live):
        print(line, flush=True)
    problem = unplaced_message(config, heard, args.live)
    if problem is not None:
        print(f"ftf-offboard: {problem}", file=sys.stderr)
        return 1
    return 0


def initial_positions(config: FlightConfig) -> tuple[np.ndarray, str]:
    """Start of the measurement run and how it was chosen, (n, 3) ENU metres.

    Each vehicle at its takeoff point when every vehicle's ``origin_enu_m`` is configured,
    otherwise all of them at (0, 0, takeoff altitude): the start is then unknown until the
    vehicles connect, and one common point is the case where every offset is fully wrong.
    """
    climb = np.array([0.0, 0.0, config.takeoff_altitude_m])
    origins = [v.origin_enu_m for v in config.vehicles]
    if all(o is not None for o in origins):
        return np.array(origins, dtype=float) + climb, HOMES_KNOWN
    return np.tile(climb, (len(config.vehicles), 1)), "at rest, all at (0, 0, takeoff altitude)"


def _limited(mu: np.ndarray, vehicles: tuple[VehicleConfig, ...]) -> np.ndarray:
    """μ saturated with each vehicle's own actuator limits (one call per distinct limits)."""
    out = np.empty_like(mu)
    groups: dict[ActuatorLimits, list[int]] = {}
    for k, vehicle in enumerate(vehicles):
        groups.setdefault(vehicle.actuator_limits, []).append(k)
    for limits, rows in groups.items():
        out[rows] = limit_acceleration(mu[rows], limits)
    return out


def measured_convergence_time(
    config: FlightConfig, start: np.ndarray, threshold_m: float, horizon_s: float, saturate: bool
) -> float | None:
    """Convergence time of (10) on p̈_i = μ_i, μ held over each control period (exact
    zero-order-hold integration at ``control_rate_hz``), from rest at ``start``.

    Returns the time after which max_i ‖e_i‖ (11) stays below ``threshold_m`` until
    ``horizon_s``, or None. ``saturate`` applies each vehicle's actuator limits to μ.
    """
    dt = 1.0 / config.control_rate_hz
    steps = int(math.ceil(horizon_s / dt))
    positions, velocities = start.astype(float).copy(), np.zeros_like(start, dtype=float)
    times, errors = np.empty(steps + 1), np.empty(steps + 1)
    for k in range(steps + 1):
        t = k * dt
        leader_p, leader_v, leader_a = config.leader.sample(t)
        times[k] = t
        errors[k] = formation_error_norms(positions, config.offsets, leader_p).max()
        mu = consensus_acceleration(
            positions, velocities, config.graph, config.offsets, leader_p, leader_v, leader_a,
            config.gains, config.scheme,
        )
        if saturate:
            mu = _limited(mu, config.vehicles)
        positions = positions + velocities * dt + 0.5 * mu * dt * dt
        velocities = velocities + mu * dt
    return convergence_time(times, errors, threshold_m)


def _vector(v: np.ndarray | tuple[float, ...]) -> str:
    """A 3-vector as ``(+x.xxx, +y.yyy, +z.zzz)``, with −0 shown as +0."""
    return "(" + ", ".join(f"{c + 0.0:+.3f}" for c in np.round(np.asarray(v, dtype=float), 9)) + ")"


def _vehicle_lines(config: FlightConfig) -> Iterator[str]:
    """One line per vehicle: link, ids, thrust and tilt, frame origin."""
    yield f"vehicles ({len(config.vehicles)}):"
    for v in config.vehicles:
        origin = _vector(v.origin_enu_m) if v.origin_enu_m is not None else "measured at connect (GPS)"
        limits = v.actuator_limits
        yield (
            f"  {v.name}: {v.url} sysid {v.system_id} compid {v.component_id} {v.autopilot}{' signed' if v.signing_key else ''}; "
            f"thrust hover {v.hover_thrust:g} in [{v.min_thrust:g}, {v.max_thrust:g}]; "
            f"μ limits: tilt {math.degrees(limits.max_tilt_rad):.1f}°, |μ+g| ≤ {limits.max_accel_mps2:.3g} m/s², "
            f"μz+g ≥ {limits.min_vertical_accel_mps2:.3g} m/s²; local origin {origin}"
        )


def _graph_lines(config: FlightConfig) -> Iterator[str]:
    """The follower graph: connectivity, leader pins, edges, neighbours."""
    graph, names = config.graph, config.names
    components = len(np.unique(graph.components())) if graph.n else 0
    connected = "yes" if graph.is_connected() else f"no ({components} components, each with a pinned follower)"
    yield f"graph: {graph.n} followers, {graph.edges_i.size} edges; connected: {connected}"
    pinned = [f"{names[k]} (b={graph.pins[k]:g})" for k in np.flatnonzero(graph.pins > 0)]
    yield f"  sees the leader (b_i > 0): {', '.join(pinned)}"
    yield "  every follower has a path to the leader: yes (Assumption 3)"
    edges = [
        f"{names[i]}–{names[j]} (a={w:g})" for i, j, w in zip(graph.edges_i, graph.edges_j, graph.weights)
    ]
    yield f"  edges: {', '.join(edges) if edges else 'none'}"
    for k, name in enumerate(names):
        neighbours = ", ".join(names[j] for j in graph.neighbours(k)) or "none"
        yield f"  {name}: neighbours {neighbours}"


def _describe(leader: Trajectory) -> str:
    """A trajectory's kind and parameters, numbers in short form."""
    if isinstance(leader, RampedTrajectory):
        ramp = (f"speed ramped from rest over {leader.ramp_s:g} s" if leader.ramp_s > 0.0
                else "full speed at once")
        end = "" if leader.end_s is None else f", back to rest by t = {leader.end_s:g} s"
        return f"{_describe(leader.inner)}; {ramp}{end}"
    if not dataclasses.is_dataclass(leader):
        return repr(leader)

    def text(value: object) -> str:
        if isinstance(value, float):
            return f"{value:.6g}"
        if isinstance(value, tuple):
            return "(" + ", ".join(text(v) for v in value) + ")"
        return "unbounded" if value is None else str(value)

    fields = ", ".join(f"{f.name} {text(getattr(leader, f.name))}" for f in dataclasses.fields(leader) if f.repr)
    return f"{type(leader).__name__}: {fields}"


def _slot_lines(config: FlightConfig) -> Iterator[str]:
    """Which vehicle takes which slot at the formation's start, from the configured homes."""
    if not config.assign_slots:
        yield "slots: as configured (formation.assign_slots = false)"
        return
    start, how = initial_positions(config)
    if how != HOMES_KNOWN:
        yield "slots: assigned at the formation's start, from where the vehicles hover (least total squared travel)"
        return
    assignment = assign_slots(start, slot_points(config.offsets, config.leader.sample(0.0)[0]))
    names = config.names
    pairs = ", ".join(f"{name} → {names[k]}'s" for name, k in zip(names, assignment.slots))
    yield (f"slots from the configured homes (least total squared travel, {assignment.squared_travel_m2:.3g} m² "
           f"against {assignment.configured_squared_travel_m2:.3g} m² as listed): {pairs}")


def _formation_lines(config: FlightConfig) -> Iterator[str]:
    """The offsets Δ_i and the leader."""
    yield f"formation: {config.formation_shape}; offsets Δ_i (ENU m, x East, y North, z Up):"
    for name, offset in zip(config.names, config.offsets):
        yield f"  {name}: {_vector(offset)}"
    yield from _slot_lines(config)
    yield f"leader: {_describe(config.leader)}"
    flight = "until Ctrl-C" if config.duration_s is None else f"{config.duration_s:g} s"
    yield f"mission: takeoff to {config.takeoff_altitude_m:g} m, formation flight {flight}, logs in {config.log_dir}/"
    origin = config.origin
    yield "origin: " + (
        f"lat {origin.lat_deg:.9g}°, lon {origin.lon_deg:.9g}°, {origin.alt_m:g} m AMSL" if origin is not None
        else "the first vehicle's first global position"
    )
    if config.mqtt is not None:
        yield f"mqtt: {config.mqtt.broker}, topics under {config.mqtt.topics.root}/"


def _control_lines(config: FlightConfig) -> Iterator[str]:
    """Scheme, rate, gains and exponents, yaw, safety, failsafe."""
    g = config.gains
    yield f"control: scheme {config.scheme} at {config.control_rate_hz:g} Hz"
    yield (
        f"  gains (10): kp {g.kp:g}, kd {g.kd:g}, α1 {g.alpha1:g}, α2 {g.alpha2:.4g}, "
        f"α1' {g.alpha1_prime:g}, α2' {g.alpha2_prime:.4g}"
    )
    yaw = config.yaw
    yaw_text = f"fixed, ψ_d = {math.degrees(yaw.yaw_rad):g}° ENU" if yaw.policy == "fixed" else yaw.policy
    yield f"  yaw: {yaw_text}"
    yield f"  ψ_d turns at most {math.degrees(yaw.max_rate_rad_s):g}°/s"
    s = config.safety
    yield (
        f"safety: geofence {_vector(s.geofence_min_m)} to {_vector(s.geofence_max_m)} m, "
        f"min altitude {s.min_altitude_m:g} m, max tilt {math.degrees(s.max_tilt_rad):g}°, "
        f"max speed {s.max_speed_mps:g} m/s, vehicles at least {s.min_separation_m:g} m apart "
        f"(closer: {s.separation_action})"
    )
    yield (f"mission end: hold at rest {config.settle_s:g} s, land once every vehicle is slower than "
           f"{config.rest_speed_mps:g} m/s")
    f = config.failsafe
    yield (f"failsafe: telemetry stale after {f.telemetry_timeout_s:g} s; cut-off followers: {f.on_disconnect}; "
           f"link loss over {f.link_loss_window_s:g} s reported from {f.link_loss_warn_fraction:.0%}, "
           f"landed from {f.link_loss_land_fraction:.0%}; outages of {f.link_outage_s:g} s landed at "
           f"{f.link_outages_to_land} within {OUTAGE_WINDOW_S:g} s; "
           f"telemetry age on arrival reported from {f.link_age_warn_s:g} s, "
           f"landed from {f.link_age_land_s:g} s")


def _settling_lines(config: FlightConfig, threshold_m: float, horizon_s: float) -> Iterator[str]:
    """What the theory bounds, and what it does not (measured instead, and labelled so)."""
    start, how = initial_positions(config)
    leader_start = config.leader.sample(0.0)[0]
    spread = float(np.abs(start - leader_start).sum())
    yield "settling times:"
    yield from formation_time_lines(config.graph, config.gains, config.scheme,
                                    float(formation_error_norms(start, config.offsets,
                                                                leader_start).max()),
                                    threshold_m)
    yield (
        "  consensus (10), Theorem 1: settles by a fixed time T* independent of the initial state; "
        "the paper gives no closed-form T* for (10), so none is printed."
    )
    yield (
        f"  MEASURED, not a bound: (10) on a double integrator at {config.control_rate_hz:g} Hz, "
        f"{how}, X(0) = {spread:.3g} m, until max ‖e_i‖ < {threshold_m:g} m within {horizon_s:g} s:"
    )
    for label, saturate in (("the law alone", False), ("with each vehicle's μ limits", True)):
        t = measured_convergence_time(config, start, threshold_m, horizon_s, saturate)
        yield f"    {label}: " + (f"{t:.2f} s" if t is not None else f"not converged within {horizon_s:g} s")
    gains = ObserverGains()
    params = QuadrotorParams()
    rate_bound = float(np.max(PAPER_DISTURBANCE_RATE_BOUND_NMPS / np.asarray(params.inertia)))
    bound = observer_settling_bound(gains, rate_bound)
    yield (
        f"  disturbance observer (24), on the vehicle (built-in simulator's firmware, gains "
        f"ρ1 {gains.rho1:g}, ρ2 {gains.rho2:g}, ρ3 {gains.rho3:g}, α {gains.alpha:g}; Table 1 disturbances, "
        f"L2 = {rate_bound:.4g} rad/s³): T_f ≤ {bound:.3g} s (bound (25), as reconstructed in laws.observer_settling_bound)"
    )
    yield (
        "  attitude loop (27): fixed-time by Theorem 2, no closed-form bound in the paper; "
        "PX4 vehicles use their own attitude controller."
    )


def formation_time_lines(graph: Graph, gains: ConsensusGains, scheme: str,
                         initial_error_m: float, threshold_m: float) -> Iterator[str]:
    """How long the graph makes a formation take: λ_min(L + B), the time constant of that mode
    under (10) linearized at unit error, the time from ``initial_error_m`` (max ‖e_i(0)‖) to
    ``threshold_m`` it implies, and a plain warning when λ_min < :data:`SLOW_MODE_EIGENVALUE`."""
    eigenvalues = graph_eigenvalues(graph)
    kp, kd = linearized_gains(gains, scheme)
    slowest = float(eigenvalues[0])
    tau = mode_time_constant(slowest, kp, kd)
    ratio = max(initial_error_m / threshold_m, 1.0)
    yield (f"  formation time, set by the graph: λ_min(L + B) = {slowest:.4g} (λ_max {eigenvalues[-1]:.4g}); "
           f"its mode decays with time constant ≈ {tau:.3g} s under (10) linearized at unit error, so "
           f"max ‖e_i‖ from {initial_error_m:.3g} m to {threshold_m:g} m takes ≈ {tau * math.log(ratio):.3g} s "
           "(τ·ln(e0/threshold), an estimate, not a bound)")
    if slowest < SLOW_MODE_EIGENVALUE:
        yield (f"  SLOW: the slow mode of L + B sets the time. λ_min = {slowest:.4g} is below "
               f"{SLOW_MODE_EIGENVALUE:g} because of a long chain or ring between the pinned followers "
               f"({int(np.count_nonzero(graph.pins > 0))} of {graph.n} pinned); pin more followers or add "
               "edges across the graph to raise λ_min — higher gains only speed up the fast modes.")


def _inner_loop_lines(config: FlightConfig) -> Iterator[str]:
    """The inner loop the law is tuned for, λ(L + B), and each mode's margins against it."""
    inner = config.inner_loop
    model = inner.model
    thrust_delay = "" if model.thrust_delay_s is None else f", thrust dead time {model.thrust_delay_s:g} s"
    yield (f"inner loop: {inner.preset} (dead time {model.delay_s:g} s, tilt lag {model.tilt_time_constant_s:g} s, "
           f"thrust lag {model.thrust_time_constant_s:g} s{thrust_delay}), prediction {'on' if inner.predict else 'off'}, "
           f"disturbance observer {'on' if config.observer is not None else 'off'}, velocity "
           + (f"corrected to the positions over {inner.velocity_window_s:g} s" if inner.velocity_window_s > 0 else "as reported"))
    eigenvalues = graph_eigenvalues(config.graph)
    yield (f"  λ(L + B): {', '.join(f'{v:.4g}' for v in eigenvalues)} (λ_min {eigenvalues[0]:.4g}: the slowest mode "
           f"sets the formation's convergence; λ_max {eigenvalues[-1]:.4g}: the fastest sets the margins)")
    kp, kd = linearized_gains(config.gains, config.scheme)
    period = 1.0 / config.control_rate_hz
    for label, predict in (("with prediction", True), ("without", False)):
        if label == "with prediction" and not inner.predict:
            continue
        parts, unstable = [], []
        for axis_label, axis in (("horizontal", HORIZONTAL_AXIS), ("vertical", VERTICAL_AXIS)):
            margins = loop_margins(float(eigenvalues[-1]), kp, kd, model, period, predict, axis)
            phase = "n/a" if margins.phase_margin_deg is None else f"{margins.phase_margin_deg:.0f}°"
            gain = "∞" if margins.gain_margin is None else f"{margins.gain_margin:.2f}"
            parts.append(f"{axis_label} phase margin {phase}, gain margin {gain}")
            if margins.gain_margin is not None and margins.gain_margin <= 1.0:
                unstable.append(axis_label)
        verdict = "" if not unstable else \
            f" — UNSTABLE ({' and '.join(unstable)}): expect a limit cycle at the tilt or thrust limit"
        yield f"  fastest mode {label}: {'; '.join(parts)}{verdict}"


def report_lines(config: FlightConfig, threshold_m: float = DEFAULT_THRESHOLD_M,
                 horizon_s: float = DEFAULT_HORIZON_S, connections: str = "not checked") -> Iterator[str]:
    """The whole ``check`` report, line by line; ``connections`` says what was probed."""
    yield f"{config.source}: valid"
    yield f"connections: {connections}"
    yield from _vehicle_lines(config)
    yield from _graph_lines(config)
    yield from _formation_lines(config)
    yield from _control_lines(config)
    yield from _inner_loop_lines(config)
    yield from _settling_lines(config, threshold_m, horizon_s)
