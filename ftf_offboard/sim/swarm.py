"""N simulated PX4-like (or ArduPilot-like) quadrotors in one asyncio process, each its own MAVLink 2 endpoint.

:class:`Swarm` opens one UDP socket per vehicle (bound to ``bind_base_port + i``, sending to
``host:target_base_port + i`` as PX4's API link does) and, with ``gcs_port``, a second socket
per vehicle sending to the ground-station port at PX4's "normal" rates; with ``tcp_base_port``
each vehicle also listens on TCP as ArduPilot SITL does. One task runs the
simulated clock:

- real time × ``speed`` by default: physics catches up with the clock in whole steps, then the
  telemetry due is sent, then the task sleeps until the next message falls due;
- ``lockstep``: time advances in whole ``lockstep_period_s`` periods; after each period (physics
  stepped inside it, the telemetry due in it sent at its end) the swarm waits until every
  vehicle that is streaming offboard setpoints has received a new one; a vehicle silent for
  ``lockstep_timeout_s`` of wall time is not waited for until its next setpoint; with nobody
  streaming, periods follow real time × speed.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

import numpy as np
from pymavlink.dialects.v20.common import (
    MAVLINK_MSG_ID_SET_ATTITUDE_TARGET as _MSG_SET_ATTITUDE_TARGET,
)

from ftf_offboard.errors import UsageError
from ftf_offboard.frames import PX4_SITL_HOME, GeodeticOrigin
from ftf_offboard.mavlink.tcp_server import TcpServerEndpoint
from ftf_offboard.mavlink.transport import Address, MavlinkEndpoint
from ftf_offboard.sim.clock import MICROSECONDS_PER_SECOND, LockstepGate, SimClock
from ftf_offboard.sim.estimator import ESTIMATOR_ERRORS, EstimatorError
from ftf_offboard.sim.fleet import INNER_LOOPS, OUTER_RATE_HZ, Fleet
from ftf_offboard.sim.params import DISTURBANCE_AMPLITUDE_PARAMS
from ftf_offboard.sim.personality import (
    AUTOPILOT_PX4,
    AUTOPILOTS,
    DEFAULT_INNER_LOOP,
    link_rates_hz,
    validate_parameter_overrides,
)
from ftf_offboard.sim.streams import LinkSchedule, SharedStreamSchedule
from ftf_offboard.sim.telemetry import FleetSnapshot, capture_snapshot
from ftf_offboard.sim.vehicle import (
    COMPONENT_ID,
    UNSIGNED_ALLOWED_IDS,
    Link,
    Vehicle,
    send_fleet_due,
)

MAX_SYSTEM_ID = 254
MAX_VEHICLES = 4000
"""Vehicles one process may host when they share target ports by at most 254."""
MAX_SPEED_FACTOR = 1000.0
"""Fastest simulated time, simulated seconds per wall second."""
MAX_LOCKSTEP_PERIOD_S = 1.0
"""Longest lockstep period, s (PX4 leaves OFFBOARD on setpoints slower than 2 Hz)."""
MAX_INITIAL_POSITION_M = 100_000.0
"""Bound on the start points' coordinates, m."""
REALTIME_MAX_SLEEP_S = 0.005
"""In real-time mode the loop wakes at least this often (s of wall time) so setpoints reach the
physics within a few milliseconds."""


