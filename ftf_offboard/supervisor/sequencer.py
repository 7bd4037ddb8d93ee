"""The flight's sequence, one decision per control tick: connect → stream → OFFBOARD → arm →
take off together → formation → land → wait until every vehicle is disarmed.

:class:`Sequencer` owns the phase and each vehicle's role; every tick it reads the telemetry
cache, sends the commands the phase needs (retrying them until the vehicle's HEARTBEAT shows
the result: PX4 answers DO_SET_MODE twice, an early ACCEPTED and then the real result, so only
the heartbeat is proof) and tells the tick which vehicles to stream setpoints to, and how:
an idle level attitude, the takeoff tracking law, or the formation law.

Rules that hold in every phase:

- Setpoints are only ever computed by the tick that sends them; nothing repeats an old one. A
  stalled loop therefore stops the stream, and the vehicles' own offboard-loss failsafe acts.
- Never fight a pilot: once a vehicle has been seen in the external-control mode, a heartbeat
  showing any other mode that we did not command makes it leave the formation, and it receives
  nothing from us again (no setpoint, no command, not even a landing).
- A vehicle whose telemetry is older than the timeout leaves the formation (``lost``); the rest
  regroup (:mod:`ftf_offboard.supervisor.failsafe`).
- Two flying vehicles closer than ``safety.min_separation_m`` are a safety event: reported,
  and by ``safety.separation_action`` the formation lands.
- At the formation's start the vehicles take the slots of least total squared travel
  (:mod:`ftf_offboard.slots`), unless ``formation.assign_slots`` is false.
- On the vehicles' clock (the built-in simulator, ``stream_while_landing``) the landing phase
  streams the idle level setpoint to every vehicle landing or landed: the autopilot ignores it
  outside OFFBOARD, and a lockstep simulator advances its clock on setpoints, so the landing is
  stepped as fast as the supervisor ticks instead of in real time.
- End of the trajectory: the formation holds at the leader's last point, at rest, for
  ``mission.settle_s`` and until every vehicle is slower than ``mission.rest_speed_mps``; then
  it lands. Ctrl-C/SIGTERM or a failure: every vehicle we command lands at once. The sequence
  ends when each of them reports disarmed.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ftf_offboard import frames, slots, yaw
from ftf_offboard.config import FlightConfig
from ftf_offboard.supervisor import failsafe
from ftf_offboard.supervisor.autopilot import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    FlightMode,
)
from ftf_offboard.supervisor.controller import Formation, tracking_formation
from ftf_offboard.supervisor.leader_clock import LeaderClock
from ftf_offboard.supervisor.links import Links
from ftf_offboard.supervisor.parameters import ParameterSetup
from ftf_offboard.supervisor.state import FleetState
from ftf_offboard.trajectories import WaypointTrajectory

CONNECT_TIMEOUT_S = 30.0
"""Longest wait for every vehicle's heartbeat, position and origin, seconds (PX4's; each
adapter says its own in ``connect_timeout_s``, and the fleet waits for the longest)."""
DATA_STREAM_FALLBACK_REQUESTS = 2
"""SET_MESSAGE_INTERVAL rounds without any ATTITUDE after which REQUEST_DATA_STREAM is also sent."""
INTERVAL_REQUEST_PERIOD_S = 2.0
"""While connecting, SET_MESSAGE_INTERVAL is repeated this often, seconds."""
HEARTBEAT_PERIOD_S = 1.0
"""The supervisor's own HEARTBEAT to every vehicle it can reach, this often, seconds (MAVLink's 1 Hz)."""
CLOCK_LAG_TOLERANCE_S = 1e-3
"""A vehicle behind the newest sample by no more than this on the clock is in step (telemetry
times are whole milliseconds), s."""
PRESTREAM_S = 1.0
"""Setpoints streamed before asking for OFFBOARD, seconds (PX4 v1.16 docs ask for > 1 s)."""
COMMAND_RETRY_S = 0.5
"""A mode, arm or land command is resent this often until the heartbeat shows it, seconds."""
MODE_TIMEOUT_S = 5.0
"""Longest wait for OFFBOARD or for arming on every vehicle, seconds."""
TAKEOFF_SPEED_MPS = 1.0
"""Peak climb speed of the takeoff reference, m/s."""
TAKEOFF_MIN_CLIMB_M = 0.5
"""Every vehicle climbs at least this much, even from a start above the takeoff altitude, m."""
TAKEOFF_POSITION_TOLERANCE_M = 0.15
TAKEOFF_SPEED_TOLERANCE_MPS = 0.2
TAKEOFF_YAW_TOLERANCE_RAD = 0.05
"""The formation starts only once every heading is this close to ψ_d: (23) computes roll and
pitch for ψ_d, so a vehicle still turning would push its thrust the wrong way."""
TAKEOFF_SETTLE_TIMEOUT_S = 10.0
"""The formation starts at most this long after the takeoff reference stopped, seconds."""
SEPARATION_HYSTERESIS = 1.2
"""A pair reported too close is reported again only after it was this many times the minimum
separation apart (a pair hovering at the limit would otherwise be reported every few ticks)."""
HOLD_RAMP_S = 2.0
"""An operator's hold brings the leader to rest on its path over this long, and a resume back to
speed (:mod:`~ftf_offboard.supervisor.leader_clock`), seconds."""
SETTLE_TIMEOUT_S = 10.0
"""At the mission's end, the longest wait beyond ``settle_s`` for every vehicle to come to rest
before landing anyway (the event says how fast they still were), seconds."""
LAND_TIMEOUT_S = 90.0
MAV_RESULT_NAMES = {1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED", 5: "IN_PROGRESS",
                    6: "CANCELLED"}
"""COMMAND_ACK results other than ACCEPTED (0), by value (MAVLink common.xml MAV_RESULT)."""
"""Longest wait for every landing vehicle to disarm, seconds."""


class Phase(enum.Enum):
    """Where the flight is."""

    CONNECT = "connect"
    STREAM = "stream"
    OFFBOARD = "offboard"
    ARM = "arm"
    TAKEOFF = "takeoff"
    FORMATION = "formation"
    LAND = "land"
    DONE = "done"


class Role(enum.Enum):
    """What one vehicle is to the supervisor."""

    WAITING = "waiting"
    """Not yet heard with a valid position."""
    COMMANDED = "commanded"
    """Receiving our setpoints."""
    LANDING = "landing"
    """Told to land; waiting for it to disarm."""
    LANDED = "landed"
    """Disarmed after our landing: done."""
    IDLE = "idle"
    """Never armed (or never heard): nothing to land."""
    LOST = "lost"
    """Telemetry went stale: left the formation; its own failsafe has it."""
    PILOT = "pilot"
    """Someone else changed its mode: left the formation, never commanded again."""


@dataclass
class VehicleTrack:
    """The sequencer's book-keeping for one vehicle."""

    role: Role = Role.WAITING
    seen_external: bool = False
    """Its heartbeat has shown the external-control mode since we asked for it."""
    seen_land: bool = False
    last_command_s: float = -math.inf
    reason: str = ""
    returning: bool = False
    """Told to return to its home and land there (RTL) rather than to land where it is."""


