"""One flight: links, state cache, clock, sequencer, controller, logs and status in one loop.

The loop, per tick k at clock time t_k:

1. the sequencer advances the phase and says whom to stream to, with which law;
2. the inner-loop compensator advances its lag model and disturbance observer, predicts the
   freshest states one inner-loop horizon ahead (:mod:`~ftf_offboard.supervisor.compensation`),
   and the controller computes every setpoint at once (:func:`compute_setpoints`) from them
   against the leader at that time, minus the estimated disturbance; each is sent as
   SET_ATTITUDE_TARGET, and the errors recorded are the measured ones, not the predicted;
3. the CSV row and the status display are written;
4. the clock waits for t_k + period: on the wall clock an absolute deadline (no drift), on the
   vehicle clock until every vehicle we fly has reported a sample at that time (lockstep).

Ctrl-C and SIGTERM ask the sequencer to land; a second Ctrl-C leaves at once (PX4's own
offboard-loss failsafe then takes over; ArduPilot has none: docs/ardupilot.md).
"""

from __future__ import annotations

import asyncio
import dataclasses
import gc
import math
import signal
import sys
import time
from array import array
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Callable
from typing import Any, TextIO

import numpy as np

from ftf_offboard import slots
from ftf_offboard import yaw as yaw_reference
from ftf_offboard.config import FlightConfig
from ftf_offboard.errors import UsageError
from ftf_offboard.laws import ActuatorLimits
from ftf_offboard.metrics import convergence_time
from ftf_offboard.supervisor.autopilot import autopilot_named
from ftf_offboard.supervisor.bus_link import SupervisorBus, apply_command, fleet_on_bus, fleet_snapshot
from ftf_offboard.supervisor.clock import Clock, VehicleClock, WallClock
from ftf_offboard.supervisor.compensation import InnerLoopCompensator, VelocityBias
from ftf_offboard.supervisor.law_source import OwnMotion
from ftf_offboard.supervisor.controller import Limits, Setpoints, idle_setpoints
from ftf_offboard.supervisor.law_source import CentralizedLaw, LawSource
from ftf_offboard.supervisor.link_quality import LinkQualityMonitor, policy_of
from ftf_offboard.supervisor.links import Links
from ftf_offboard.supervisor.logs import RunLogs
from ftf_offboard.supervisor.monitor import ConvergenceMonitor
from ftf_offboard.supervisor.sequencer import LeaderSample, Phase, Role, Sequencer, TickPlan
from ftf_offboard.supervisor.state import FleetState
from ftf_offboard.supervisor.status import StatusDisplay, VehicleLine
from ftf_offboard.trajectories import cruise_end_s

CLOCKS = ("wall", "vehicle")
"""``wall``: real vehicles; ``vehicle``: the built-in simulator (lockstep or faster than real time)."""

CONVERGENCE_THRESHOLDS_M = (5e-2, 1e-2)
"""Formation-error thresholds whose convergence times the summary reports, metres."""
CHECKPOINT_INTERVAL_S = 1.0
"""Least wall time between two run.json checkpoints for role changes alone, s."""
STEADY_STATE_WINDOW_S = 5.0
"""The steady-state formation error is the mean over the last this many seconds, s."""


@dataclass
class FlightResult:
    """How the flight ended. ``exit_code``: 0 done, 1 failure, 130 interrupted."""

    exit_code: int
    summary: dict[str, Any]
    run_dir: Path


