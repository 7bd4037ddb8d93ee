"""A distributed agent's law: row i of law (10) from the neighbours heard over MQTT.

One agent flies one vehicle (``ftf-offboard agent``). Every tick it publishes its vehicle's
state on the bus; in the formation phase it first waits briefly for its fresh neighbours' states
of the same time (so agents on a lockstep simulator step together, whatever the broker's
latency), then computes its own μ_i with :func:`~ftf_offboard.bus.agent.agent_acceleration`
and flies it through the limits and (23) like the supervisor. The takeoff is the supervisor's
tracking law on this vehicle alone.

The agents obey the operator's commands on ``{root}/commands`` as the supervisor does: ``land``,
``leave`` and ``rtl`` for their own vehicle (or every vehicle), and ``hold`` and ``resume`` at a
time the agents agree on (:class:`~ftf_offboard.bus.agent.ClockChangeAgreement`), so that
every agent's leader stops and starts again on the same τ.

The leader's time τ is common to all agents: each announces when its takeoff settled on
``{root}/agents/{name}/ready``, and every agent starts the formation at the latest announced
time once every vehicle of the config has announced (docs/mqtt.md). Times on the bus are on the
time the agents share (:meth:`~ftf_offboard.supervisor.clock.Clock.shared_offset_s`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import aiomqtt
import numpy as np

from ftf_offboard.bus.agent import AgentSpec, ClockChangeAgreement, agent_acceleration
from ftf_offboard.bus.agent_link import AgentLink
from ftf_offboard.bus.payloads import (
    FORMATION_COMMANDS,
    MAX_STATE_ACCELERATION_MPS2,
    CommandPayload,
    VehicleStatePayload,
)
from ftf_offboard.supervisor.bus_link import apply_command
from ftf_offboard.supervisor.compensation import Compensation
from ftf_offboard.supervisor.controller import Limits, Setpoints, compute_setpoints, setpoints_from_acceleration
from ftf_offboard.supervisor.clock import WallClock
from ftf_offboard.supervisor.law_source import OwnMotion, formation_tracking_errors
from ftf_offboard.supervisor.sequencer import Phase, Role, Sequencer, TickPlan

if TYPE_CHECKING:
    from ftf_offboard.supervisor.state import FleetState

NEIGHBOUR_WAIT_S = 0.25
"""Longest wall wait, per tick, for the fresh neighbours' states of the tick's time, s."""
READY_REPEAT_S = 0.5
"""The ready announcement is repeated this often (clock time) through the takeoff hover and
the formation, so that the others hear it even when it was the last one (this agent then
starts at once) or they subscribed late, s."""
AGREEMENT_TIMEOUT_S = 30.0
"""Longest hover at the takeoff point waiting for the other agents' announcements, s."""