LeaderSample = tuple[np.ndarray, np.ndarray, np.ndarray]
"""p_d, ṗ_d, p̈_d: ENU m, m/s, m/s², each ``(3,)``."""


@dataclass
class TickPlan:
    """What the tick streams: to which vehicles, with which law (None: idle level setpoint).

    ``leader_ahead(h)`` samples the same reference ``h`` seconds after this tick, for a law
    evaluated on states predicted ``h`` ahead (:mod:`ftf_offboard.supervisor.compensation`).
    """

    vehicles: np.ndarray
    formation: Formation | None
    leader: LeaderSample | None
    leader_ahead: Callable[[float], LeaderSample] | None = None


@dataclass
class FlightRecord:
    """What happened, for run.json and the summary."""

    phases: list[tuple[str, float]] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    formation_start_s: float | None = None
    formation_start_state: dict[str, list[list[float]]] | None = None
    slot_assignment: dict[str, object] | None = None
    closest_approach: dict[str, object] | None = None
    """The smallest distance between two flying vehicles: ``distance_m``, ``vehicles``, ``at_s``."""
    settle: dict[str, object] | None = None
    """The end of the mission: ``start_s`` (holding at rest), ``land_s``, ``max_speed_mps`` at landing."""
    outcome: str = ""
    failure: str = ""


FormationGate = Callable[[float], float | None]
"""Given the time the takeoff settled (or timed out), the formation's start time, or None to
keep hovering at the takeoff point; called every tick until it answers."""


def start_at_once(settled_s: float) -> float:
    """The supervisor's gate: it commands every vehicle, so the formation starts as they settle."""
    return settled_s


EndGate = Callable[[float, bool], str | None]
"""In the settle hold at the mission's end, every tick: given the tick's time and whether this
process's own vehicles are at rest (held ``settle_s``, all slower than ``rest_speed_mps``), why
the formation lands now, or None to keep holding (:data:`SETTLE_TIMEOUT_S` after the settle
time it lands anyway)."""


def land_when_at_rest(now_s: float, at_rest: bool) -> str | None:
    """The supervisor's end gate: it sees every vehicle, so the formation lands once they are at rest."""
    return "at rest" if at_rest else None