@dataclass
class SwarmOptions:
    """How many vehicles, where they listen and send, and how their time runs.

    Attributes:
        count: number of vehicles (1–254).
        host: address every vehicle binds to and sends to.
        target_base_port: vehicle i sends to ``host:target_base_port + i`` (PX4: 14540 + i).
        single_target_port: every vehicle sends to ``target_base_port`` (PX4 puts instances ≥ 10
            on one port; sysids tell them apart).
        vehicles_per_target_port: if set (K), vehicles share target ports by K: vehicle i sends
            to ``target_base_port + i // K`` with system id ``system_id_base + i % K``, so one
            process can host more vehicles than one byte of system ids tells apart on one port
            (the supervisor opens one ``udpin`` connection per port).
        bind_base_port: vehicle i binds ``bind_base_port + i`` (PX4: 14580 + i).
        gcs_port: if set, each vehicle also streams to ``host:gcs_port`` from its own second
            socket (ephemeral port), at PX4's ground-station rates (QGroundControl: 14550).
        system_id_base: vehicle i has system id ``system_id_base + i`` (``+ i % K`` when sharing
            target ports by K), component 1.
        initial_positions_enu: ``(count, 3)`` start points in the shared world ENU frame, m;
            default: a row along East, 2 m apart, on the ground (z = 0). Each vehicle's
            LOCAL_POSITION_NED is relative to its own start point; its ground is at its start z.
        home: geodetic point of the world origin (GLOBAL_POSITION_INT, HOME_POSITION).
        speed: simulated seconds per wall second outside lockstep waits.
        lockstep: advance only as the streamed setpoints allow (see module docstring).
        lockstep_period_s: the lockstep period, s (a multiple of the physics step).
        lockstep_timeout_s: wall time a streaming vehicle may stay silent before lockstep stops
            waiting for it, s.
        physics_rate_hz: physics and attitude-loop rate (≥ 500, dividing 1 000 000).
        disturbances: apply the paper's disturbance torques (SIM_DIST_* amplitudes).
        signing_key: 32-byte MAVLink 2 signing key, as if provisioned before boot; when set,
            unsigned (HEARTBEAT and RADIO_STATUS excepted) or wrongly signed frames are rejected
            and counted, and everything sent is signed. Without it a vehicle takes its key from
            SETUP_SIGNING (:mod:`ftf_offboard.sim.vehicle`).
        params: parameter overrides applied to every vehicle, by name.
        inner_loop: ``"px4"`` (PX4 v1.16's attitude/rate controllers on SIH's airframe, with
            drag), ``"paper"`` (the paper's observer (24) and law (27) on its model (2), (3)) or
            ``"ardupilot"`` (ArduCopter SITL's measured attitude response); None (the default):
            the personality's own (``px4`` for PX4, ``ardupilot`` for ArduPilot).
        autopilot: the personality, ``"px4"`` (PX4 v1.16, the default) or ``"ardupilot"``
            (ArduCopter 4.7: :mod:`ftf_offboard.sim.ardupilot`).
        tcp_base_port: if set, vehicle i also listens for MAVLink on TCP
            ``host:tcp_base_port + tcp_port_step · i`` (ArduPilot SITL: 5760 + 10 i).
        tcp_port_step: the spacing of the TCP ports.
        estimator_error: ``"none"`` (telemetry reports the true state) or ``"sih"`` (EKF2's
            error on SIH added to the reported positions and velocities,
            :mod:`ftf_offboard.sim.estimator`).
        pack_datagrams: send each link's due telemetry as one datagram of several frames, as PX4
            does (fewer ``sendto`` calls and datagrams to receive); default one frame per
            datagram, so a lossy link loses frames one by one.
    """

    count: int = 1
    host: str = "127.0.0.1"
    target_base_port: int = 14540
    single_target_port: bool = False
    vehicles_per_target_port: int | None = None
    bind_base_port: int = 14580
    gcs_port: int | None = None
    system_id_base: int = 1
    initial_positions_enu: Sequence[Sequence[float]] | np.ndarray | None = None
    home: GeodeticOrigin = PX4_SITL_HOME
    speed: float = 1.0
    lockstep: bool = False
    lockstep_period_s: float = 0.02
    lockstep_timeout_s: float = 0.25
    physics_rate_hz: int = 1000
    disturbances: bool = True
    signing_key: bytes | None = None
    params: Mapping[str, float] = field(default_factory=dict)
    inner_loop: str | None = None
    estimator_error: str = "none"
    autopilot: str = AUTOPILOT_PX4
    tcp_base_port: int | None = None
    tcp_port_step: int = 10
    pack_datagrams: bool = False

    def system_id(self, vehicle: int) -> int:
        """Vehicle ``vehicle``'s system id."""
        per_port = self.vehicles_per_target_port
        return self.system_id_base + (vehicle if per_port is None else vehicle % per_port)

    def target_port(self, vehicle: int) -> int:
        """The port vehicle ``vehicle`` sends its telemetry to (on ``host``)."""
        if self.single_target_port:
            return self.target_base_port
        per_port = self.vehicles_per_target_port
        return self.target_base_port + (vehicle if per_port is None else vehicle // per_port)

    @property
    def resolved_inner_loop(self) -> str:
        """The inner loop flown: ``inner_loop``, or the personality's own."""
        return self.inner_loop if self.inner_loop is not None else DEFAULT_INNER_LOOP.get(self.autopilot, "px4")

    def tcp_port(self, vehicle: int) -> int | None:
        """The TCP port vehicle ``vehicle`` listens on, None without TCP."""
        return None if self.tcp_base_port is None else self.tcp_base_port + self.tcp_port_step * vehicle

    def validated(self) -> tuple[np.ndarray, dict[str, float]]:
        """Check every option; returns the initial positions ``(count, 3)`` and the parameter
        overrides. Raises :class:`~ftf_offboard.errors.UsageError` naming the first bad option."""
        if self.autopilot not in AUTOPILOTS:
            raise UsageError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {self.autopilot!r}")
        if self.tcp_base_port is not None and not (
            1 <= self.tcp_port_step and 1 <= self.tcp_base_port
            and self.tcp_base_port + self.tcp_port_step * (self.count - 1) <= 65535
        ):
            raise UsageError(f"TCP base port {self.tcp_base_port} + {self.tcp_port_step} × {self.count - 1} "
                             "leaves 1–65535 (the step must be ≥ 1)")
        if self.inner_loop is not None and self.inner_loop not in INNER_LOOPS:
            raise UsageError(f"inner loop must be one of {', '.join(INNER_LOOPS)}, got {self.inner_loop!r}")
        if self.estimator_error not in ESTIMATOR_ERRORS:
            raise UsageError(f"estimator error must be one of {', '.join(ESTIMATOR_ERRORS)}, got {self.estimator_error!r}")
        per_port = self.vehicles_per_target_port
        if per_port is not None and self.single_target_port:
            raise UsageError("vehicles per target port and a single target port exclude each other")
        if per_port is not None and not 1 <= per_port <= MAX_SYSTEM_ID:
            raise UsageError(f"vehicles per target port must be 1–{MAX_SYSTEM_ID}, got {per_port}")
        max_count = MAX_SYSTEM_ID if per_port is None else MAX_VEHICLES
        if not 1 <= self.count <= max_count:
            raise UsageError(f"count must be 1–{max_count}, got {self.count}")
        last_system_id = self.system_id(self.count - 1 if per_port is None else min(per_port, self.count) - 1)
        if not (1 <= self.system_id_base and last_system_id <= MAX_SYSTEM_ID):
            raise UsageError(f"system ids {self.system_id_base}..{last_system_id} leave 1–254")
        ports = {"target base port": self.target_base_port, "bind base port": self.bind_base_port}
        for name, base in ports.items():
            if not (1 <= base and base + self.count - 1 <= 65535):
                raise UsageError(f"{name} {base} + {self.count} vehicles leaves 1–65535")
        if self.gcs_port is not None and not 1 <= self.gcs_port <= 65535:
            raise UsageError(f"GCS port must be 1–65535, got {self.gcs_port}")
        if not (math.isfinite(self.speed) and 0 < self.speed <= MAX_SPEED_FACTOR):
            raise UsageError(f"speed must be a number in (0, {MAX_SPEED_FACTOR:g}], got {self.speed}")
        if self.physics_rate_hz < 500 or MICROSECONDS_PER_SECOND % self.physics_rate_hz:
            raise UsageError(f"physics rate must be ≥ 500 Hz and divide 1000000, got {self.physics_rate_hz}")
        step_us = MICROSECONDS_PER_SECOND // self.physics_rate_hz
        if (MICROSECONDS_PER_SECOND // OUTER_RATE_HZ) % step_us:
            raise UsageError(f"physics rate {self.physics_rate_hz} Hz: its step must divide the "
                             f"{1000 // OUTER_RATE_HZ} ms outer-loop period")
        if not (math.isfinite(self.lockstep_period_s) and 0 < self.lockstep_period_s <= MAX_LOCKSTEP_PERIOD_S):
            raise UsageError(f"lockstep period must be a number of seconds in (0, {MAX_LOCKSTEP_PERIOD_S:g}], "
                             f"got {self.lockstep_period_s}")
        period_us = round(self.lockstep_period_s * MICROSECONDS_PER_SECOND)
        if period_us <= 0 or period_us % step_us or abs(period_us - self.lockstep_period_s * 1e6) > 0.5:
            raise UsageError(f"lockstep period {self.lockstep_period_s} s must be a positive multiple of the "
                             f"{step_us} µs physics step")
        if not (math.isfinite(self.lockstep_timeout_s) and self.lockstep_timeout_s > 0):
            raise UsageError(f"lockstep timeout must be > 0 s, got {self.lockstep_timeout_s}")
        if self.signing_key is not None and self.tcp_base_port is not None:
            raise UsageError("MAVLink signing is offered on UDP links only, not with a TCP port")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise UsageError(f"signing key must be 32 bytes, got {len(self.signing_key)}")
        if self.initial_positions_enu is None:
            positions = np.zeros((self.count, 3))
            positions[:, 0] = 2.0 * np.arange(self.count)
        else:
            positions = np.array(self.initial_positions_enu, dtype=float)
            if (positions.shape != (self.count, 3) or not np.isfinite(positions).all()
                    or np.abs(positions).max() > MAX_INITIAL_POSITION_M):
                raise UsageError(f"initial positions must be {self.count} finite x,y,z triples within "
                                 f"±{MAX_INITIAL_POSITION_M:g} m, got shape {positions.shape}")
        overrides = dict(self.params)
        if not self.disturbances:
            for name in DISTURBANCE_AMPLITUDE_PARAMS:
                overrides.setdefault(name, 0.0)
        return positions, validate_parameter_overrides(self.autopilot, overrides)


class Swarm:
    """The simulated vehicles of one process; ``async with Swarm(options) as swarm: ...``."""

    def __init__(self, options: SwarmOptions) -> None:
        self.options = options
        positions, overrides = options.validated()
        self.clock = SimClock(options.physics_rate_hz, options.speed)
        system_ids = [options.system_id(i) for i in range(options.count)]
        self.fleet = Fleet(positions, system_ids, overrides, self.clock, inner_loop=options.resolved_inner_loop,
                           autopilot=options.autopilot)
        self.estimator = EstimatorError(len(positions), seed=options.system_id_base) \
            if options.estimator_error == "sih" else None
        self.gate = LockstepGate(options.count, options.lockstep_timeout_s)
        self._setpoint_event = asyncio.Event()
        self._snapshot_cache: tuple[int, FleetSnapshot] | None = None
        self.vehicles = [
            Vehicle(i, self.fleet, options.home, self._snapshot, self._on_setpoint) for i in range(options.count)
        ]
        self._period_us = round(options.lockstep_period_s * MICROSECONDS_PER_SECOND)
        self._task: asyncio.Task[None] | None = None
        self._failure: BaseException | None = None
        self._endpoints: list[MavlinkEndpoint] = []
        self._schedules: dict[tuple[tuple[tuple[int, float], ...], int], SharedStreamSchedule] = {}
        """The telemetry schedules links share, by their rates and the time they opened."""

    async def __aenter__(self) -> Swarm:
        await self.start()
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.stop()

    async def start(self, *, run_clock: bool = True) -> None:
        """Bind every socket, then start the clock. Raises UsageError naming a port in use.

        With ``run_clock=False`` nothing advances by itself: :meth:`advance` steps the clock
        (benchmarks measure the simulator's own cost that way).
        """
        options = self.options
        try:
            for i, vehicle in enumerate(self.vehicles):
                await self._open_link(vehicle, (options.host, options.bind_base_port + i),
                                      (options.host, options.target_port(i)), link_rates_hz(options.autopilot, False))
                if options.gcs_port is not None:
                    await self._open_link(vehicle, (options.host, 0), (options.host, options.gcs_port),
                                          link_rates_hz(options.autopilot, True))
                tcp_port = options.tcp_port(i)
                if tcp_port is not None:
                    await self._open_tcp_link(vehicle, (options.host, tcp_port))
        except BaseException:
            await self._close_endpoints()
            raise
        self.clock.reanchor()
        if run_clock:
            self._task = asyncio.get_running_loop().create_task(self._run(), name="ftf-offboard-sim-clock")

    def advance(self, seconds: float) -> None:
        """Step ``seconds`` of simulated time now, without waiting, in lockstep periods (telemetry
        sent at the end of each); only for a swarm started with ``run_clock=False``."""
        for _ in range(round(seconds * MICROSECONDS_PER_SECOND / self._period_us)):
            self._advance_period()

    async def _open_link(self, vehicle: Vehicle, local: Address, remote: Address, rates: Mapping[int, float]) -> None:
        holder: list[Link] = []

        def deliver(message: Any, addr: Address) -> None:
            vehicle.handle(holder[0], message, addr)

        endpoint = await MavlinkEndpoint.open(
            source_system=vehicle.system_id, source_component=COMPONENT_ID, on_message=deliver, local=local,
            remote=remote,
        )
        if self.options.signing_key is not None:
            endpoint.set_signing(self.options.signing_key, accept_unsigned_ids=UNSIGNED_ALLOWED_IDS)

        # The setpoint stream, every period of every vehicle, is read from its bytes (unsigned
        # links; a signed one, or a signing link later, takes the message path).
        def take_setpoints(frames: list[bytes], message_ids: list[int], addr: Address) -> None:
            for frame in frames:
                vehicle.attitude_target_frame(frame)

        endpoint.take_raw((_MSG_SET_ATTITUDE_TARGET,), take_setpoints)
        self._endpoints.append(endpoint)
        link = Link(endpoint, self._link_schedule(rates), self.options.pack_datagrams)
        holder.append(link)
        vehicle.links.append(link)

    def _link_schedule(self, rates: Mapping[int, float]) -> LinkSchedule:
        """A new link's schedule: shared with the links opened with the same rates at the same time."""
        key = (tuple(sorted(rates.items())), self.clock.now_us)
        shared = self._schedules.get(key)
        if shared is None:
            shared = self._schedules[key] = SharedStreamSchedule(rates, self.clock.now_us)
        return LinkSchedule(shared)

    async def _open_tcp_link(self, vehicle: Vehicle, local: Address) -> None:
        holder: list[Link] = []

        def deliver(message: Any, addr: Address) -> None:
            vehicle.handle(holder[0], message, addr)

        endpoint = await TcpServerEndpoint.open(source_system=vehicle.system_id, source_component=COMPONENT_ID,
                                                on_message=deliver, local=local)
        self._endpoints.append(endpoint)  # type: ignore[arg-type]
        link = Link(endpoint, self._link_schedule(link_rates_hz(self.options.autopilot, False)))  # type: ignore[arg-type]
        holder.append(link)
        vehicle.links.append(link)

    @property
    def tcp_ports(self) -> list[int]:
        """The TCP port each vehicle listens on (empty without TCP)."""
        return [link.endpoint.local_address[1] for v in self.vehicles for link in v.links
                if isinstance(link.endpoint, TcpServerEndpoint)]

    async def stop(self) -> None:
        """Stop the clock and close every socket (a clock failure is left in :attr:`failure`)."""
        if self._task is not None:
            self._task.cancel()
            await asyncio.wait({self._task})
            if not self._task.cancelled():
                self._failure = self._task.exception()
            self._task = None
        await self._close_endpoints()

    async def wait_failed(self) -> BaseException:
        """Return only if the clock task dies (a bug, never bad input): its exception."""
        if self._task is None:
            raise RuntimeError("the clock is not running")
        await asyncio.wait({self._task})
        error = self._task.exception() if not self._task.cancelled() else None
        return error if error is not None else RuntimeError("the simulator clock stopped")

    @property
    def failure(self) -> BaseException | None:
        """The exception that stopped the clock task, if one did."""
        return self._failure

    async def _close_endpoints(self) -> None:
        for endpoint in self._endpoints:
            endpoint.close()
        for endpoint in self._endpoints:
            await endpoint.wait_closed()
        self._endpoints = []

    # -- ground truth and introspection ----------------------------------------------------------

    def true_positions_enu(self) -> np.ndarray:
        """``(n, 3)`` true positions in the shared world ENU frame, m (for tests)."""
        return self.fleet.dynamics.state.positions.copy()

    def true_euler_enu(self) -> np.ndarray:
        """``(n, 3)`` true ENU/FLU Euler angles (roll, pitch, yaw), rad."""
        return self.fleet.dynamics.state.euler.copy()

    @property
    def sim_time_s(self) -> float:
        """Simulated seconds since boot."""
        return self.clock.now_s

    @property
    def bound_ports(self) -> list[int]:
        """The API-link port each vehicle is bound to."""
        return [v.links[0].endpoint.local_address[1] for v in self.vehicles]

    def counters(self, vehicle: int) -> dict[str, int]:
        """Transport counters of the vehicle's API link merged with its own drop counters."""
        counts = self.vehicles[vehicle].links[0].endpoint.counters.as_dict()
        counts.update(self.vehicles[vehicle].counters.as_dict())
        return counts

    # -- the clock -------------------------------------------------------------------------------

    def _on_setpoint(self, vehicle: int) -> None:
        if self.gate.on_setpoint(vehicle):
            self._setpoint_event.set()

    def _snapshot(self) -> FleetSnapshot:
        now_us = self.clock.now_us
        if self._snapshot_cache is None or self._snapshot_cache[0] != now_us:
            fleet, state = self.fleet, self.fleet.dynamics.state
            positions, velocities = state.positions, state.velocities
            if self.estimator is not None:
                self.estimator.advance(now_us / MICROSECONDS_PER_SECOND)
                positions = positions + self.estimator.position_m
                velocities = velocities + self.estimator.velocity_mps
            snap = capture_snapshot(
                now_us, positions, velocities, state.euler, state.rates, fleet.origins_enu,
                self.options.home, fleet.attitude_target, fleet.thrust_command,
                fleet.setpoints.position, fleet.setpoints.kind,
            )
            self._snapshot_cache = (now_us, snap)
        return self._snapshot_cache[1]

    def _send_telemetry(self) -> None:
        send_fleet_due(self.vehicles, self.clock.now_us, self._snapshot)

    def _next_due_us(self) -> int:
        dues = [d for d in (v.next_due_us() for v in self.vehicles) if d is not None]
        return min(dues) if dues else self.clock.now_us + MICROSECONDS_PER_SECOND

    async def _run(self) -> None:
        self._send_telemetry()
        if self.options.lockstep:
            await self._run_lockstep()
        else:
            await self._run_realtime()

    async def _run_realtime(self) -> None:
        clock = self.clock
        while True:
            target = clock.realtime_target_us(clock.step_us)
            if target > clock.now_us:
                self.fleet.advance_to(target)
                self._send_telemetry()
            wake_s = min(clock.wall_time_of(self._next_due_us()), clock.wall_s() + REALTIME_MAX_SLEEP_S)
            await asyncio.sleep(max(0.0, wake_s - clock.wall_s()))

    async def _run_lockstep(self) -> None:
        clock, gate, period = self.clock, self.gate, self._period_us
        streaming_before = False
        while True:
            streaming = np.flatnonzero(self.fleet.streaming()).tolist()
            waited_for = gate.waited_for(streaming)
            if waited_for:
                missing = gate.missing(waited_for)
                if missing:
                    remaining_s = gate.deadline_wall_s() - clock.wall_s()
                    if remaining_s <= 0:
                        gate.drop(missing)
                        continue
                    gate.await_setpoints(waited_for, missing)
                    self._setpoint_event.clear()
                    try:
                        await asyncio.wait_for(self._setpoint_event.wait(), remaining_s)
                    except asyncio.TimeoutError:
                        pass
                    continue
                self._advance_period()
                streaming_before = True
                await asyncio.sleep(0)
                continue
            if streaming_before:
                clock.reanchor()
                streaming_before = False
            target = clock.realtime_target_us(period)
            if target > clock.now_us:
                self._advance_period()
                await asyncio.sleep(0)
                continue
            gate.await_setpoints((), ())
            self._setpoint_event.clear()
            wake_s = clock.wall_time_of(clock.now_us + period) - clock.wall_s()
            try:
                await asyncio.wait_for(self._setpoint_event.wait(), max(0.0, wake_s))
            except asyncio.TimeoutError:
                pass

    def _advance_period(self) -> None:
        """Step one lockstep period and send what fell due in it, stamped with its end."""
        self.fleet.advance_to(self.clock.now_us + self._period_us)
        self._send_telemetry()
        self.gate.mark_advanced(self.clock.wall_s())