class AgentLaw:
    """The :class:`~ftf_offboard.supervisor.law_source.LawSource` of one agent.

    Args:
        link: the agent's MQTT link (its neighbours' states, every agent's ready time).
        spec: this vehicle's row of the formation: neighbours, pin, every offset, gains.
        fleet: every vehicle name of the config; the formation starts once all are ready.
        telemetry_timeout_s: a neighbour's state is carried forward at its velocity at most
            this long (the link's ``stale_after_s`` drops it after that).
    """

    def __init__(self, link: AgentLink, spec: AgentSpec, fleet: tuple[str, ...], telemetry_timeout_s: float) -> None:
        self.link = link
        self.spec = spec
        self.fleet = fleet
        self.telemetry_timeout_s = telemetry_timeout_s
        self._slot_offset = np.asarray(spec.offsets[spec.name], dtype=float) - spec.mean_offset
        self._shared_offset_s: float | None = None
        self._ready_shared_s: float | None = None
        self._settled_s: float | None = None
        self._last_ready_s = -np.inf
        self._start_shared_s: float | None = None
        self.published_states = 0
        self.publish_errors = 0
        self.neighbour_wait_timeouts = 0
        self.clock_changes = ClockChangeAgreement()
        self.operator_commands: list[str] = []
        """The operator's commands this agent obeyed, as ``command`` or ``command vehicle``."""

    def formation_gate(self, settled_s: float) -> float | None:
        """The latest ready time of every agent, on this agent's clock, once all have announced.

        Every time is taken as the broker delivered it, this agent's own included (it hears
        its own announcement too), so all agents compute the same start to the bit."""
        assert self._shared_offset_s is not None, "the takeoff settled before the vehicle was heard"
        if self._settled_s is None:
            self._settled_s = settled_s
            self._ready_shared_s = settled_s + self._shared_offset_s
        ready = {name: t for name, t in self.link.ready_times.items()
                 if name in self.fleet and self.link.plausible_ready_time(t)}
        if set(ready) != set(self.fleet):
            return None
        self._start_shared_s = max(ready.values())
        return self._start_shared_s - self._shared_offset_s

    async def before_tick(self, now_s: float, state: FleetState, sequencer: Sequencer, motion: OwnMotion) -> None:
        """Publish this vehicle's state (and its ready time while waiting for the others);
        in the formation on the vehicle clock, wait for the fresh neighbours' states of this
        time (agents on a lockstep simulator step together). On the wall clock the neighbours
        tick at their own phases: waiting for their state of this very time cost up to a period
        per tick (agents on real PX4 ticked at 25 Hz, not 50, and cycled at the tilt limit), so
        their latest states are carried forward by their age instead."""
        if not state.has_position()[0]:
            return
        self._shared_offset_s = state.clock.shared_offset_s()
        shared_s = now_s + self._shared_offset_s
        if self.link.neighbours.shared_now is None:
            clock, offset = state.clock, self._shared_offset_s
            self.link.neighbours.shared_now = lambda: clock.now() + offset
        commanded = sequencer.tracks[0].role is Role.COMMANDED
        try:
            await self._obey_operator(shared_s, sequencer)
            await self._publish_state(now_s, shared_s, state, motion, sequencer.phase is Phase.FORMATION and commanded)
            await self._announce_ready(now_s, sequencer)
        except aiomqtt.MqttError:
            self.publish_errors += 1
        if sequencer.phase is Phase.FORMATION and commanded and not isinstance(state.clock, WallClock):
            if not await self.link.wait_for_neighbours_at(shared_s, NEIGHBOUR_WAIT_S, fresh_only=True):
                self.neighbour_wait_timeouts += 1

    async def _obey_operator(self, shared_s: float, sequencer: Sequencer) -> None:
        """The operator's commands heard since the last tick, for this vehicle's one-vehicle
        sequencer: ``land``/``leave``/``rtl`` naming another vehicle are that agent's business;
        ``hold``/``resume`` are proposed to the others ``lead_s`` ahead, and every agreed
        change whose time has come is handed to the sequencer at that exact time."""
        for change in self.link.take_clock_changes():
            self.clock_changes.propose(change.command, change.time_s)
        for command in self.link.take_commands():
            if command.command in FORMATION_COMMANDS:
                proposed_s = self.clock_changes.operator_command(command.command, shared_s)
                if proposed_s is not None:
                    self.operator_commands.append(command.command)
                    await self.link.publish_clock_change(command.command, proposed_s)
            elif command.vehicle in (None, self.spec.name):
                self.operator_commands.append(f"{command.command} {command.vehicle or ''}".strip())
                apply_command(CommandPayload(command.command, command.vehicle), sequencer, [self.spec.name])
        assert self._shared_offset_s is not None
        for command, at_shared_s in self.clock_changes.due(shared_s):
            sequencer.request_hold(command == "hold", at_shared_s - self._shared_offset_s)

    async def _publish_state(self, now_s: float, shared_s: float, state: FleetState, motion: OwnMotion,
                             in_formation: bool) -> None:
        """The vehicle's state as this agent's law sees it: positions carried to ``now_s``, the
        velocity made consistent with them, and the modelled acceleration (field ``a``)."""
        mode = state.modes[0]
        await self.link.publish(VehicleStatePayload(
            name=self.spec.name,
            time_s=shared_s,
            position_enu=state.predicted_positions_enu(now_s, self.telemetry_timeout_s)[0],
            velocity_enu=motion.velocities_enu[0],
            yaw_rad=float(state.euler_enu()[0, 2]),
            mode=mode.label if mode is not None else "",
            armed=bool(mode is not None and mode.armed),
            in_formation=in_formation,
            acceleration_enu=np.clip(motion.accelerations_enu[0], -MAX_STATE_ACCELERATION_MPS2, MAX_STATE_ACCELERATION_MPS2),
        ))
        self.published_states += 1

    async def _announce_ready(self, now_s: float, sequencer: Sequencer) -> None:
        if self._ready_shared_s is None or sequencer.phase not in (Phase.TAKEOFF, Phase.FORMATION):
            return
        assert self._settled_s is not None
        if sequencer.phase is Phase.TAKEOFF and now_s - self._settled_s > AGREEMENT_TIMEOUT_S:
            missing = sorted(set(self.fleet) - set(self.link.ready_times))
            sequencer.abort(f"not every agent ready within {AGREEMENT_TIMEOUT_S:g} s: {', '.join(missing)}", now_s)
            return
        if now_s - self._last_ready_s >= READY_REPEAT_S:
            self._last_ready_s = now_s
            await self.link.publish_ready(self._ready_shared_s)

    def setpoints(self, now_s: float, phase: Phase, plan: TickPlan, positions: np.ndarray,
                  velocities: np.ndarray, yaw_enu: np.ndarray, limits: Limits,
                  compensation: Compensation) -> Setpoints:
        """In the formation μ_i of (10) from the heard neighbours (their states carried forward
        to this tick plus each axis's lead, as the own state was predicted, at the acceleration
        the neighbour's agent models for it, or the leader's p̈_d from a sender that does not
        say), then −d̂ → limits → (23), with e_i = p_i − (p_d + Δ_i − Δ̄) of (11)
        recorded; before it the takeoff's tracking law (:func:`compute_setpoints`)."""
        assert plan.formation is not None and plan.leader is not None
        if phase is not Phase.FORMATION or self._shared_offset_s is None:
            return compute_setpoints(positions, velocities, plan.formation, plan.leader, yaw_enu, limits,
                                     disturbance=compensation.disturbance)
        shared_s = now_s + self._shared_offset_s
        leader_acceleration = np.asarray(plan.leader[2], dtype=float)
        neighbours = {}
        for name, heard in self.link.neighbours.fresh().items():
            ages = float(np.clip(shared_s - heard.time_s, 0.0, self.telemetry_timeout_s)) + compensation.leads_s
            acceleration = leader_acceleration if heard.acceleration_enu is None else heard.acceleration_enu
            neighbours[name] = (heard.position_enu + heard.velocity_enu * ages + 0.5 * acceleration * ages * ages,
                                heard.velocity_enu + acceleration * ages)
        mu = agent_acceleration(self.spec, positions[0], velocities[0], neighbours, plan.leader)
        errors, error_rates = self.tracking_errors(phase, plan, positions, velocities)
        return setpoints_from_acceleration(errors, error_rates, mu[None, :], yaw_enu, limits,
                                           disturbance=compensation.disturbance)

    def tracking_errors(self, phase: Phase, plan: TickPlan, positions: np.ndarray,
                        velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """In the formation e_i = p_i − (p_d + Δ_i − Δ̄) of the whole formation (this vehicle's
        plan holds it alone, at a zero offset); before it the takeoff's (11)."""
        assert plan.leader is not None
        if phase is not Phase.FORMATION or self._shared_offset_s is None:
            return formation_tracking_errors(plan, positions, velocities)
        leader_position, leader_velocity, _ = plan.leader
        return positions - (leader_position + self._slot_offset), velocities - leader_velocity

    def summary(self) -> dict[str, Any]:
        """run.json's ``agent`` entry: what this agent heard and published."""
        return {"agent": {
            "name": self.spec.name,
            "neighbours": sorted(self.spec.neighbour_weights),
            "pin": self.spec.pin,
            "received_states": dict(self.link.received_states),
            "rejected_messages": self.link.rejected,
            "published_states": self.published_states,
            "publish_errors": self.publish_errors,
            "neighbour_wait_timeouts": self.neighbour_wait_timeouts,
            "ready_times_s": dict(self.link.ready_times),
            "formation_start_shared_s": self._start_shared_s,
            "operator_commands": self.operator_commands,
        }}