class _ErrorHistory:
    """Per-tick formation error norms during the formation phase, for the summary."""

    def __init__(self, count: int) -> None:
        self.times: list[float] = []
        self.norms: list[np.ndarray] = []
        self.centroid: list[float] = []
        self.count = count

    def add(self, tau: float, members: np.ndarray, errors: np.ndarray) -> None:
        norms = np.full(self.count, np.nan)
        norms[members] = np.linalg.norm(errors, axis=1)
        self.times.append(tau)
        self.norms.append(norms)
        self.centroid.append(float(np.linalg.norm(errors.mean(axis=0))))

    def summary(self, names: list[str]) -> dict[str, Any]:
        if not self.times:
            return {}
        times = np.array(self.times)
        norms = np.array(self.norms)
        window = times >= times[-1] - STEADY_STATE_WINDOW_S
        overall = np.nanmax(norms, axis=1)
        result: dict[str, Any] = {
            "formation_time_s": float(times[-1]),
            "overall": {
                "steady_state_error_m": float(np.mean(overall[window])),
                "final_error_m": float(overall[-1]),
                "centroid_error_steady_m": float(np.mean(np.array(self.centroid)[window])),
                **{f"convergence_time_s@{t:g}m": convergence_time(times, overall, t)
                   for t in CONVERGENCE_THRESHOLDS_M},
            },
            "vehicles": {},
        }
        for i, name in enumerate(names):
            column = norms[:, i]
            flown = np.isfinite(column)
            if not flown.any():
                continue
            last = int(np.flatnonzero(flown)[-1])
            in_window = window & flown
            result["vehicles"][name] = {
                "flew_until_s": float(times[last]),
                "steady_state_error_m": float(np.mean(column[in_window])) if in_window.any() else None,
                **{f"convergence_time_s@{t:g}m": convergence_time(times[flown], column[flown], t)
                   for t in CONVERGENCE_THRESHOLDS_M},
            }
        return result


TICK_PERCENTILES = (("p50", 50), ("p99", 99), ("max", 100))
"""The percentiles of tick cost ``run.json`` reports (``tick_cost_ms``)."""


class TickCosts:
    """What each control tick took (sequencer, law, sends, logs: :meth:`Flight._tick`), by the
    phase it started in: wall time, and the thread's CPU time, which a loaded machine's
    preemption does not inflate. What a fleet's size costs the loop, in ``run.json``. Sixteen
    bytes per tick (two ``array('d')``), 480 KB over a 10-minute flight at 50 Hz."""

    def __init__(self) -> None:
        self._wall_s: dict[str, array[float]] = {}
        self._cpu_s: dict[str, array[float]] = {}

    def add(self, phase: str, wall_s: float, cpu_s: float) -> None:
        """Record one tick of ``phase`` that took ``wall_s`` of wall and ``cpu_s`` of CPU time."""
        self._wall_s.setdefault(phase, array("d")).append(wall_s)
        self._cpu_s.setdefault(phase, array("d")).append(cpu_s)

    def summary(self) -> dict[str, dict[str, float | int]]:
        """Per phase and for ``all`` ticks: ``ticks``, wall ``p50``, ``p99``, ``max`` and CPU
        ``cpu_p50``, ``cpu_p99``, ``cpu_max``, milliseconds."""
        result = {}
        phases = [*self._wall_s, "all"] if self._wall_s else []
        for phase in phases:
            wall, cpu = ((np.concatenate([np.frombuffer(seconds) for seconds in groups.values()]) if phase == "all"
                          else np.frombuffer(groups[phase])) for groups in (self._wall_s, self._cpu_s))
            result[phase] = {"ticks": len(wall),
                             **{name: float(np.percentile(wall, q)) * 1e3 for name, q in TICK_PERCENTILES},
                             **{f"cpu_{name}": float(np.percentile(cpu, q)) * 1e3 for name, q in TICK_PERCENTILES}}
        return result


