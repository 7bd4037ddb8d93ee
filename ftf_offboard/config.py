"""The flight config: TOML in, a validated :class:`FlightConfig` out, before anything connects.

``load_config(path)`` parses the file with :mod:`tomllib`, checks every field (type, range,
unknown keys, the graph's Assumption 3, connection URLs, ports already in use) and raises
:class:`~ftf_offboard.errors.UsageError` with one line ``FILE: FIELD: what was expected`` on
the first problem. TOML carries human units (degrees, compass headings); the dataclasses carry
SI units and the paper's frame (radians, ENU yaw). The schema is documented in docs/config.md.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ftf_offboard.bus.bridge_address import BrokerAddress, parse_broker_url
from ftf_offboard.bus.topics import Topics
from ftf_offboard.config_fields import POSITIVE, UNIT_OPEN, Range, Table
from ftf_offboard.errors import UsageError
from ftf_offboard.formation import SHAPES, followers_without_leader_path, graph_from_edges, shape_offsets
from ftf_offboard.frames import GeodeticOrigin
from ftf_offboard.laws.consensus import SCHEMES, ConsensusGains
from ftf_offboard.laws.graph import Graph
from ftf_offboard.laws.inner_loop import INNER_LOOP_PRESETS, InnerLoopModel
from ftf_offboard.laws.observer import ObserverGains
from ftf_offboard.laws.thrust import STANDARD_GRAVITY_MPS2, ActuatorLimits
from ftf_offboard.mavlink.connection import ConnectionSpec, parse_connection_url
from ftf_offboard.preflight import check_connections_available, check_plan_fits_safety
from ftf_offboard.trajectories import (
    CircleTrajectory,
    HoldTrajectory,
    LemniscateTrajectory,
    LineTrajectory,
    RampedTrajectory,
    Trajectory,
    WaypointTrajectory,
    ramped,
)

AUTOPILOTS = ("px4", "ardupilot")
"""Autopilots the schema accepts; the supervisor flies ``px4`` (ArduPilot's adapter is next)."""

YAW_POLICIES = ("fixed", "along_track", "hold_initial")
"""``fixed``: one heading for all; ``along_track``: face the leader's velocity;
``hold_initial``: keep each vehicle's heading at the start."""

DISCONNECT_POLICIES = ("repin", "land")
"""What happens to followers cut off from the leader when a vehicle leaves the formation:
``repin`` pins one of them to the leader (b = the lost pin's weight), ``land`` lands them."""

LEADER_KEYS: dict[str, tuple[str, ...]] = {
    "hold": ("position", "duration_s"),
    "line": ("start", "velocity_mps", "duration_s", "ramp_s", "start_at_full_speed"),
    "circle": ("center", "radius_m", "angular_rate_rad_s", "phase_deg", "duration_s", "ramp_s", "start_at_full_speed"),
    "lemniscate": ("center", "half_width_m", "angular_rate_rad_s", "phase_deg", "duration_s", "ramp_s",
                   "start_at_full_speed"),
    "waypoints": ("points", "speed_mps"),
}
"""Each leader ``kind`` and the keys it takes besides ``kind``."""
LEADER_KINDS = tuple(LEADER_KEYS)
SHAPE_KEYS: dict[str, tuple[str, ...]] = {
    "polygon": ("radius_m", "spacing_m", "first_vertex_bearing_deg"),
    "line": ("spacing_m", "rows_heading_deg"),
    "grid": ("spacing_m", "rows_heading_deg", "columns"),
}
"""Each formation ``shape`` and the keys it takes besides ``shape``."""
RENAMED_SHAPE_ANGLES = {
    "first_angle_deg": ("first_vertex_bearing_deg", "a compass bearing from the centre"),
    "heading_deg": ("rows_heading_deg", "a compass heading of the line or the rows"),
}
"""``[formation]`` angles that were degrees from East counter-clockwise, and the compass-degree
keys (0 North, clockwise, as every key named heading) that replace them."""
TOPOLOGIES = ("path", "ring", "complete")
TELEMETRY_STREAMS = ("all", "needed")
"""``[control] telemetry_streams``: "all" leaves the autopilot's default streams as they are (and
asks for ATTITUDE and LOCAL_POSITION_NED at the control rate); "needed" also slows or stops the
ones the formation reads little of or not at all (``Autopilot.needed_stream_rates_hz``)."""
TOP_LEVEL_TABLES = (
    "mission", "origin", "vehicles", "formation", "leader", "control", "safety", "failsafe", "mqtt",
)

MAX_DURATION_S = 86_400.0
"""Longest flight or leader duration accepted, seconds (one day: a typo, not a mission)."""
DURATION_RANGE = Range(0.0, MAX_DURATION_S, low_open=True)
MAX_LEADER_ANGULAR_RATE_RAD_S = 100.0
"""Bound on a periodic leader's |ω|, rad/s: far beyond any flyable formation (the safety
checks refuse much less), but it keeps every derived speed and acceleration finite."""
LEADER_ANGULAR_RATE_RANGE = Range(-MAX_LEADER_ANGULAR_RATE_RAD_S, MAX_LEADER_ANGULAR_RATE_RAD_S)
MAX_SIZE_M = 100_000.0
"""Bound on a formation's or a leader curve's size (radius, spacing, half-width), metres: no
formation is 100 km across, and it keeps the pre-flight plan checks' numbers finite."""
SIZE_RANGE = Range(0.0, MAX_SIZE_M, low_open=True)

MAX_GEOFENCE_M = 10_000.0
"""Bound on every geofence coordinate, metres: a box 20 km wide is no fence at all beyond it
(±1e308 once switched the geofence off)."""
GEOFENCE_RANGE = Range(-MAX_GEOFENCE_M, MAX_GEOFENCE_M)
ALTITUDE_RANGE = Range(-1_000.0, 10_000.0)
"""Altitudes (formation z, AMSL), metres."""
MAX_TELEMETRY_TIMEOUT_S = 5.0
"""Longest telemetry timeout, s: beyond it the formation would fly on positions seconds old
(PX4's own COM_OF_LOSS_T defaults to 1 s)."""
MAX_GAIN = 1_000.0
"""Bound on kp, kd and the graph's weights a_ij, b_i: the paper's gains are 3.5 and 4.5, its
weights 1; beyond it (10) saturates every tick."""
MAX_ALPHA1_PRIME = 10.0
MAX_SPEED_LIMIT_MPS = 100.0
"""Bound on safety.max_speed_mps: no multicopter formation flies faster (the supervisor also
drops telemetry above it as implausible)."""
MAX_ACCEL_LIMIT_MPS2 = 100.0
"""Bound on the acceleration limits, m/s² (about 10 g)."""
ANGLE_RANGE = Range(-360.0, 360.0)
"""Angles in degrees (phases, headings)."""
LINK_OUTAGE_FRACTION = 0.5
"""Default ``link_outage_s`` as a fraction of ``telemetry_timeout_s``."""
LINK_AGE_WARN_FRACTION = 0.3
"""Default ``link_age_warn_s`` as a fraction of ``telemetry_timeout_s``."""
LINK_AGE_LAND_FRACTION = 0.5
"""Default ``link_age_land_s`` as a fraction of ``telemetry_timeout_s``."""

MIN_CONTROL_RATE_HZ = 2.0
"""PX4 leaves OFFBOARD when setpoints arrive slower than 2 Hz (COM_OF_LOSS_T proof of life)."""

DEFAULT_CONTROL_RATE_HZ = 50.0
DEFAULT_TELEMETRY_TIMEOUT_S = 0.5
DEFAULT_TAKEOFF_ALTITUDE_M = 2.0
DEFAULT_HOVER_THRUST = 0.5
"""PX4's MPC_THR_HOVER default: normalized thrust that holds altitude."""
DEFAULT_MIN_THRUST = 0.12
"""PX4's MPC_THR_MIN default."""
DEFAULT_MAX_THRUST = 1.0
"""PX4's MPC_THR_MAX default."""
DEFAULT_SAFETY_MAX_TILT_DEG = 60.0
DEFAULT_MAX_SPEED_MPS = 12.0
DEFAULT_MIN_ALTITUDE_M = 0.5
DEFAULT_LOG_DIR = "runs"
DEFAULT_LEADER_RAMP_S = 2.0
"""Seconds over which a line, circle or lemniscate leader speeds up from rest and slows to it:
the paper's 1 m/s leader then starts with at most 0.94 m/s² and 1.4 m/s³."""
DEFAULT_SETTLE_S = 2.0
"""At the end of the mission the formation holds at rest this long before landing, s."""
DEFAULT_REST_SPEED_MPS = 0.2
"""Landing starts only once every vehicle is slower than this, m/s (PX4's takeoff and landing
detectors judge rest at a similar speed)."""
DEFAULT_MIN_SEPARATION_M = 1.0
"""Two vehicles closer than this are a safety event, metres (centre to centre: the paper's
vehicle is 0.7 m across its rotors)."""
SEPARATION_ACTIONS = ("land", "warn")
"""What a separation below ``safety.min_separation_m`` does: land every vehicle, or report it."""
DEFAULT_YAW_RATE_DEG_S = 45.0
"""Fastest change of ψ_d, °/s: PX4's MPC_YAWRAUTO_MAX default."""


@dataclass(frozen=True)
class VehicleConfig:
    """One vehicle of the formation, in formation order (index i of every (n, ...) array).

    Attributes:
        name: unique name, used by the graph and the logs.
        url: the connection URL as written; ``connection`` is its parsed form. Several vehicles
            may share one URL, told apart by ``system_id``.
        system_id, component_id: MAVLink ids of the autopilot (PX4 SITL instance i: i + 1, 1).
        autopilot: one of :data:`AUTOPILOTS`.
        hover_thrust: normalized thrust that holds altitude, in (0, 1) (PX4 MPC_THR_HOVER).
        min_thrust, max_thrust: normalized thrust command range, 0 ≤ min < hover < max ≤ 1.
        actuator_limits: the limits the law saturates μ with for this vehicle: the tighter of
            ``control.limits`` and what the thrust range allows (g·max_thrust/hover ceiling,
            g·min_thrust/hover vertical floor) and this vehicle's tilt limit.
        origin_enu_m: where this vehicle's local frame origin lies in the formation ENU frame,
            metres; None: measured at connect from GLOBAL_POSITION_INT against the origin.
        signing_key: the 32-byte MAVLink 2 signing key of its connection (from
            ``signing_key_env`` or ``signing_key_file``), or None: unsigned. Never in ``repr``.
    """

    name: str
    url: str
    connection: ConnectionSpec
    system_id: int
    component_id: int
    autopilot: str
    hover_thrust: float
    min_thrust: float
    max_thrust: float
    actuator_limits: ActuatorLimits
    origin_enu_m: tuple[float, float, float] | None
    signing_key: bytes | None = field(default=None, repr=False)


@dataclass(frozen=True)
class YawConfig:
    """Yaw reference ψ_d of (23). ``yaw_rad`` is ENU (from East, counter-clockwise); used by
    ``fixed`` only. ``max_rate_rad_s``: ψ_d never turns faster (rad/s)."""

    policy: str
    yaw_rad: float
    max_rate_rad_s: float = math.radians(DEFAULT_YAW_RATE_DEG_S)


@dataclass(frozen=True)
class SafetyConfig:
    """Limits the supervisor watches; crossing one lands the formation.

    Attributes:
        geofence_min_m, geofence_max_m: corners of the allowed box, formation ENU frame, metres.
        min_altitude_m: lowest allowed z once airborne, metres (formation frame).
        max_tilt_rad: largest measured tilt, radians.
        max_speed_mps: largest measured speed, m/s.
        min_separation_m: smallest allowed distance between two flying vehicles, m.
        separation_action: one of :data:`SEPARATION_ACTIONS`.
    """

    geofence_min_m: tuple[float, float, float]
    geofence_max_m: tuple[float, float, float]
    min_altitude_m: float
    max_tilt_rad: float
    max_speed_mps: float
    min_separation_m: float = DEFAULT_MIN_SEPARATION_M
    separation_action: str = "land"


@dataclass(frozen=True)
class InnerLoopConfig:
    """``[control.inner_loop]``: the autopilot's inner loop and its compensation.

    Attributes:
        preset: the measured model the constants start from (``px4``; ``ideal`` = the paper's).
        model: dead time and lags from commanded to achieved acceleration.
        predict: evaluate (10) on the states predicted ``model.horizon_s`` ahead.
        velocity_window_s: window over which the reported velocity is made to agree with the
            reported positions, s (:class:`~ftf_offboard.supervisor.compensation.VelocityBias`);
            0 uses the velocity as reported.
    """

    preset: str
    model: InnerLoopModel
    predict: bool
    velocity_window_s: float


VELOCITY_WINDOW_BY_PRESET_S = {"px4": 0.25, "ideal": 0.0}
"""Default ``velocity_window_s`` per inner-loop preset, s: PX4's EKF2 velocity disagrees with its
positions (docs/inner-loop.md); the paper's ideal loop has exact states."""


@dataclass(frozen=True)
class TranslationalObserverConfig:
    """``[control.observer]``: the fixed-time disturbance observer (24) on the position axes.

    Attributes:
        gains: ρ1 (m^½/s^½·s⁻¹… per (24), on velocity in m/s), ρ2, ρ3 (m/s³), α.
        max_disturbance_mps2: cap on each axis of the estimate d̂, m/s².
    """

    gains: ObserverGains
    max_disturbance_mps2: float


DEFAULT_TRANSLATIONAL_OBSERVER = TranslationalObserverConfig(ObserverGains(rho1=3.0, rho2=1.5, rho3=1.0), 3.0)
"""Slow enough to leave the lag to the predictor, fast enough to follow what the drag model
misses as the leader turns (on real PX4 SIH: max‖e_i‖ over the last 10 s 0.25 m, against
0.32 m with half these gains); ρ3 = 1 m/s³ chatters d̂ by ρ3·dt = 0.02 m/s² at 50 Hz."""

MONITOR_ACTIONS = ("land", "warn")
"""What the convergence monitor does when the formation misses its deadline or sits on the
tilt limit: land every vehicle, or only report it."""


@dataclass(frozen=True)
class ConvergenceMonitorConfig:
    """``[safety.convergence]``: the live convergence monitor.

    Attributes:
        tolerance_m: max‖e_i‖ the formation must be within by ``deadline_s``, m.
        deadline_s: formation time by which it must be, s (``check`` predicts the time).
        saturation_window_s: window over which the tilt-limit fraction is measured, s.
        saturation_fraction: a vehicle whose command sits on the tilt limit for more than this
            fraction of the window is oscillating against it (or cannot follow the leader).
        action: one of :data:`MONITOR_ACTIONS`.
    """

    tolerance_m: float = 0.25
    deadline_s: float = 30.0
    saturation_window_s: float = 2.0
    saturation_fraction: float = 0.5
    action: str = "land"


@dataclass(frozen=True)
class FailsafeConfig:
    """``telemetry_timeout_s``: link age after which a vehicle leaves the formation;
    ``on_disconnect``: one of :data:`DISCONNECT_POLICIES`; ``link_loss_*``: the link-quality
    policy (:mod:`ftf_offboard.supervisor.link_quality`): the fraction of frames lost over
    ``link_loss_window_s`` that is reported, and the one that lands the vehicle;
    ``link_outage_s``, ``link_outages_to_land``, ``link_age_*_s``: bursts and old telemetry
    (:mod:`ftf_offboard.supervisor.link_outages`), clock seconds; their defaults are
    :data:`LINK_OUTAGE_FRACTION`, :data:`LINK_AGE_WARN_FRACTION` and
    :data:`LINK_AGE_LAND_FRACTION` of the telemetry timeout."""

    telemetry_timeout_s: float
    on_disconnect: str
    link_loss_warn_fraction: float = 0.1
    link_loss_land_fraction: float = 0.5
    link_loss_window_s: float = 0.5
    link_outage_s: float = 0.25
    link_outages_to_land: int = 3
    link_age_warn_s: float = 0.15
    link_age_land_s: float = 0.25


@dataclass(frozen=True)
class MqttConfig:
    """The MQTT bus (docs/mqtt.md): the broker and the topics of this fleet."""

    broker: BrokerAddress
    topics: Topics


@dataclass(frozen=True, eq=False)
class FlightConfig:
    """Everything ``ftf-offboard fly`` needs, validated.

    Attributes:
        source: the config file.
        vehicles: the formation's vehicles; index i everywhere below.
        graph: follower graph a_ij and leader pins b_i of (10).
        offsets: (n, 3) formation offsets Δ_i, ENU metres.
        formation_shape: the shape that produced ``offsets`` ("offsets" when explicit).
        leader: the leader trajectory p_d(t).
        gains: gains and exponents of (10).
        scheme: one of the laws' ``SCHEMES``.
        control_rate_hz: rate of the control tick and of the setpoint stream.
        yaw: yaw reference policy.
        limits: the config's ``control.limits`` (each vehicle's own are in ``actuator_limits``).
        safety, failsafe: see their classes.
        takeoff_altitude_m: altitude (formation frame z) all vehicles climb to before the formation.
        duration_s: flight time after takeoff, seconds; None: until Ctrl-C.
        log_dir: directory where each run gets its own sub-directory.
        origin: formation geodetic origin; None: the first vehicle's first global position.
        mqtt: the MQTT bus, or None when the config has no ``[mqtt]`` table.
        inner_loop: the autopilot's inner loop as the position law sees it, and whether to
            predict through it (``[control.inner_loop]``).
        observer: the translational disturbance observer (``[control.observer]``), or None.
        monitor: the live convergence monitor (``[safety.convergence]``).
        assign_slots: the vehicles take the slots of least total squared travel at the
            formation's start (``[formation] assign_slots``); False: vehicle i flies Δ_i.
        settle_s: at the mission's end the formation holds at rest this long before landing, s.
        rest_speed_mps: landing starts only once every vehicle is slower than this, m/s.
        telemetry_streams: one of :data:`TELEMETRY_STREAMS`.
    """

    source: Path
    vehicles: tuple[VehicleConfig, ...]
    graph: Graph
    offsets: np.ndarray
    formation_shape: str
    leader: Trajectory
    gains: ConsensusGains
    scheme: str
    control_rate_hz: float
    yaw: YawConfig
    limits: ActuatorLimits
    safety: SafetyConfig
    failsafe: FailsafeConfig
    takeoff_altitude_m: float
    duration_s: float | None
    log_dir: Path
    origin: GeodeticOrigin | None
    mqtt: MqttConfig | None
    inner_loop: InnerLoopConfig
    observer: TranslationalObserverConfig | None
    monitor: ConvergenceMonitorConfig
    assign_slots: bool = True
    settle_s: float = DEFAULT_SETTLE_S
    rest_speed_mps: float = DEFAULT_REST_SPEED_MPS
    telemetry_streams: str = "all"

    @property
    def names(self) -> tuple[str, ...]:
        """Vehicle names in formation order."""
        return tuple(v.name for v in self.vehicles)


def with_duration(config: FlightConfig, duration_s: float) -> FlightConfig:
    """``config`` flying ``duration_s`` seconds of formation (at most the leader's own), its
    leader brought to rest by then over the same ramp."""
    leader = config.leader
    if isinstance(leader, RampedTrajectory):
        leader = ramped(leader.inner, leader.ramp_s, duration_s, leader.ramp_start)
    else:
        leader = ramped(leader, 0.0, duration_s)
    return dataclasses.replace(config, leader=leader, duration_s=min(
        d for d in (duration_s, leader.duration_s) if d is not None))


def load_config(path: str | os.PathLike[str], *, probe_ports: bool = True) -> FlightConfig:
    """Read and validate the TOML config at ``path``.

    Also checks the planned flight against the safety limits and, with ``probe_ports`` (the
    default), that every ``udpin`` address can be bound and every serial device exists
    (:mod:`ftf_offboard.preflight`). Raises UsageError (one line).
    """
    source = Path(path)
    try:
        text = source.read_text(encoding="utf-8")
    except OSError as error:
        raise UsageError(f"{source}: cannot read the config: {error.strerror or error}") from None
    except UnicodeDecodeError as error:
        raise UsageError(f"{source}: cannot read the config: not UTF-8 text (byte {error.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise UsageError(f"{source}: TOML syntax error: {error}") from None
    config = parse_config(data, str(source))
    check_plan_fits_safety(config)
    if probe_ports:
        check_connections_available(config)
    return config


def parse_config(data: dict[str, object], source: str) -> FlightConfig:
    """Validate an already parsed TOML document field by field; ``source`` names it in errors.

    The checks that need the whole config (the planned flight against the safety limits) and
    the machine (ports, devices) are in :mod:`ftf_offboard.preflight`; :func:`load_config`
    runs them.
    """
    root = Table(source, "", data)
    root.expect_only(TOP_LEVEL_TABLES)
    mission = root.table("mission")
    takeoff_altitude_m = mission.number("takeoff_altitude_m", DEFAULT_TAKEOFF_ALTITUDE_M, POSITIVE)
    mission_duration_s = mission.optional_number("duration_s", DURATION_RANGE)
    log_dir = Path(mission.string("log_dir", DEFAULT_LOG_DIR))
    settle_s = mission.number("settle_s", DEFAULT_SETTLE_S, Range(0.0, 60.0))
    rest_speed_mps = mission.number("rest_speed_mps", DEFAULT_REST_SPEED_MPS, Range(0.0, 5.0, low_open=True))
    mission.finish()

    origin_table = root.table("origin")
    origin = _origin(origin_table) if "origin" in root else None
    control = root.table("control")
    limits = _actuator_limits(control.table("limits"))
    vehicles = _vehicles(root.tables("vehicles"), limits)
    names = tuple(v.name for v in vehicles)
    formation = root.table("formation", required=True)
    offsets, shape = _offsets(formation, names)
    graph = _graph(formation.table("graph", required=True), names)
    assign_slots = formation.boolean("assign_slots", True)
    formation.finish(_used_by_other_variants(SHAPE_KEYS, shape, "shape"))
    leader, ramp_s, ramp_start = _leader(root.table("leader", required=True))
    gains = _gains(control.table("gains"))
    scheme = control.string("scheme", "fixed_time", SCHEMES)
    rate_hz = control.number(
        "rate_hz", DEFAULT_CONTROL_RATE_HZ, Range(MIN_CONTROL_RATE_HZ, 1000.0, low_open=True)
    )
    telemetry_streams = control.string("telemetry_streams", "all", TELEMETRY_STREAMS)
    yaw = _yaw(control.table("yaw"))
    inner_loop = _inner_loop(control.table("inner_loop"), vehicles)
    observer = _translational_observer(control.table("observer"), inner_loop)
    control.finish()
    safety_table = root.table("safety")
    monitor = _convergence_monitor(safety_table.table("convergence"))
    safety = _safety(safety_table)
    failsafe = _failsafe(root.table("failsafe"), rate_hz)
    mqtt_table = root.table("mqtt")
    mqtt = _mqtt(mqtt_table, Path(source).stem) if "mqtt" in root else None

    leader = ramped(leader, ramp_s, mission_duration_s, ramp_start)
    duration_s = min((d for d in (mission_duration_s, leader.duration_s) if d is not None), default=None)
    return FlightConfig(
        source=Path(source), vehicles=vehicles, graph=graph, offsets=offsets, formation_shape=shape,
        leader=leader, gains=gains, scheme=scheme, control_rate_hz=rate_hz, yaw=yaw, limits=limits,
        safety=safety, failsafe=failsafe, takeoff_altitude_m=takeoff_altitude_m,
        duration_s=duration_s, log_dir=log_dir, origin=origin, mqtt=mqtt,
        inner_loop=inner_loop, observer=observer, monitor=monitor, assign_slots=assign_slots,
        settle_s=settle_s, rest_speed_mps=rest_speed_mps, telemetry_streams=telemetry_streams,
    )


def _origin(table: Table) -> GeodeticOrigin:
    """``[origin]``: the formation's geodetic origin (WGS-84 degrees, AMSL metres)."""
    origin = GeodeticOrigin(
        lat_deg=table.number("lat_deg", within=Range(-90.0, 90.0)),
        lon_deg=table.number("lon_deg", within=Range(-180.0, 180.0)),
        alt_m=table.number("alt_m", 0.0, ALTITUDE_RANGE),
    )
    table.finish()
    return origin


def _actuator_limits(table: Table) -> ActuatorLimits:
    """``[control.limits]``: saturation of μ before (23); defaults are ActuatorLimits'."""
    default = ActuatorLimits()
    max_tilt_deg = table.number(
        "max_tilt_deg", math.degrees(default.max_tilt_rad), Range(0.0, 90.0, low_open=True, high_open=True)
    )
    accel_range = Range(0.0, MAX_ACCEL_LIMIT_MPS2, low_open=True)
    max_accel = table.number("max_accel_mps2", default.max_accel_mps2, accel_range)
    min_vertical = table.number("min_vertical_accel_mps2", default.min_vertical_accel_mps2, accel_range)
    table.finish()
    if max_accel <= min_vertical:
        raise table.error("max_accel_mps2", f"expected more than min_vertical_accel_mps2 ({min_vertical:g})")
    return ActuatorLimits(math.radians(max_tilt_deg), max_accel, min_vertical)


def _vehicles(tables: list[Table], limits: ActuatorLimits) -> tuple[VehicleConfig, ...]:
    """``[[vehicles]]``: names unique, one (connection, system id) per vehicle."""
    vehicles: list[VehicleConfig] = []
    seen_names: dict[str, int] = {}
    seen_links: dict[tuple[ConnectionSpec, int], str] = {}
    for table in tables:
        vehicle = _vehicle(table, limits)
        if vehicle.name in seen_names:
            first = seen_names[vehicle.name]
            raise table.error("name", f"duplicate vehicle name {vehicle.name!r} (also vehicles[{first}])")
        seen_names[vehicle.name] = len(vehicles)
        link = (vehicle.connection, vehicle.system_id)
        if link in seen_links:
            raise table.error(
                "system_id",
                f"duplicate system id {vehicle.system_id} on {vehicle.url} (also vehicle {seen_links[link]!r}); "
                "vehicles sharing a connection need distinct system ids",
            )
        seen_links[link] = vehicle.name
        sharing = next((v for v in vehicles if v.connection == vehicle.connection), None)
        if sharing is not None and sharing.signing_key != vehicle.signing_key:
            raise table.error("signing_key_env" if "signing_key_env" in table else "signing_key_file",
                              f"vehicles sharing {vehicle.url} need the same signing key (also vehicle {sharing.name!r})")
        vehicles.append(vehicle)
    return tuple(vehicles)


def _vehicle(table: Table, limits: ActuatorLimits) -> VehicleConfig:
    """One ``[[vehicles]]`` table."""
    name = table.string("name")
    if not name or not all(c.isalnum() or c in "_-" for c in name):
        raise table.error("name", f"expected letters, digits, '_' or '-', got {name!r}")
    url = table.string("url")
    try:
        connection = parse_connection_url(url)
    except ValueError as error:
        raise table.error("url", str(error)) from None
    system_id = table.integer("system_id", within=Range(1, 255))
    component_id = table.integer("component_id", 1, Range(1, 255))
    autopilot = table.string("autopilot", "px4", AUTOPILOTS)
    hover = table.number("hover_thrust", DEFAULT_HOVER_THRUST, UNIT_OPEN)
    min_thrust = table.number("min_thrust", DEFAULT_MIN_THRUST, Range(0.0, hover, high_open=True))
    max_thrust = table.number("max_thrust", DEFAULT_MAX_THRUST, Range(hover, 1.0, low_open=True))
    max_tilt_deg = table.number(
        "max_tilt_deg", math.degrees(limits.max_tilt_rad), Range(0.0, 90.0, low_open=True, high_open=True)
    )
    origin_enu_m = table.optional_vector3("origin_enu_m")
    signing_key = _signing_key(table)
    if signing_key is not None and connection.scheme in ("serial", "tcp"):
        raise table.error("url", f"MAVLink 2 signing is supported on UDP connections only, not {connection.scheme} yet")
    table.finish()
    ceiling_mps2 = min(limits.max_accel_mps2, STANDARD_GRAVITY_MPS2 * max_thrust / hover)
    floor_mps2 = max(limits.min_vertical_accel_mps2, STANDARD_GRAVITY_MPS2 * min_thrust / hover)
    if ceiling_mps2 <= floor_mps2:
        raise table.error(
            "max_thrust",
            f"the thrust range leaves no room between a {floor_mps2:.3g} m/s² floor "
            f"and a {ceiling_mps2:.3g} m/s² ceiling",
        )
    own_limits = ActuatorLimits(
        max_tilt_rad=min(math.radians(max_tilt_deg), limits.max_tilt_rad),
        max_accel_mps2=ceiling_mps2,
        min_vertical_accel_mps2=floor_mps2,
    )
    return VehicleConfig(
        name=name, url=url, connection=connection, system_id=system_id, component_id=component_id,
        autopilot=autopilot, hover_thrust=hover, min_thrust=min_thrust, max_thrust=max_thrust,
        actuator_limits=own_limits, origin_enu_m=origin_enu_m, signing_key=signing_key,
    )


def _signing_key(table: Table) -> bytes | None:
    """``signing_key_env`` (an environment variable) or ``signing_key_file`` (its first line):
    64 hexadecimal digits, the 32-byte MAVLink 2 secret key. The key itself never appears in a
    message."""
    given = [key for key in ("signing_key_env", "signing_key_file") if key in table]
    if not given:
        return None
    if len(given) > 1:
        raise table.error("signing_key_file", "give signing_key_env or signing_key_file, not both")
    if given[0] == "signing_key_env":
        name = table.string("signing_key_env")
        text = os.environ.get(name)
        where = f"environment variable {name!r}"
        if text is None:
            raise table.error("signing_key_env", f"{where} is not set")
    else:
        text = _secret_file(table, "signing_key_file")
        where = repr(table.raw("signing_key_file"))
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        key = b""
    if len(key) != 32:
        raise table.error(given[0], f"{where} must hold 64 hexadecimal digits (a 32-byte MAVLink 2 signing key)")
    return key


def _offsets(formation: Table, names: tuple[str, ...]) -> tuple[np.ndarray, str]:
    """``[formation]``: a named ``shape`` or an explicit ``[formation.offsets]`` table."""
    count = len(names)
    if "offsets" in formation:
        formation.raw("shape", None)
        if "shape" in formation:
            raise formation.error("shape", "give either shape or [formation.offsets], not both")
        table = formation.table("offsets")
        offsets = np.array([table.vector3(name) for name in names])
        table.finish()
        return offsets, "offsets"
    if "shape" not in formation:
        expected = f"shape = one of {', '.join(SHAPES)}, or a [formation.offsets] table"
        raise formation.error("shape", f"missing field: expected {expected}")
    shape = formation.string("shape", choices=SHAPES)
    for old, (new, what) in RENAMED_SHAPE_ANGLES.items():
        if old in formation:
            value = formation.number(old, within=ANGLE_RANGE)
            raise formation.error(old, f"angles from East counter-clockwise are gone: use {new}, {what} "
                                       f"(0 North, 90 East), here {new} = {(90.0 - value) % 360.0:g}")
    spacing_m = formation.optional_number("spacing_m", SIZE_RANGE)
    radius_m = formation.optional_number("radius_m", SIZE_RANGE) if shape == "polygon" else None
    bearing_deg = formation.number("first_vertex_bearing_deg", 0.0, ANGLE_RANGE) if shape == "polygon" else 0.0
    rows_deg = formation.number("rows_heading_deg", 90.0, ANGLE_RANGE) if shape in ("line", "grid") else 90.0
    columns = formation.optional_integer("columns", Range(1, None)) if shape == "grid" else None
    if spacing_m is None and radius_m is None:
        needed = "radius_m or spacing_m" if shape == "polygon" else "spacing_m"
        raise formation.error(needed.split()[0], f"missing field: a {shape} needs {needed}")
    offsets = shape_offsets(
        shape, count, spacing_m=spacing_m, radius_m=radius_m, columns=columns,
        first_angle_rad=math.radians(90.0 - bearing_deg), heading_rad=math.radians(90.0 - rows_deg),
    )
    return offsets, shape


def _graph(table: Table, names: tuple[str, ...]) -> Graph:
    """``[formation.graph]``: ``edges`` (or a ``topology``) and ``pins``; Assumption 3 checked."""
    index = {name: k for k, name in enumerate(names)}
    if "edges" in table and "topology" in table:
        raise table.error("topology", "give either edges or topology, not both")
    if "weight" in table and "topology" not in table:
        raise table.error("weight", "weight is the a_ij of a topology's edges: with edges, give each edge its own")
    if "topology" in table:
        edges = _topology_edges(table, len(names))
    else:
        edges = _edge_list(table, index)
    pins_table = table.table("pins", required=True)
    pins = np.zeros(len(names))
    for name in list(pins_table.keys()):
        if name not in index:
            raise pins_table.error(name, f"unknown vehicle (expected one of {', '.join(names)})")
        pins[index[name]] = pins_table.number(name, within=Range(0.0, MAX_GAIN))
    table.finish()
    if not np.any(pins > 0):
        raise table.error("pins", "no follower is pinned to the leader (Assumption 3 needs at least one b_i > 0)")
    lost = followers_without_leader_path(len(names), edges, pins)
    if lost:
        raise table.error(None, f"follower {names[lost[0]]!r} has no path to the leader (Assumption 3)")
    return graph_from_edges(len(names), edges, pins)


def _topology_edges(table: Table, count: int) -> list[tuple[int, int, float]]:
    """The edges of a named topology over the vehicles in file order (a ring of 2 is a path),
    every one of weight a_ij = ``weight`` (default 1)."""
    topology = table.string("topology", choices=TOPOLOGIES)
    weight = table.number("weight", default=1.0, within=Range(0.0, MAX_GAIN, low_open=True))
    if topology == "complete":
        return [(i, j, weight) for i in range(count) for j in range(i + 1, count)]
    if topology == "ring" and count > 2:
        return [(k, (k + 1) % count, weight) for k in range(count)]
    return [(k, k + 1, weight) for k in range(count - 1)]


def _edge_list(table: Table, index: dict[str, int]) -> list[tuple[int, int, float]]:
    """``edges = [["a", "b"], ["b", "c", 2.0]]``: name pairs, optional weight a_ij (default 1)."""
    raw = table.raw("edges")
    expected = 'an array of edges like [["a", "b"], ["b", "c", 2.0]]'
    if not isinstance(raw, list):
        raise table.error("edges", f"expected {expected}")
    edges: list[tuple[int, int, float]] = []
    seen: set[frozenset[int]] = set()
    for k, edge in enumerate(raw):
        field = f"edges[{k}]"
        if not isinstance(edge, list) or len(edge) not in (2, 3) or not all(isinstance(e, str) for e in edge[:2]):
            raise table.error(field, f"expected [\"a\", \"b\"] or [\"a\", \"b\", weight], got {edge!r}")
        for end in edge[:2]:
            if end not in index:
                raise table.error(field, f"unknown vehicle {end!r} (expected one of {', '.join(index)})")
        i, j = index[edge[0]], index[edge[1]]
        if i == j:
            raise table.error(field, f"self-loop on {edge[0]!r}: an edge joins two different vehicles")
        if frozenset((i, j)) in seen:
            raise table.error(field, f"duplicate edge {edge[0]!r}–{edge[1]!r} (edges are undirected)")
        seen.add(frozenset((i, j)))
        weight = (table.check_number(field, edge[2], Range(0.0, MAX_GAIN, low_open=True), what="a weight")
                  if len(edge) == 3 else 1.0)
        edges.append((i, j, weight))
    return edges


def _leader(table: Table) -> tuple[Trajectory, float, bool]:
    """``[leader]``: ``kind`` and that kind's parameters (docs/config.md), and the seconds its
    speed ramps over at the start and the end (``ramp_s``; not for ``hold`` and ``waypoints``,
    which start and stop at rest already). The trajectory returned is not ramped yet."""
    kind = table.string("kind", choices=LEADER_KINDS)
    duration_s = table.optional_number("duration_s", DURATION_RANGE) if kind != "waypoints" else None
    rampable = "ramp_s" in LEADER_KEYS[kind]
    ramp_s = table.number("ramp_s", DEFAULT_LEADER_RAMP_S, Range(0.0, 600.0)) if rampable else DEFAULT_LEADER_RAMP_S
    ramp_start = not table.boolean("start_at_full_speed", False) if rampable else True
    if kind == "hold":
        trajectory: Trajectory = HoldTrajectory(table.vector3("position"), duration_s)
    elif kind == "line":
        trajectory = LineTrajectory(table.vector3("start"), table.vector3("velocity_mps"), duration_s)
    elif kind == "circle":
        trajectory = CircleTrajectory(
            table.vector3("center"), table.number("radius_m", within=SIZE_RANGE),
            _angular_rate(table),
            math.radians(table.number("phase_deg", 0.0, ANGLE_RANGE)), duration_s,
        )
    elif kind == "lemniscate":
        trajectory = LemniscateTrajectory(
            table.vector3("center"), table.number("half_width_m", within=SIZE_RANGE),
            _angular_rate(table), math.radians(table.number("phase_deg", 0.0, ANGLE_RANGE)), duration_s,
        )
    else:
        trajectory = _waypoints(table)
    table.finish(_used_by_other_variants(LEADER_KEYS, kind, "kind"))
    return trajectory, ramp_s, ramp_start


def _used_by_other_variants(variants: dict[str, tuple[str, ...]], chosen: str, selector: str) -> dict[str, str]:
    """Keys of the variants other than ``chosen`` (which may be none of them), each mapped to
    the variants that take it."""
    users: dict[str, list[str]] = {}
    for variant, keys in variants.items():
        for key in keys:
            if key not in variants.get(chosen, ()):
                users.setdefault(key, []).append(f"{selector} = {variant!r}")
    return {key: " or ".join(names) for key, names in users.items()}


def _angular_rate(table: Table) -> float:
    """``angular_rate_rad_s``: ω of a periodic leader, rad/s, non-zero (its sign sets the turn),
    at most :data:`MAX_LEADER_ANGULAR_RATE_RAD_S` in magnitude."""
    rate = table.number("angular_rate_rad_s", within=LEADER_ANGULAR_RATE_RANGE)
    if rate == 0.0:
        raise table.error("angular_rate_rad_s", "expected a non-zero rate (use kind = \"hold\" to stay put)")
    return rate


def _waypoints(table: Table) -> WaypointTrajectory:
    """``kind = "waypoints"``: ``points = [[x, y, z], ...]`` (≥ 2 distinct) and ``speed_mps``."""
    raw = table.raw("points")
    if not isinstance(raw, list) or len(raw) < 2:
        raise table.error("points", "expected an array of at least 2 points [[x, y, z], ...]")
    points = tuple(table.check_vector3(f"points[{k}]", p) for k, p in enumerate(raw))
    speed = table.number("speed_mps", within=POSITIVE)
    if len(set(points)) < 2:
        raise table.error("points", "expected at least 2 distinct points")
    return WaypointTrajectory(points, speed)


def _gains(table: Table) -> ConsensusGains:
    """``[control.gains]``: kp, kd, α1, α1' of (10); the laws' defaults (the paper's)."""
    default = ConsensusGains()
    gains = ConsensusGains(
        kp=table.number("kp", default.kp, Range(0.0, MAX_GAIN, low_open=True)),
        kd=table.number("kd", default.kd, Range(0.0, MAX_GAIN, low_open=True)),
        alpha1=table.number("alpha1", default.alpha1, UNIT_OPEN),
        alpha1_prime=table.number("alpha1_prime", default.alpha1_prime, Range(1.0, MAX_ALPHA1_PRIME, low_open=True)),
    )
    table.finish()
    return gains


def _inner_loop(table: Table, vehicles: tuple[VehicleConfig, ...]) -> InnerLoopConfig:
    """``[control.inner_loop]``: a preset (default: the vehicles' autopilot's), each constant
    overridable, and ``predict``."""
    autopilots = {v.autopilot for v in vehicles}
    default_preset = autopilots.pop() if len(autopilots) == 1 else "px4"
    preset_name = table.string("preset", default_preset if default_preset in INNER_LOOP_PRESETS else "px4",
                               tuple(INNER_LOOP_PRESETS))
    preset = INNER_LOOP_PRESETS[preset_name]
    lag = Range(0.0, 1.0)
    model = InnerLoopModel(
        delay_s=table.number("delay_s", preset.delay_s, lag),
        tilt_time_constant_s=table.number("tilt_time_constant_s", preset.tilt_time_constant_s, lag),
        thrust_time_constant_s=table.number("thrust_time_constant_s", preset.thrust_time_constant_s, lag),
        drag_per_s=table.number("drag_per_s", preset.drag_per_s, Range(0.0, 2.0)),
        thrust_delay_s=table.optional_number("thrust_delay_s", lag),
    )
    predict = table.boolean("predict", preset_name != "ideal")
    velocity_window_s = table.number("velocity_window_s", VELOCITY_WINDOW_BY_PRESET_S[preset_name], Range(0.0, 5.0))
    table.finish()
    return InnerLoopConfig(preset=preset_name, model=model, predict=predict, velocity_window_s=velocity_window_s)


def _translational_observer(table: Table, inner_loop: InnerLoopConfig) -> TranslationalObserverConfig | None:
    """``[control.observer]``: the fixed-time disturbance observer (24) on the translational
    axes; on by default except with the ``ideal`` inner loop (the paper has none, and its
    estimate needs a model of the lag it sees); ``enabled`` overrides."""
    default = DEFAULT_TRANSLATIONAL_OBSERVER
    enabled = table.boolean("enabled", inner_loop.preset != "ideal")
    gain = Range(0.0, 100.0, low_open=True)
    rho1 = table.number("rho1", default.gains.rho1, gain)
    rho2 = table.number("rho2", default.gains.rho2, gain)
    rho3 = table.number("rho3", default.gains.rho3, gain)
    alpha = table.number("alpha", default.gains.alpha, Range(1.0, 3.0, low_open=True))
    cap = table.number("max_disturbance_mps2", default.max_disturbance_mps2, Range(0.0, 10.0, low_open=True))
    table.finish()
    if not enabled:
        return None
    return TranslationalObserverConfig(ObserverGains(rho1, rho2, rho3, alpha), cap)


def _convergence_monitor(table: Table) -> ConvergenceMonitorConfig:
    """``[safety.convergence]``: when the formation must be within tolerance, how long the tilt
    limit may be held, and what to do when either fails."""
    default = ConvergenceMonitorConfig()
    config = ConvergenceMonitorConfig(
        tolerance_m=table.number("tolerance_m", default.tolerance_m, Range(0.0, 100.0, low_open=True)),
        deadline_s=table.number("deadline_s", default.deadline_s, Range(0.0, 3600.0, low_open=True)),
        saturation_window_s=table.number("saturation_window_s", default.saturation_window_s,
                                         Range(0.2, 60.0)),
        saturation_fraction=table.number("saturation_fraction", default.saturation_fraction,
                                         Range(0.0, 1.0, low_open=True)),
        action=table.string("action", default.action, MONITOR_ACTIONS),
    )
    table.finish()
    return config


def _yaw(table: Table) -> YawConfig:
    """``[control.yaw]``: ``policy``, for ``fixed`` a compass ``heading_deg`` (0 North, 90 East),
    and ``max_rate_deg_s``, the fastest ψ_d turns (default PX4's MPC_YAWRAUTO_MAX)."""
    policy = table.string("policy", "fixed", YAW_POLICIES)
    heading_deg = table.number("heading_deg", 90.0, Range(-360.0, 360.0)) if policy == "fixed" else 90.0
    max_rate_deg_s = table.number("max_rate_deg_s", DEFAULT_YAW_RATE_DEG_S, Range(0.0, 1000.0, low_open=True))
    table.finish({"heading_deg": "policy = 'fixed'"})
    return YawConfig(policy=policy, yaw_rad=math.remainder(math.radians(90.0 - heading_deg), 2 * math.pi),
                     max_rate_rad_s=math.radians(max_rate_deg_s))


def _safety(table: Table) -> SafetyConfig:
    """``[safety]``: geofence box (formation ENU), minimum altitude, maximum tilt and speed."""
    fence_min = table.vector3("geofence_min_m", [-100.0, -100.0, -1.0], GEOFENCE_RANGE)
    fence_max = table.vector3("geofence_max_m", [100.0, 100.0, 50.0], GEOFENCE_RANGE)
    for axis, (low, high) in enumerate(zip(fence_min, fence_max)):
        if low >= high:
            raise table.error(
                "geofence_max_m", f"expected each coordinate above geofence_min_m's; {'xyz'[axis]}: {high:g} <= {low:g}"
            )
    min_altitude_m = table.number("min_altitude_m", DEFAULT_MIN_ALTITUDE_M,
                                  Range(fence_min[2], fence_max[2], high_open=True))
    safety = SafetyConfig(
        geofence_min_m=fence_min,
        geofence_max_m=fence_max,
        min_altitude_m=min_altitude_m,
        max_tilt_rad=math.radians(
            table.number("max_tilt_deg", DEFAULT_SAFETY_MAX_TILT_DEG, Range(0.0, 180.0, low_open=True))
        ),
        max_speed_mps=table.number("max_speed_mps", DEFAULT_MAX_SPEED_MPS,
                                   Range(0.0, MAX_SPEED_LIMIT_MPS, low_open=True)),
        min_separation_m=table.number("min_separation_m", DEFAULT_MIN_SEPARATION_M, Range(0.0, 1000.0)),
        separation_action=table.string("separation_action", "land", SEPARATION_ACTIONS),
    )
    table.finish()
    return safety


def _failsafe(table: Table, rate_hz: float) -> FailsafeConfig:
    """``[failsafe]``: telemetry timeout (at least two control periods, at most
    :data:`MAX_TELEMETRY_TIMEOUT_S`), what to do with followers cut off from the leader, and the
    link-quality policy (outages and ages at most the telemetry timeout: beyond it the staleness
    watchdog acts first)."""
    timeout_s = table.number("telemetry_timeout_s", DEFAULT_TELEMETRY_TIMEOUT_S,
                             Range(2.0 / rate_hz, MAX_TELEMETRY_TIMEOUT_S))
    failsafe = FailsafeConfig(
        telemetry_timeout_s=timeout_s,
        on_disconnect=table.string("on_disconnect", "repin", DISCONNECT_POLICIES),
        link_loss_warn_fraction=table.number("link_loss_warn_fraction", 0.1, Range(0.0, 1.0, low_open=True)),
        link_loss_land_fraction=table.number("link_loss_land_fraction", 0.5, Range(0.0, 1.0, low_open=True)),
        link_loss_window_s=table.number("link_loss_window_s", 0.5, Range(0.2, 10.0)),
        link_outage_s=table.number("link_outage_s", LINK_OUTAGE_FRACTION * timeout_s,
                                   Range(2.0 / rate_hz, timeout_s)),
        link_outages_to_land=table.integer("link_outages_to_land", 3, Range(1, 20)),
        link_age_warn_s=table.number("link_age_warn_s", LINK_AGE_WARN_FRACTION * timeout_s,
                                     Range(0.0, timeout_s, low_open=True)),
        link_age_land_s=table.number("link_age_land_s", LINK_AGE_LAND_FRACTION * timeout_s,
                                     Range(0.0, timeout_s, low_open=True)),
    )
    if failsafe.link_loss_land_fraction < failsafe.link_loss_warn_fraction:
        raise table.error("link_loss_land_fraction",
                          f"{failsafe.link_loss_land_fraction:g} is below link_loss_warn_fraction "
                          f"{failsafe.link_loss_warn_fraction:g}: a link would be landed before it is reported")
    if failsafe.link_age_land_s < failsafe.link_age_warn_s:
        raise table.error("link_age_land_s",
                          f"{failsafe.link_age_land_s:g} is below link_age_warn_s "
                          f"{failsafe.link_age_warn_s:g}: a link would be landed before it is reported")
    table.finish()
    return failsafe


def _mqtt(table: Table, default_fleet: str) -> MqttConfig:
    """``[mqtt]``: ``broker = "mqtt[s]://[USER[:PASSWORD]@]HOST[:PORT]"``, the password from
    ``password_env`` or ``password_file`` instead of the URL, TLS files, ``fleet`` (default: the
    file's stem), ``prefix``."""
    try:
        broker = parse_broker_url(table.string("broker"))
    except ValueError as error:
        raise table.error("broker", str(error)) from None
    password = broker.password
    sources = [key for key in ("password_env", "password_file") if key in table]
    if len(sources) > 1 or (sources and password is not None):
        given = ["the broker URL"] * (password is not None) + sources
        raise table.error(sources[-1], f"give the password once, not in {' and '.join(given)}")
    if "password_env" in table:
        name = table.string("password_env")
        password = os.environ.get(name)
        if password is None:
            raise table.error("password_env", f"environment variable {name!r} is not set")
    if "password_file" in table:
        password = _secret_file(table, "password_file")
    if password is not None and broker.username is None:
        raise table.error("broker", "a password needs a user name: mqtt://USER@HOST with password_env/password_file")
    files: dict[str, str | None] = {}
    for key in ("ca_file", "cert_file", "key_file"):
        files[key] = table.string(key) if key in table else table.raw(key, None)
        if files[key] is not None:
            if not broker.tls:
                raise table.error(key, "only with a TLS broker (mqtts://)")
            if not Path(files[key]).is_file():  # type: ignore[arg-type]
                raise table.error(key, f"no such file: {files[key]!r}")
    if (files["cert_file"] is None) != (files["key_file"] is None):
        raise table.error("cert_file" if files["cert_file"] is None else "key_file",
                          "a client certificate needs both cert_file and key_file")
    fleet = table.string("fleet", default_fleet)
    prefix = table.string("prefix", "ftf")
    table.finish()
    try:
        topics = Topics(fleet=fleet, prefix=prefix)
    except ValueError as error:
        raise table.error("fleet" if "fleet" in str(error) else "prefix", str(error)) from None
    broker = dataclasses.replace(broker, password=password, **files)
    return MqttConfig(broker=broker, topics=topics)


def _secret_file(table: Table, key: str) -> str:
    """The first line of the file named by ``key`` (a password or key file), never echoed."""
    path = Path(table.string(key))
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as error:
        reason = error.strerror if isinstance(error, OSError) and error.strerror else type(error).__name__
        raise table.error(key, f"cannot read {str(path)!r} ({reason})") from None
    if not lines or not lines[0].strip():
        raise table.error(key, f"{str(path)!r} is empty")
    return lines[0].strip()