class Sequencer:
    """The phase machine of one flight (see the module docstring).

    ``formation_gate`` decides when the formation starts once the takeoff has settled, and
    ``end_gate`` when it lands at the mission's end: at once for the supervisor (once its
    vehicles are at rest), at times agreed over MQTT for a distributed agent. ``velocities``
    gives the ``(n, 3)`` ENU velocities the takeoff's and the end's rest checks and the speed
    limit judge: the law's (the reported ones corrected by their disagreement with the reported
    positions, :class:`~ftf_offboard.supervisor.compensation.VelocityBias`); the state's
    reported velocities when not given. ``stream_while_landing``: in the landing phase, stream
    the idle level setpoint to the vehicles landing or landed (see the module docstring).
    """

    def __init__(self, config: FlightConfig, state: FleetState, links: Links,
                 formation_gate: FormationGate = start_at_once, end_gate: EndGate = land_when_at_rest,
                 velocities: Callable[[], np.ndarray] | None = None, stream_while_landing: bool = False) -> None:
        n = len(config.vehicles)
        self.config = config
        self.stream_while_landing = stream_while_landing
        self.state = state
        self.links = links
        self.period_s = 1.0 / config.control_rate_hz
        self.tracks = [VehicleTrack() for _ in range(n)]
        self.phase = Phase.CONNECT
        self.phase_start_s = 0.0
        self.record = FlightRecord()
        self.stop_reason = ""
        self._last_interval_request_s = [-math.inf] * n
        self._last_heartbeat_s = -math.inf
        self._interval_requests = [0] * n
        self.parameters = ParameterSetup(state.autopilots, [v.hover_thrust for v in config.vehicles],
                                         [v.name for v in config.vehicles])
        self.connect_timeout_s = max(a.connect_timeout_s for a in state.autopilots)
        self._takeoff: tuple[WaypointTrajectory, Formation] | None = None
        self._membership: failsafe.Membership | None = None
        self._membership_key: tuple[int, ...] = ()
        self.formation_yaw = np.full(n, config.yaw.yaw_rad)
        self.offsets = np.array(config.offsets, dtype=float)
        """Δ_i each vehicle flies: the configured ones, reordered by the slot assignment."""
        self._too_close: set[tuple[int, int]] = set()
        self._leader_clock: LeaderClock | None = None
        self._return_requests: list[int | None] = []
        self._hold_requests: list[tuple[bool, float | None]] = []
        self._settle_start_s: float | None = None
        self._leave_requests: list[tuple[int, str]] = []
        self._formation_gate = formation_gate
        self._end_gate = end_gate
        self._velocities = velocities or state.velocities_enu
        self._settled_s: float | None = None
        self._smallest_clock_lag_s = np.full(n, np.inf)
        """Per vehicle, the smallest lag behind the newest sample seen on a pre-stream tick, s."""

    # -- events from outside ------------------------------------------------------------------

    def request_stop(self, reason: str) -> None:
        """Land everything we command (Ctrl-C, SIGTERM, end of trajectory, a failure)."""
        if not self.stop_reason:
            self.stop_reason = reason
            self._event(f"stop: {reason}")

    def request_leave(self, vehicle: int, reason: str) -> None:
        """Take one vehicle out of the formation and land it (an operator's command); the
        others regroup on the leader as after a link loss. Acted on at the next tick."""
        self._leave_requests.append((vehicle, reason))

    def request_hold(self, hold: bool, at_s: float | None = None) -> None:
        """An operator's hold (the leader slows to rest on its path and the formation hovers
        there; the mission's clock stops) or resume; acted on at the next tick, in the
        formation phase only (ignored, with an event, in any other). ``at_s``: the clock time,
        at most the next tick's, the leader's clock starts to change (agents agree on one, so
        that every agent's τ stays the same); None: at the next tick."""
        self._hold_requests.append((hold, at_s))

    def request_return(self, vehicle: int | None) -> None:
        """Send ``vehicle`` (None: every vehicle we command) to its own home, to land there
        (the autopilot's return-to-launch); the others regroup. Acted on at the next tick."""
        self._return_requests.append(vehicle)

    def _serve_return_requests(self, now_s: float) -> None:
        requests, self._return_requests = self._return_requests, []
        armed = self.state.armed()
        for vehicle in requests:
            chosen = range(len(self.tracks)) if vehicle is None else (vehicle,)
            for i in chosen:
                if self.tracks[i].role is Role.COMMANDED and armed[i]:
                    self.tracks[i].returning = True
                    self._land_vehicle(i, now_s, "mqtt: rtl")
            if vehicle is None:
                self.request_stop("mqtt: rtl")

    def _serve_hold_requests(self, now_s: float) -> None:
        requests, self._hold_requests = self._hold_requests, []
        clock = self._leader_clock if self.phase is Phase.FORMATION else None
        for hold, at_s in requests:
            change_s = now_s if at_s is None else min(at_s, now_s)
            if clock is None or change_s < clock.start_s:
                self._event(f"{now_s:.2f} s: {'hold' if hold else 'resume'} ignored: not in formation")
            elif hold != clock.holding:
                (clock.hold if hold else clock.resume)(change_s)
                self._event(f"{change_s:.2f} s: {'holding: the leader slows to rest' if hold else 'resuming'} "
                            f"(over {HOLD_RAMP_S:g} s)")

    def _serve_leave_requests(self, now_s: float) -> None:
        requests, self._leave_requests = self._leave_requests, []
        armed = self.state.armed()
        for vehicle, reason in requests:
            track = self.tracks[vehicle]
            if track.role is Role.COMMANDED and armed[vehicle]:
                self._land_vehicle(vehicle, now_s, reason)
            elif track.role in (Role.COMMANDED, Role.WAITING):
                self._leave(vehicle, Role.IDLE, reason, now_s)

    # -- helpers ------------------------------------------------------------------------------

    def _event(self, text: str) -> None:
        self.record.events.append(text)

    def _enter(self, phase: Phase, now_s: float) -> None:
        self.phase = phase
        self.phase_start_s = now_s
        self.record.phases.append((phase.value, now_s))
        self._event(f"{now_s:.2f} s: phase {phase.value}")

    def _indices(self, *roles: Role) -> np.ndarray:
        return np.array([i for i, t in enumerate(self.tracks) if t.role in roles], dtype=np.intp)

    def _leave(self, vehicle: int, role: Role, reason: str, now_s: float) -> None:
        track = self.tracks[vehicle]
        track.role = role
        track.reason = reason
        self._event(f"{now_s:.2f} s: {self.config.vehicles[vehicle].name} {role.value}: {reason}")

    def _due(self, vehicle: int, now_s: float) -> bool:
        track = self.tracks[vehicle]
        if now_s - track.last_command_s >= COMMAND_RETRY_S:
            track.last_command_s = now_s
            return True
        return False

    # -- the tick -----------------------------------------------------------------------------

    def step(self, now_s: float) -> TickPlan:
        """Advance the sequence at ``now_s`` and return what this tick streams."""
        if not self.record.phases:
            self._enter(Phase.CONNECT, now_s)
        self._send_heartbeats(now_s)
        self._relay_status_texts(now_s)
        self._watch_health(now_s)
        self._watch_safety(now_s)
        self._serve_leave_requests(now_s)
        self._serve_return_requests(now_s)
        if self.phase is not Phase.FORMATION:
            self._serve_hold_requests(now_s)  # each ignored, with an event
        if self.stop_reason and self.phase not in (Phase.LAND, Phase.DONE):
            self._begin_landing(now_s)
        handler = {
            Phase.CONNECT: self._connect,
            Phase.STREAM: self._stream,
            Phase.OFFBOARD: self._offboard,
            Phase.ARM: self._arm,
            Phase.TAKEOFF: self._takeoff_step,
            Phase.FORMATION: self._formation_step,
            Phase.LAND: self._land_step,
            Phase.DONE: self._done,
        }[self.phase]
        return handler(now_s)

    def _send_heartbeats(self, now_s: float) -> None:
        """Our HEARTBEAT to every reachable vehicle each :data:`HEARTBEAT_PERIOD_S`, whatever its
        role: a vehicle a pilot took over keeps hearing us, so a GCS failsafe armed on our
        heartbeat acts when the supervisor stops, not when it lets a vehicle go."""
        if now_s - self._last_heartbeat_s < HEARTBEAT_PERIOD_S:
            return
        self._last_heartbeat_s = now_s
        for i in range(self.state.count):
            if self.links.is_reachable(i):
                self.links.send_heartbeat(i)

    def _no_stream(self) -> TickPlan:
        return TickPlan(np.zeros(0, dtype=np.intp), None, None)

    def _idle(self) -> TickPlan:
        return TickPlan(self._indices(Role.COMMANDED), None, None)

    def _relay_status_texts(self, now_s: float) -> None:
        """The vehicles' STATUSTEXT messages ("Failsafe activated", "Arming denied: …") as events."""
        for vehicle, events in enumerate(self.state.events):
            for text in events.texts:
                self._event(f"{now_s:.2f} s: {self.config.vehicles[vehicle].name} says: {text}")
            events.texts.clear()
            for note in events.notes:
                self._event(f"{now_s:.2f} s: {self.config.vehicles[vehicle].name}: {note}")
            events.notes.clear()

    def _refusals(self, vehicles: np.ndarray, command: int) -> str:
        """", last answer …" for the vehicles whose latest COMMAND_ACK to ``command`` refused it,
        and what MAVLink 2 signing has to do with it."""
        answers = [f"{self.config.vehicles[i].name} {MAV_RESULT_NAMES.get(result, result)}"
                   for i in vehicles if (result := self.state.events[i].acks.get(command)) not in (None, 0)]
        hints = [f"{self.config.vehicles[i].name}: {hint}" for i in vehicles if (hint := self.links.signing_hint(int(i)))]
        return (f", last answer: {', '.join(answers)}" if answers else "") + (f" ({'; '.join(hints)})" if hints else "")

    def _watch_health(self, now_s: float) -> None:
        """Staleness and mode watchdogs for the vehicles we command or land."""
        if self.phase is Phase.CONNECT:
            return
        ages = self.state.link_age_s(now_s)
        timeout = self.config.failsafe.telemetry_timeout_s
        for i, track in enumerate(self.tracks):
            if track.role not in (Role.COMMANDED, Role.LANDING):
                continue
            if ages[i] > timeout:
                rejected = self.state.rejected_of(i)
                kinds = ", ".join(f"{kind.replace('_', ' ')} {count}" for kind, count in rejected.items())
                why = f"; {sum(rejected.values())} implausible samples rejected ({kinds})" if rejected else ""
                self._leave(i, Role.LOST, f"telemetry {ages[i]:.2f} s old (> {timeout:g} s){why}", now_s)
                continue
            mode = self.state.modes[i]
            if mode is None:
                continue
            if track.role is Role.COMMANDED:
                if mode.mode is FlightMode.EXTERNAL:
                    track.seen_external = True
                elif track.seen_external:
                    self._leave(i, Role.PILOT, f"mode changed to {mode.label}, not by us (a pilot, a ground station or its own failsafe)", now_s)
            elif not mode.armed:
                self._leave(i, Role.LANDED, "disarmed", now_s)
            elif mode.mode is FlightMode.LAND or (track.returning and mode.mode is FlightMode.RETURN):
                track.seen_land = True
            elif track.seen_land or mode.mode is not FlightMode.EXTERNAL:
                self._leave(i, Role.PILOT, f"mode changed to {mode.label} while landing, not by us (a pilot, a "
                                           "ground station or its own failsafe)", now_s)

    def _watch_safety(self, now_s: float) -> None:
        """The config's safety limits on every commanded vehicle once it flies; crossing one
        lands the formation (the minimum altitude only from the formation phase on)."""
        if self.phase not in (Phase.TAKEOFF, Phase.FORMATION) or self.stop_reason:
            return
        commanded = self._indices(Role.COMMANDED)
        if commanded.size == 0:
            return
        safety = self.config.safety
        positions = self.state.positions_enu()[commanded]
        speeds = np.linalg.norm(self._velocities()[commanded], axis=1)
        euler = self.state.euler_enu()[commanded]
        tilts = np.arccos(np.clip(np.cos(euler[:, 0]) * np.cos(euler[:, 1]), -1.0, 1.0))
        low, high = np.asarray(safety.geofence_min_m), np.asarray(safety.geofence_max_m)
        checks = [
            (np.any((positions < low) | (positions > high), axis=1), "left the geofence"),
            (speeds > safety.max_speed_mps, f"faster than {safety.max_speed_mps:g} m/s"),
            (tilts > safety.max_tilt_rad, f"tilted beyond {math.degrees(safety.max_tilt_rad):g}°"),
        ]
        if self.phase is Phase.FORMATION:
            checks.append((positions[:, 2] < safety.min_altitude_m, f"below {safety.min_altitude_m:g} m"))
        for crossed, what in checks:
            if crossed.any():
                names = ", ".join(self.config.vehicles[i].name for i in commanded[crossed])
                self._fail(f"safety: {names} {what}", now_s)
                return
        self._watch_separation(commanded, positions, now_s)

    def _watch_separation(self, commanded: np.ndarray, positions: np.ndarray, now_s: float) -> None:
        """Every pair of flying vehicles at least ``safety.min_separation_m`` apart: a pair that
        comes closer is reported once (until it is :data:`SEPARATION_HYSTERESIS` times the limit
        apart again) and, by policy, lands everyone.
        The closest approach of the flight is recorded."""
        if commanded.size < 2:
            return
        distances, neighbours = slots.nearest_separation(positions)
        closest = int(np.argmin(distances))
        pair = sorted((int(commanded[closest]), int(commanded[neighbours[closest]])))
        names = [self.config.vehicles[i].name for i in pair]
        record = self.record.closest_approach
        if record is None or distances[closest] < record["distance_m"]:
            self.record.closest_approach = {"distance_m": float(distances[closest]), "vehicles": names,
                                            "at_s": now_s, "phase": self.phase.value}
        limit = self.config.safety.min_separation_m
        near = {tuple(sorted((int(commanded[k]), int(commanded[neighbours[k]])))): float(distances[k])
                for k in np.flatnonzero(distances < SEPARATION_HYSTERESIS * limit)}
        close = {pair: distance for pair, distance in near.items() if distance < limit}
        for i, j in sorted(set(close) - self._too_close):
            what = (f"safety: {self.config.vehicles[i].name} and {self.config.vehicles[j].name} "
                    f"{close[(i, j)]:.2f} m apart (safety.min_separation_m = {limit:g})")
            if self.config.safety.separation_action == "land":
                self._fail(what, now_s)
                return
            self._event(f"{now_s:.2f} s: {what}")
        self._too_close = set(close) | (self._too_close & set(near))

    def abort(self, reason: str, now_s: float) -> None:
        """A failure outside the sequence (e.g. an error in the tick): land what we command."""
        self._fail(reason, now_s)

    def report(self, text: str, now_s: float) -> None:
        """An event found outside the sequence (the convergence monitor's), logged with its time."""
        self._event(f"{now_s:.2f} s: {text}")

    def _fail(self, reason: str, now_s: float) -> None:
        self.record.failure = reason
        self.request_stop(f"failure: {reason}")
        self._begin_landing(now_s)

    def _request_streams(self, vehicle: int, now_s: float) -> None:
        """The adapter's messages at the control rate (with ``telemetry_streams = "needed"`` its
        other default streams slowed or stopped as it says); REQUEST_DATA_STREAM as well where the
        adapter allows it and SET_MESSAGE_INTERVAL was refused or brought no ATTITUDE."""
        if now_s - self._last_interval_request_s[vehicle] < INTERVAL_REQUEST_PERIOD_S:
            return
        self._last_interval_request_s[vehicle] = now_s
        autopilot = self.state.autopilots[vehicle]
        for message_id in autopilot.streamed_messages:
            self.links.request_interval(vehicle, message_id, self.period_s)
        if self.config.telemetry_streams == "needed":
            for message_id, rate_hz in autopilot.needed_stream_rates_hz.items():
                if rate_hz > 0.0:
                    self.links.request_interval(vehicle, message_id, 1.0 / rate_hz)
                else:
                    self.links.stop_stream(vehicle, message_id)
        self._interval_requests[vehicle] += 1
        refused = self.state.events[vehicle].acks.get(MAV_CMD_SET_MESSAGE_INTERVAL) not in (None, 0)
        silent = (self._interval_requests[vehicle] > DATA_STREAM_FALLBACK_REQUESTS
                  and self.state.attitude_time_s[vehicle] == -math.inf)
        if autopilot.data_stream_fallback and (refused or silent):
            self.links.request_data_stream(vehicle, 1.0 / self.period_s)

    def _connect(self, now_s: float) -> TickPlan:
        for i in range(self.state.count):
            if self.links.is_reachable(i):
                self._request_streams(i, now_s)
        self.parameters.step(now_s, self.state, self.links)
        failure = self.parameters.failure()
        if failure:
            self._fail(f"parameters: {failure}", now_s)
            return self._no_stream()
        ready = self.state.has_position() & np.array(self.parameters.ready(), dtype=bool)
        if ready.all():
            for track in self.tracks:
                track.role = Role.COMMANDED
            self.state.freeze_origins()
            self._hold_initial_yaw()
            self._enter(Phase.STREAM, now_s)
            return self._idle()
        if now_s - self.phase_start_s > self.connect_timeout_s:
            missing = [f"{v.name} ({self._missing(i)})" for i, (v, ok) in enumerate(zip(self.config.vehicles, ready)) if not ok]
            self._fail(f"not ready within {self.connect_timeout_s:g} s: {', '.join(missing)}", now_s)
        return self._no_stream()

    def _missing(self, vehicle: int) -> str:
        """What a vehicle that is not ready has not sent yet."""
        state = self.state
        if state.heartbeats[vehicle] == 0:
            hint = self.links.connection_hint(vehicle) or self.links.signing_hint(vehicle)
            return (f"no heartbeat from system {self.config.vehicles[vehicle].system_id} on "
                    f"{self.config.vehicles[vehicle].url}" + (f"; {hint}" if hint else ""))
        if not np.isfinite(state.sample_clock_s[vehicle]):
            return "no LOCAL_POSITION_NED and ATTITUDE"
        if parameters := self.parameters.missing(vehicle):
            return f"parameters: {parameters}"
        return "no GLOBAL_POSITION_INT to place its local origin (configure origin_enu_m)"

    def _hold_initial_yaw(self) -> None:
        """ψ_d from the yaw policy, fixed before takeoff so every vehicle turns to it on the way
        up: with ``along_track``, the heading the leader first moves along (a leader starting
        at rest has none at t = 0)."""
        if self.config.yaw.policy == "hold_initial":
            self.formation_yaw = self.state.euler_enu()[:, 2].copy()
        elif self.config.yaw.policy == "along_track":
            heading = yaw.first_heading(self.config.leader)
            if heading is not None:
                self.formation_yaw[:] = heading

    def _stream(self, now_s: float) -> TickPlan:
        lags = self.state.clock.lags()
        if lags:
            self._smallest_clock_lag_s = np.minimum(self._smallest_clock_lag_s, lags)
        if now_s - self.phase_start_s >= PRESTREAM_S:
            self._line_up_clock(now_s)
            self._enter(Phase.OFFBOARD, now_s)
        return self._idle()

    def _line_up_clock(self, now_s: float) -> None:
        """Through the pre-stream every vehicle answers each tick with that tick's telemetry, so
        a vehicle that was behind the newest on every tick of it is behind on the clock only
        (a first sample that waited in a socket's queue): map its samples later by that lag,
        up to the telemetry timeout (a link later than that is left to the staleness failsafe)."""
        limit = self.config.failsafe.telemetry_timeout_s
        shifts = {int(i): float(lag) for i, lag in enumerate(self._smallest_clock_lag_s)
                  if CLOCK_LAG_TOLERANCE_S < lag <= limit}
        moved = self.state.shift_clock(shifts)
        if moved:
            lines = ", ".join(f"{self.config.vehicles[i].name} {shifts[i]:.2f} s" for i in moved)
            self._event(f"{now_s:.2f} s: vehicle clock: lined up the vehicles late by every pre-stream tick ({lines})")

    def _offboard(self, now_s: float) -> TickPlan:
        pending = False
        for i in self._indices(Role.COMMANDED):
            if self.tracks[i].seen_external:
                continue
            pending = True
            if self._due(i, now_s):
                mode = self.state.modes[i]
                armed = bool(mode is not None and mode.armed)
                self.links.send_command(i, self.state.autopilots[i].external_control_command(armed))
        if not pending and self._indices(Role.COMMANDED).size:
            self._enter(Phase.ARM, now_s)
        elif now_s - self.phase_start_s > MODE_TIMEOUT_S:
            waiting = np.array([i for i in self._indices(Role.COMMANDED) if not self.tracks[i].seen_external], dtype=np.intp)
            self._fail(f"external-control mode (OFFBOARD, GUIDED_NOGPS) not reached within {MODE_TIMEOUT_S:g} s"
                       f"{self._refusals(waiting, MAV_CMD_DO_SET_MODE)}", now_s)
        return self._idle()

    def _arm(self, now_s: float) -> TickPlan:
        commanded = self._indices(Role.COMMANDED)
        armed = self.state.armed()
        for i in commanded:
            if not armed[i] and self._due(i, now_s):
                self.links.send_command(i, self.state.autopilots[i].arm_command())
        if commanded.size and armed[commanded].all():
            self._start_takeoff(now_s)
            return self._takeoff_step(now_s)
        if now_s - self.phase_start_s > MODE_TIMEOUT_S:
            self._fail(f"not every vehicle armed within {MODE_TIMEOUT_S:g} s"
                       f"{self._refusals(commanded[~armed[commanded]], MAV_CMD_COMPONENT_ARM_DISARM)}", now_s)
        return self._idle()

    def _start_takeoff(self, now_s: float) -> None:
        starts = self.state.positions_enu()
        climb = max(self.config.takeoff_altitude_m - float(starts[:, 2].min()), TAKEOFF_MIN_CLIMB_M)
        centre = starts.mean(axis=0)
        reference = WaypointTrajectory((tuple(centre), tuple(centre + (0.0, 0.0, climb))), TAKEOFF_SPEED_MPS)
        self._takeoff = (reference, tracking_formation(self.state.count, starts - centre, self.config.gains))
        self._enter(Phase.TAKEOFF, now_s)

    def _takeoff_step(self, now_s: float) -> TickPlan:
        assert self._takeoff is not None
        reference, formation = self._takeoff
        elapsed = now_s - self.phase_start_s
        commanded = self._indices(Role.COMMANDED)
        if commanded.size == 0:
            self._fail("no vehicle left to fly", now_s)
            return self._no_stream()
        leader = reference.sample(elapsed)
        if elapsed >= reference.duration_s:
            targets = leader[0] + formation.offsets[commanded]
            error = np.linalg.norm(self.state.positions_enu()[commanded] - targets, axis=1)
            speed = np.linalg.norm(self._velocities()[commanded], axis=1)
            yaw_error = np.abs(frames.wrap_angle(self.state.euler_enu()[commanded, 2] - self.formation_yaw[commanded]))
            settled = bool((error < TAKEOFF_POSITION_TOLERANCE_M).all() and (speed < TAKEOFF_SPEED_TOLERANCE_MPS).all()
                           and (yaw_error < TAKEOFF_YAW_TOLERANCE_RAD).all())
            if self._settled_s is None and (settled or elapsed >= reference.duration_s + TAKEOFF_SETTLE_TIMEOUT_S):
                self._settled_s = now_s
            start_s = None if self._settled_s is None else self._formation_gate(self._settled_s)
            if start_s is not None:
                self._start_formation(start_s, now_s)
                return self._formation_step(now_s)
        sub = Formation(formation.graph.without(np.flatnonzero(~np.isin(np.arange(self.state.count), commanded))),
                        formation.offsets[commanded], np.zeros(3), formation.gains)
        return TickPlan(commanded, sub, leader, lambda lead_s: reference.sample(elapsed + lead_s))

    def _assign_slots(self) -> None:
        """The commanded vehicles take the slots p_d(0) + Δ_k − Δ̄ among theirs of least total
        squared travel from where they hover (:func:`ftf_offboard.slots.assign_slots`)."""
        commanded = self._indices(Role.COMMANDED)
        configured = np.asarray(self.config.offsets, dtype=float)
        names = self.config.names
        if not self.config.assign_slots or commanded.size < 2:
            self.record.slot_assignment = {"enabled": self.config.assign_slots,
                                           "slots": {name: name for name in names}}
            return
        points = slots.slot_points(configured, self.config.leader.sample(0.0)[0])
        assignment = slots.assign_slots(self.state.positions_enu()[commanded], points[commanded])
        self.offsets[commanded] = configured[commanded][assignment.slots]
        taken = {int(v): int(commanded[k]) for v, k in zip(commanded, assignment.slots)}
        self.record.slot_assignment = {
            "enabled": True,
            "slots": {name: names[taken.get(i, i)] for i, name in enumerate(names)},
            "offsets_enu_m": dict(zip(names, self.offsets.tolist())),
            "squared_travel_m2": assignment.squared_travel_m2,
            "configured_squared_travel_m2": assignment.configured_squared_travel_m2,
        }
        if assignment.changed:
            moved = ", ".join(f"{names[v]} → slot of {names[k]}" for v, k in taken.items() if v != k)
            self._event(f"slots assigned: {moved} (squared travel {assignment.squared_travel_m2:.3g} m² "
                        f"instead of {assignment.configured_squared_travel_m2:.3g} m²)")

    def _start_formation(self, start_s: float, now_s: float) -> None:
        self._assign_slots()
        self._leader_clock = LeaderClock(start_s, HOLD_RAMP_S)
        self.record.formation_start_s = start_s
        self.record.formation_start_state = {
            "positions_enu_m": self.state.positions_enu().tolist(),
            "velocities_enu_mps": self.state.velocities_enu().tolist(),
            "euler_enu_rad": self.state.euler_enu().tolist(),
        }
        self._enter(Phase.FORMATION, now_s)

    def formation_time(self, now_s: float) -> float:
        """Leader time τ: seconds of formation flight since the formation phase began, not
        counting an operator's hold (0 before it)."""
        return 0.0 if self._leader_clock is None else self._leader_clock.tau(now_s)

    def membership(self, now_s: float) -> failsafe.Membership:
        """The formation on the vehicles still commanded, recomputed when that set changes;
        vehicles it cuts off from the leader are landed (policy ``land``)."""
        while True:
            remaining = np.array([t.role is Role.COMMANDED for t in self.tracks])
            key = tuple(np.flatnonzero(remaining).tolist())
            if self._membership is not None and key == self._membership_key:
                return self._membership
            membership = failsafe.formation_without(
                self.config.graph, self.offsets, self.config.gains, remaining,
                self.config.failsafe.on_disconnect, self.config.scheme)
            self._membership, self._membership_key = membership, key
            for i in membership.repinned:
                self._event(f"{now_s:.2f} s: {self.config.vehicles[i].name} pinned to the leader")
            for i in membership.to_land:
                self._land_vehicle(int(i), now_s, "cut off from the leader")

    def _formation_step(self, now_s: float) -> TickPlan:
        self._serve_hold_requests(now_s)
        tau = self.formation_time(now_s)
        duration = self.config.duration_s
        membership = self.membership(now_s)
        if duration is not None and tau >= duration and self._at_rest_to_land(tau - duration, membership.members, now_s):
            self.request_stop("end of the trajectory")
            self._begin_landing(now_s)
            return self._no_stream()
        if membership.members.size == 0:
            self._fail("no vehicle left in the formation", now_s)
            return self._no_stream()
        leader, clock = self.config.leader, self._leader_clock
        assert clock is not None
        return TickPlan(membership.members, membership.formation, clock.sample(leader, now_s),
                        lambda lead_s: clock.sample(leader, now_s, lead_s))

    def _at_rest_to_land(self, held_s: float, members: np.ndarray, now_s: float) -> bool:
        """At the mission's end: True once the formation has held at the leader's last point for
        ``settle_s`` with every vehicle slower than ``rest_speed_mps`` and the end gate agrees
        (or after :data:`SETTLE_TIMEOUT_S` more, reported); until then it keeps flying the
        formation."""
        if self._settle_start_s is None:
            self._settle_start_s = now_s
            self._event(f"{now_s:.2f} s: end of the trajectory: holding at rest for {self.config.settle_s:g} s")
        speeds = np.linalg.norm(self._velocities()[members], axis=1) if members.size else np.zeros(1)
        fastest = float(speeds.max())
        at_rest = held_s >= self.config.settle_s and fastest < self.config.rest_speed_mps
        reason = self._end_gate(now_s, at_rest)
        timed_out = held_s >= self.config.settle_s + SETTLE_TIMEOUT_S
        if reason is None and not timed_out:
            return False
        if reason is None:
            self._event(f"{now_s:.2f} s: not every vehicle at rest {SETTLE_TIMEOUT_S:g} s after the settle time "
                        f"(the fastest here {fastest:.2f} m/s, rest below {self.config.rest_speed_mps:g} m/s): "
                        "landing anyway")
        elif reason != "at rest":
            self._event(f"{now_s:.2f} s: {reason}: landing")
        self.record.settle = {"start_s": self._settle_start_s, "land_s": now_s, "max_speed_mps": fastest,
                              "reason": reason or "timeout"}
        return True

    @property
    def landing_at_the_end(self) -> bool:
        """True once the formation has begun its end-of-mission landing."""
        return self.record.settle is not None

    def _land_vehicle(self, vehicle: int, now_s: float, reason: str) -> None:
        track = self.tracks[vehicle]
        track.role = Role.LANDING
        track.last_command_s = -math.inf
        self._event(f"{now_s:.2f} s: {self.config.vehicles[vehicle].name} landing: {reason}")
        self._send_land(vehicle, now_s)

    def _send_land(self, vehicle: int, now_s: float) -> None:
        if self._due(vehicle, now_s):
            autopilot = self.state.autopilots[vehicle]
            command = autopilot.return_command() if self.tracks[vehicle].returning else autopilot.land_command()
            self.links.send_command(vehicle, command)

    def _begin_landing(self, now_s: float) -> None:
        armed = self.state.armed()
        for i, track in enumerate(self.tracks):
            if track.role is Role.COMMANDED:
                if armed[i]:
                    self._land_vehicle(i, now_s, self.stop_reason or "landing")
                else:
                    track.role = Role.IDLE
                    track.reason = "never armed"
            elif track.role is Role.WAITING:
                track.role = Role.IDLE
                track.reason = "never ready"
        self._enter(Phase.LAND, now_s)

    def _land_step(self, now_s: float) -> TickPlan:
        landing = self._indices(Role.LANDING)
        for i in landing:
            if not self.tracks[i].seen_land:
                self._send_land(int(i), now_s)
        if landing.size == 0:
            self._finish(now_s)
        elif now_s - self.phase_start_s > LAND_TIMEOUT_S:
            names = ", ".join(self.config.vehicles[i].name for i in landing)
            self.record.failure = self.record.failure or f"{names} did not disarm within {LAND_TIMEOUT_S:g} s"
            self._finish(now_s)
        if self.stream_while_landing and self.phase is Phase.LAND:
            return TickPlan(self._indices(Role.LANDING, Role.LANDED), None, None)
        return self._no_stream()

    def _finish(self, now_s: float) -> None:
        self.record.outcome = self.stop_reason or "done"
        self._enter(Phase.DONE, now_s)

    def _done(self, now_s: float) -> TickPlan:
        return self._no_stream()

    @property
    def finished(self) -> bool:
        """True once every vehicle we landed is disarmed (or the landing timed out)."""
        return self.phase is Phase.DONE