class Flight:
    """Fly ``config`` once, logging into ``run_dir``.

    ``law`` gives the setpoints (:class:`CentralizedLaw` by default: the supervisor); a
    distributed agent flies a one-vehicle config with its own :class:`LawSource`.
    """

    def __init__(self, config: FlightConfig, run_dir: Path, clock_kind: str = "wall",
                 status_stream: TextIO = sys.stderr, show_status: bool = True,
                 law: LawSource | None = None) -> None:
        if clock_kind not in CLOCKS:
            raise ValueError(f"unknown clock {clock_kind!r}; valid: {', '.join(CLOCKS)}")
        self.config = config
        self.run_dir = run_dir
        self.clock_kind = clock_kind
        self.law: LawSource = law if law is not None else CentralizedLaw()
        self.names = list(config.names)
        self._system_ids = [v.system_id for v in config.vehicles]
        self.status = StatusDisplay(status_stream, show_status)
        try:
            self.autopilots = [autopilot_named(v.autopilot) for v in config.vehicles]
        except ValueError as error:
            raise UsageError(f"{config.source}: vehicles: {error}") from None
        self.logs = RunLogs(run_dir, self.names)
        vehicles = config.vehicles
        self.limits = Limits(
            actuator=fleet_limits(config),
            hover_thrust=np.array([v.hover_thrust for v in vehicles]),
            thrust_min=np.array([v.min_thrust for v in vehicles]),
            thrust_max=np.array([v.max_thrust for v in vehicles]),
        )
        self._interrupts = 0
        self._history = _ErrorHistory(len(vehicles))
        self._last_error_m: float | None = None
        self._bus: SupervisorBus | None = None
        self._events_shown = 0
        observer = config.observer
        self.compensator = InnerLoopCompensator(
            len(vehicles), config.inner_loop.model, observer.gains if observer is not None else None,
            observer.max_disturbance_mps2 if observer is not None else 0.0, config.inner_loop.predict)
        self._compensating = False
        self.velocity_bias = VelocityBias(len(vehicles), 1.0 / config.control_rate_hz,
                                          config.inner_loop.velocity_window_s)
        self.monitor = ConvergenceMonitor(config.monitor, len(vehicles), self.limits.actuator.max_tilt_rad,
                                          1.0 / config.control_rate_hz, self._monitor_found)
        self._sequencer: Sequencer | None = None
        self._now_s = 0.0
        self._setpoints_replaced = np.zeros(len(vehicles), dtype=np.int64)
        self._checkpointed: tuple[object, ...] = ()
        self._checkpoint_wall_s = -math.inf
        self._checkpoint_failed = False
        self.link_quality: LinkQualityMonitor | None = None
        self._yaw_command: np.ndarray | None = None
        """ψ_d as sent, each vehicle's (n,), ENU rad: turned towards the policy's at a bounded rate."""
        self._yaw_time_s = 0.0
        self._cruise_end_s = cruise_end_s(config.leader, config.duration_s)
        """When the leader starts slowing to rest: from here to the landing (the stop ramp and
        the settle) the largest error is reported as ``stopping``; the formation's figures
        (convergence, steady state) run to the mission's end, the settle at rest excluded."""
        self._stopping_error_m: float | None = None
        self._tick_costs = TickCosts()

    async def run(self) -> FlightResult:
        """Fly, land, close the logs; always returns (errors become a failed result)."""
        config = self.config
        clock: Clock = VehicleClock(len(config.vehicles)) if self.clock_kind == "vehicle" else WallClock()
        state = FleetState(self.autopilots, clock, config.origin, [v.origin_enu_m for v in config.vehicles])
        links: Links | None = None
        sequencer: Sequencer | None = None
        interrupted = False
        try:
            slots.warm_up()  # before any socket opens: a first compile must not leave samples waiting in one
            links = await Links.open(config.vehicles, state, self.logs.tlogs)
            self.link_quality = LinkQualityMonitor(links.sequences(), self.names, policy_of(config.failsafe))
            sequencer = Sequencer(config, state, links, self.law.formation_gate, self.law.end_gate,
                                  lambda: self._law_velocities(state), stream_while_landing=self.clock_kind == "vehicle")
            self._sequencer = sequencer
            self._install_signals(sequencer)
            flying = sequencer
            async with fleet_on_bus(
                config,
                lambda: fleet_snapshot(clock.now(), state, flying, self.names, self._last_error_m,
                                       self.link_quality.live_all() if self.link_quality else None),
                lambda command: apply_command(command, flying, self.names),
            ) as self._bus:
                gc.collect()
                gc.freeze()  # start-up's objects (numba, numpy, config, routes) out of the collector's scans
                await self._loop(clock, state, links, sequencer)
            interrupted = self._interrupts > 0
        finally:
            gc.unfreeze()
            self._remove_signals()
            if links is not None:
                links.close()
            summary = self._summary(sequencer, state, links)
            self.logs.write_summary(summary)
            self.logs.close()
            if sequencer is None or not any(phase == Phase.STREAM.value for phase, _ in sequencer.record.phases):
                self.logs.discard_flight_data()  # never connected: run.json alone says so
        failed = bool(summary.get("failure")) or any(
            v["role"] in (Role.LOST.value, Role.PILOT.value) or v.get("setpoints_replaced")
            for v in summary["vehicles"].values()) or any(
            v["landed_by_policy"] for v in summary.get("link_quality", {}).get("vehicles", {}).values())
        exit_code = 130 if interrupted else (1 if failed else 0)
        return FlightResult(exit_code, summary, self.run_dir)

    def _install_signals(self, sequencer: Sequencer) -> None:
        loop = asyncio.get_running_loop()

        def on_signal(name: str) -> None:
            self._interrupts += 1
            if self._interrupts > 1:
                raise KeyboardInterrupt
            self.status.message(f"{name}: landing every vehicle (again to leave them to their failsafes)")
            sequencer.request_stop(name)

        for signum, name in ((signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM")):
            loop.add_signal_handler(signum, on_signal, name)

    def _remove_signals(self) -> None:
        loop = asyncio.get_running_loop()
        for signum in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(signum)

    async def _loop(self, clock: Clock, state: FleetState, links: Links, sequencer: Sequencer) -> None:
        period = sequencer.period_s
        now = clock.now()
        target = now
        internal_error: Exception | None = None
        while not sequencer.finished:
            await self.law.before_tick(now, state, sequencer, OwnMotion(
                self._law_velocities(state), self.compensator.achieved_acceleration()))
            try:
                started_s, started_cpu_s = time.perf_counter(), time.thread_time()
                phase = sequencer.phase
                self._tick(now, state, links, sequencer)
                self._tick_costs.add(phase.value, time.perf_counter() - started_s, time.thread_time() - started_cpu_s)
            except Exception as error:  # noqa: BLE001 - land first, then report it
                if internal_error is not None:
                    raise
                internal_error = error
                self.status.message(f"internal error, landing: {type(error).__name__}: {error}")
                sequencer.abort(f"internal error: {type(error).__name__}: {error}", now)
            target += period
            if target <= now:
                target = now + period
            participants = [i for i, t in enumerate(sequencer.tracks)
                            if t.role in (Role.COMMANDED, Role.LANDING, Role.WAITING)]
            now = await clock.wait_until(target, participants)

    def _tick(self, now: float, state: FleetState, links: Links, sequencer: Sequencer) -> None:
        """One control tick: sequence, setpoints for every commanded vehicle, send, record."""
        self._now_s = now
        if self.link_quality is not None:
            self.link_quality.apply(now, state.link_age_s(now), sequencer)
        plan = sequencer.step(now)
        setpoints = self._setpoints(plan, state, sequencer, now)
        if sequencer.phase is Phase.FORMATION and setpoints is not None and plan.formation is not None:
            self.monitor.observe(sequencer.formation_time(now), plan.vehicles, self.names, setpoints.errors,
                                 setpoints.mu_limited, self.compensator.disturbance_capped(plan.vehicles))
        if setpoints is not None:
            setpoints = self._guard(now, plan, setpoints, sequencer)
            vehicles = plan.vehicles.tolist()
            autopilots = state.autopilots
            masks_thrusts = [autopilots[vehicle].attitude_target_thrust(thrust)
                             for vehicle, thrust in zip(vehicles, setpoints.thrust.tolist())]
            links.send_attitude_targets(vehicles, now, [mask for mask, _ in masks_thrusts],
                                        setpoints.quaternion_ned.tolist(), [thrust for _, thrust in masks_thrusts])
        self._record(now, plan, setpoints, state, sequencer)
        self._checkpoint(sequencer, state, links)

    def _checkpoint(self, sequencer: Sequencer, state: FleetState, links: Links) -> None:
        """Rewrite run.json when the phase or a vehicle's role changed, so a supervisor that is
        killed or hangs still leaves its outcome so far: at once for a new phase, at most every
        :data:`CHECKPOINT_INTERVAL_S` for roles alone (a large fleet landing changes a role
        every few ticks, and each rewrite costs a tick). A log that cannot be written is
        reported once and never stops the flight."""
        phases = len(sequencer.record.phases)
        key = (phases, tuple(t.role for t in sequencer.tracks))
        if key == self._checkpointed:
            return
        wall_s = time.monotonic()
        if (phases,) == self._checkpointed[:1] and wall_s - self._checkpoint_wall_s < CHECKPOINT_INTERVAL_S:
            return
        self._checkpointed = key
        self._checkpoint_wall_s = wall_s
        try:
            self.logs.write_summary(self._summary(sequencer, state, links, final=False), final=False)
        except OSError as error:
            if not self._checkpoint_failed:
                self._checkpoint_failed = True
                self.status.message(f"run.json not written ({error.strerror or error}); the flight goes on")

    def _guard(self, now: float, plan: TickPlan, setpoints: Setpoints, sequencer: Sequencer) -> Setpoints:
        """The last check before anything is sent: a row whose quaternion or thrust is not a
        finite number (or whose thrust is outside 0..1) is never sent. That vehicle gets a level
        attitude at ψ_d with its hover thrust for this tick (so PX4 sees no gap in the stream)
        and is landed by NAV_LAND, PX4's own controller, at the next tick; the others regroup
        as after a link loss. An event names it."""
        rows = np.concatenate([setpoints.quaternion_ned, setpoints.thrust[:, None]], axis=1)
        bad = ~np.isfinite(rows).all(axis=1) | (setpoints.thrust < 0.0) | (setpoints.thrust > 1.0)
        if not bad.any():
            return setpoints
        quaternions = setpoints.quaternion_ned.copy()
        thrusts = setpoints.thrust.copy()
        vehicles = plan.vehicles[bad]
        level = idle_setpoints(vehicles.size, sequencer.formation_yaw[vehicles], self.limits.hover_thrust[vehicles])
        quaternions[bad] = level.quaternion_ned
        thrusts[bad] = level.thrust
        for vehicle in vehicles.tolist():
            self._setpoints_replaced[vehicle] += 1
            if self._setpoints_replaced[vehicle] == 1:
                reason = "non-finite setpoint: level hover sent, landing"
                sequencer.record.events.append(f"{now:.2f} s: {self.names[vehicle]}: {reason}")
                sequencer.request_leave(vehicle, reason)
        return dataclasses.replace(setpoints, quaternion_ned=quaternions, thrust=thrusts)

    def _monitor_found(self, text: str, land: bool) -> None:
        """The convergence monitor's finding: an event, and with its ``land`` policy the end of
        the flight as a failure."""
        assert self._sequencer is not None
        if land:
            self._sequencer.abort(f"convergence monitor: {text}", self._now_s)
        else:
            self._sequencer.report(f"convergence monitor: {text}", self._now_s)

    def _law_velocities(self, state: FleetState) -> np.ndarray:
        """``(n, 3)`` the reported velocities corrected by the latest bias against the reported
        positions (:class:`VelocityBias`): what the law, the rest checks and the agents' states use."""
        return state.velocities_enu() + self.velocity_bias.bias

    def _setpoints(self, plan: TickPlan, state: FleetState, sequencer: Sequencer, now: float) -> Setpoints | None:
        vehicles = plan.vehicles
        if vehicles.size == 0:
            return None
        limits = Limits(self.limits.actuator, self.limits.hover_thrust[vehicles],
                        self.limits.thrust_min[vehicles], self.limits.thrust_max[vehicles])
        yaw = self._yaw(vehicles, plan, sequencer, state, now)
        positions = state.predicted_positions_enu(now, self.config.failsafe.telemetry_timeout_s)
        velocities = self.velocity_bias.update(state.sample_clock_s, state.positions_enu(), state.velocities_enu())
        if sequencer.phase is Phase.TAKEOFF and not self._compensating:
            everyone = np.arange(state.count)
            self.compensator.start(everyone, velocities, positions[:, 2])
            self._compensating = True
        self.compensator.advance(now, velocities, positions[:, 2])
        if plan.formation is None or plan.leader is None:
            setpoints = idle_setpoints(vehicles.size, yaw, limits.thrust_min)
            self.compensator.command(now, vehicles, np.zeros((vehicles.size, 3)))
            return setpoints
        leads = self.compensator.leads_s
        ahead = plan
        if leads.max() > 0.0 and plan.leader_ahead is not None:
            ahead = dataclasses.replace(plan, leader=leader_ahead(plan.leader_ahead, leads))
        assert ahead.leader is not None
        compensation = self.compensator.compensation(vehicles, ahead.leader[1])
        predicted_positions, predicted_velocities = self.compensator.predict(
            vehicles, positions[vehicles], velocities[vehicles])
        setpoints = self.law.setpoints(now, sequencer.phase, ahead, predicted_positions, predicted_velocities,
                                       yaw, limits, compensation)
        self.compensator.command(now, vehicles, setpoints.mu_limited)
        if ahead is plan:
            return setpoints
        errors, error_rates = self.law.tracking_errors(sequencer.phase, plan, positions[vehicles], velocities[vehicles])
        return dataclasses.replace(setpoints, errors=errors, error_rates=error_rates)

    def _yaw(self, vehicles: np.ndarray, plan: TickPlan, sequencer: Sequencer, state: FleetState,
             now: float) -> np.ndarray:
        """ψ_d of the tick: the policy's (``along_track``: the leader's heading while it moves, the
        last one while it stops), reached from each vehicle's own heading at the first tick at
        no more than ``control.yaw.max_rate_deg_s``."""
        if self.config.yaw.policy == "along_track" and plan.leader is not None and sequencer.phase is Phase.FORMATION:
            held = float(sequencer.formation_yaw[vehicles[0]])
            sequencer.formation_yaw[:] = yaw_reference.track_heading(plan.leader[1], held)
        if self._yaw_command is None:
            measured = state.euler_enu()[:, 2]
            self._yaw_command = np.where(np.isfinite(measured), measured, sequencer.formation_yaw)
            self._yaw_time_s = now
        step = self.config.yaw.max_rate_rad_s * max(now - self._yaw_time_s, 0.0)
        self._yaw_command = yaw_reference.rate_limited(self._yaw_command, sequencer.formation_yaw, step)
        self._yaw_time_s = now
        return self._yaw_command[vehicles]

    def _record(self, now: float, plan: TickPlan, setpoints: Setpoints | None, state: FleetState,
                sequencer: Sequencer) -> None:
        """One tick's CSV rows (every vehicle but those never heard), history and status."""
        phase = sequencer.phase.value
        n = state.count
        positions = state.positions_enu()
        ages = state.link_age_s(now)
        control = np.full((n, 16), np.nan)
        if setpoints is not None and plan.vehicles.size:
            control[plan.vehicles] = np.column_stack([
                setpoints.errors, setpoints.error_rates, setpoints.mu, setpoints.mu_limited,
                setpoints.euler_enu, setpoints.thrust])
        leader = np.full(3, np.nan)
        if plan.leader is not None:
            leader = plan.leader[0] + (plan.formation.leader_shift if plan.formation is not None else 0.0)
        numbers = np.column_stack([positions, state.velocities_enu(), state.euler_enu(), state.rates_flu(), control,
                                   np.broadcast_to(leader, (n, 3))])
        tracks = sequencer.tracks
        logged = [i for i, track in enumerate(tracks) if track.role is not Role.WAITING]
        modes = state.modes
        ages_list = ages.tolist()
        identities = [(self.names[i], self._system_ids[i], tracks[i].role.value) for i in logged]
        statuses = [("-", 0, ages_list[i]) if (mode := modes[i]) is None else (mode.label, int(mode.armed), ages_list[i])
                    for i in logged]

        def lines() -> list[VehicleLine]:
            altitudes = positions[:, 2].tolist()
            return [VehicleLine(self.names[i], track.role.value, mode.label if (mode := modes[i]) is not None else "-",
                                bool(mode is not None and mode.armed), ages_list[i], altitudes[i],
                                self.link_quality.live(i) if self.link_quality is not None else None)
                    for i, track in enumerate(tracks)]

        self.logs.csv.write_tick(now, phase, identities, numbers[logged], statuses)
        error_max = None
        if sequencer.phase is Phase.FORMATION and setpoints is not None and plan.formation is not None:
            tau = sequencer.formation_time(now)
            error_max = float(np.linalg.norm(setpoints.errors, axis=1).max())
            if self.config.duration_s is None or tau <= self.config.duration_s:  # not the settle at rest
                self._history.add(tau, plan.vehicles, setpoints.errors)
            if self._cruise_end_s is not None and tau > self._cruise_end_s:  # slowing to rest, then at rest
                self._stopping_error_m = max(self._stopping_error_m or 0.0, error_max)
        self._last_error_m = error_max
        events = sequencer.record.events
        for text in events[self._events_shown:]:
            self.status.message(text)
        self._events_shown = len(events)
        self.status.update(now, phase, error_max, lines)

    def _summary(self, sequencer: Sequencer | None, state: FleetState, links: Links | None,
                 final: bool = True) -> dict[str, Any]:
        config = self.config
        summary: dict[str, Any] = {
            "in_progress": not final,
            "config": str(config.source),
            "clock": self.clock_kind,
            "control_rate_hz": config.control_rate_hz,
            "vehicles": {},
        }
        if sequencer is None or links is None:
            summary["failure"] = "the links did not open"
            return summary
        summary["links"] = links.counters()
        if self.link_quality is not None:
            summary["link_quality"] = self.link_quality.summary()
        if self._bus is not None:
            summary["mqtt"] = self._bus.counters()
        record = sequencer.record
        rejected = state.rejected_counts()
        parameters = sequencer.parameters.values()
        for i, (vehicle, track) in enumerate(zip(config.vehicles, sequencer.tracks)):
            mode = state.modes[i]
            summary["vehicles"][vehicle.name] = {
                "system_id": vehicle.system_id,
                "role": track.role.value,
                "reason": track.reason,
                "last_mode": mode.label if mode else None,
                "armed": bool(mode.armed) if mode else None,
                "origin_enu_m": state.origin_enu[i].tolist(),
                "telemetry_rejected": rejected[i],
                "status_texts_suppressed": state.status_texts[i].suppressed,
                "setpoints_replaced": int(self._setpoints_replaced[i]),
                "parameters": parameters[i],
            }
        summary.update({
            "outcome": (record.outcome or sequencer.stop_reason or "stopped") if final
                       else f"in flight: phase {sequencer.phase.value}" + (f", {sequencer.stop_reason}"
                                                                            if sequencer.stop_reason else ""),
            "failure": record.failure,
            "phases": record.phases,
            "events": record.events,
            "formation_start_s": record.formation_start_s,
            "formation_start_state": record.formation_start_state,
            "origin": None if state.origin is None else vars(state.origin),
            "formation_yaw_rad": sequencer.formation_yaw.tolist(),
            "slot_assignment": record.slot_assignment,
            "separation": {"min_separation_m": config.safety.min_separation_m,
                           "action": config.safety.separation_action,
                           "closest_approach": record.closest_approach},
            "settle": record.settle,
            "stopping": {"from_formation_time_s": self._cruise_end_s, "max_error_m": self._stopping_error_m},
            "results": self._history.summary(self.names),
            "convergence_monitor": {"action": config.monitor.action, "findings": self.monitor.findings},
            "inner_loop": {
                "preset": config.inner_loop.preset,
                "model": dataclasses.asdict(config.inner_loop.model),
                "leads_s": self.compensator.leads_s.tolist(),
                "observer": config.observer is not None,
                "velocity_bias_enu_mps": dict(zip(self.names, self.velocity_bias.bias.tolist())),
                "disturbance_estimate_enu_mps2": dict(zip(self.names,
                                                          self.compensator.disturbance_estimate().tolist())),
            },
        })
        summary["tick_cost_ms"] = self._tick_costs.summary()
        summary.update(self.law.summary())
        return summary


def leader_ahead(sample: Callable[[float], LeaderSample], leads_s: np.ndarray) -> LeaderSample:
    """The leader's p_d, ṗ_d, p̈_d with each axis sampled its own lead ahead (``(3,)`` s): the
    reference each predicted axis of the state is compared with."""
    by_lead = {lead: sample(lead) for lead in set(leads_s.tolist())}
    rows = [by_lead[lead] for lead in leads_s.tolist()]
    position, velocity, acceleration = (np.array([rows[axis][k][axis] for axis in range(3)]) for k in range(3))
    return position, velocity, acceleration


def fleet_limits(config: FlightConfig) -> ActuatorLimits:
    """One ActuatorLimits for the whole fleet: the tightest of every vehicle's own."""
    limits = [v.actuator_limits for v in config.vehicles]
    return ActuatorLimits(
        max_tilt_rad=min(l.max_tilt_rad for l in limits),
        max_accel_mps2=min(l.max_accel_mps2 for l in limits),
        min_vertical_accel_mps2=max(l.min_vertical_accel_mps2 for l in limits),
    )
