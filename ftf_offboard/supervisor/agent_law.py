"""A distributed agent's law: the rows of law (10) of its vehicles, their neighbours in other
processes heard over MQTT.

One agent process flies one vehicle or a shard of them (``ftf-offboard agent CONFIG --vehicle A
[--vehicle B …]``). Every tick it publishes each of its vehicles' states on the bus; in the
formation phase it first waits briefly for the fresh remote neighbours' states of the same time
(so agents on a lockstep simulator step together, whatever the broker's latency), then computes
μ_i of every vehicle it flies at once with :func:`~ftf_offboard.bus.shard.shard_acceleration`
(the shard's own vehicles from its own telemetry, no broker round trip) and flies them through
the limits and (23) like the supervisor. The takeoff is the supervisor's tracking law on the
shard's vehicles alone.

The agents obey the operator's commands on ``{root}/commands`` as the supervisor does: ``land``,
``leave`` and ``rtl`` for their own vehicles (or every vehicle), and ``hold`` and ``resume`` at a
time the agents agree on (:class:`~ftf_offboard.bus.agent.ClockChangeAgreement`), so that
every agent's leader stops and starts again on the same τ.

The end is agreed as well: each agent votes for each of its vehicles on
``{root}/agents/{name}/end``: ``out`` once it has left the formation, and in the settle hold at
the mission's end ``moving`` or ``at_rest``. It lands once its own vehicles are at rest and
every other vehicle's latest vote says ``at_rest`` (lately) or ``out``; an agent that lands at
the end (so agreed, or timed out) votes ``landing``, and every agent that hears it lands too.
So no vehicle is left flying the formation without the neighbours it needs (a path graph's
unpinned middle vehicle, its neighbours landed, once drifted 0.3 m on real PX4 with no
feedback at all).

Each state also carries the vehicle's hop count to a configured pin (a distance vector over the
bus, :func:`~ftf_offboard.bus.shard.hops_to_leader`): a vehicle that no longer reaches the
leader through the vehicles flying the formation is re-pinned to it or landed, by
``failsafe.on_disconnect``, as the supervisor does.

The leader's time τ is common to all agents: each announces for each of its vehicles when its
takeoff settled on ``{root}/agents/{name}/ready``, and every agent starts the formation at the
latest announced time once every vehicle of the config has announced (docs/mqtt.md). Times on
the bus are on the time the agents share
(:meth:`~ftf_offboard.supervisor.clock.Clock.shared_offset_s`).
"""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING, Any

import aiomqtt
import numpy as np

from ftf_offboard.bus.agent import ClockChangeAgreement
from ftf_offboard.bus.agent_link import AgentLink
from ftf_offboard.bus.payloads import (
    FORMATION_COMMANDS,
    MAX_STATE_ACCELERATION_MPS2,
    CommandPayload,
    VehicleStatePayload,
)
from ftf_offboard.bus.shard import RemoteStates, ShardSpec, hops_to_leader, repinned, shard_acceleration
from ftf_offboard.supervisor import failsafe
from ftf_offboard.supervisor.bus_link import apply_command
from ftf_offboard.supervisor.compensation import Compensation
from ftf_offboard.supervisor.controller import Limits, Setpoints, compute_setpoints, setpoints_from_acceleration
from ftf_offboard.supervisor.clock import WallClock
from ftf_offboard.supervisor.law_source import OwnMotion, formation_tracking_errors
from ftf_offboard.supervisor.sequencer import Phase, Role, Sequencer, TickPlan

if TYPE_CHECKING:
    from ftf_offboard.supervisor.state import FleetState

NEIGHBOUR_WAIT_S = 0.25
"""Longest wall wait, per tick, for the fresh remote neighbours' states of the tick's time, s."""
READY_REPEAT_S = 0.5
"""The ready announcements are repeated this often (clock time) through the takeoff hover and
the formation, so that the others hear them even when this agent was the last one (it then
starts at once) or they subscribed late, s."""
AGREEMENT_TIMEOUT_S = 30.0
"""Longest hover at the takeoff point waiting for the other agents' announcements, s."""
END_VOTE_REPEAT_S = 0.25
"""In the settle hold and the end-of-mission landing, each vehicle's vote is published when it
changes and repeated this often (clock time), s."""
CUT_OFF_GRACE_S = 0.5
"""A vehicle cut off from the leader (:func:`~ftf_offboard.bus.shard.hops_to_leader`) this long
(clock time) is re-pinned or landed, by ``failsafe.on_disconnect``: at the formation's start
and end the neighbours' ``in_formation`` flags change a tick apart, s."""
END_VOTE_FRESH_S = 1.0
"""An ``at_rest`` vote older than this (shared time) no longer counts the vehicle at rest: its
agent went quiet, s. (An ``out`` vote counts however old: a vehicle that left never rejoins.)"""


class AgentLaw:
    """The :class:`~ftf_offboard.supervisor.law_source.LawSource` of one agent process, for the
    vehicles of its shard (the flight's vehicles, in the shard's order).

    Args:
        link: the agent's MQTT link (the remote neighbours' states, every agent's ready time).
        spec: the shard's rows of the formation: its vehicles, the graph, every offset, gains.
        telemetry_timeout_s: a remote neighbour's state is carried forward at its velocity at
            most this long (the link's ``stale_after_s`` drops it after that).
        on_disconnect: ``failsafe.on_disconnect``: a vehicle of the shard cut off from the
            leader is re-pinned (``repin``) or landed (``land``).
    """

    def __init__(self, link: AgentLink, spec: ShardSpec, telemetry_timeout_s: float,
                 on_disconnect: str = failsafe.REPIN) -> None:
        self.link = link
        self.spec = spec
        self.telemetry_timeout_s = telemetry_timeout_s
        self.on_disconnect = on_disconnect
        self._hops_key: tuple[tuple[int, ...], tuple[tuple[str, int | None], ...]] | None = None
        self._hops = np.full(len(spec.names), spec.graph.n)
        """Each of the shard's vehicles' hop count to a configured pin (the formation's size:
        cut off, or not flying), as published with its state."""
        self._cut_off_since: dict[int, float] = {}
        self._repinned: set[int] = set()
        self._pins: np.ndarray | None = None
        self._shared_offset_s: float | None = None
        self._ready_shared_s: float | None = None
        self._settled_s: float | None = None
        self._last_ready_s = -np.inf
        self._start_shared_s: float | None = None
        self._own_at_rest = False
        self._in_settle_hold = False
        self._last_votes: list[str] = []
        self._last_vote_s = -np.inf
        self.end_reason: str | None = None
        """Why the end gate let this agent land (None: it did not, or the settle hold timed out)."""
        self.published_states = 0
        self.publish_errors = 0
        self.neighbour_wait_timeouts = 0
        self.clock_changes = ClockChangeAgreement()
        self.operator_commands: list[str] = []
        """The operator's commands this agent obeyed, as ``command`` or ``command vehicle``."""

    def formation_gate(self, settled_s: float) -> float | None:
        """The latest ready time of every vehicle, on this agent's clock, once all have announced.

        Every time is taken as the broker delivered it, this agent's own included (it hears
        its own announcements too), so all agents compute the same start to the bit."""
        assert self._shared_offset_s is not None, "the takeoff settled before a vehicle was heard"
        if self._settled_s is None:
            self._settled_s = settled_s
            self._ready_shared_s = settled_s + self._shared_offset_s
        fleet = self.spec.fleet
        ready = {name: t for name, t in self.link.ready_times.items()
                 if name in fleet and self.link.plausible_ready_time(t)}
        if set(ready) != set(fleet):
            return None
        self._start_shared_s = max(ready.values())
        return self._start_shared_s - self._shared_offset_s

    def end_gate(self, now_s: float, at_rest: bool) -> str | None:
        """The agents' agreement on the mission's end (see the module docstring): a reason to
        land now (another vehicle began its end-of-mission landing, or every vehicle of the
        formation is at rest or out), or None to keep holding."""
        self._own_at_rest = at_rest
        self._in_settle_hold = True
        own = set(self.spec.names)
        votes = {name: vote for name, vote in self.link.end_votes.items()
                 if name in self.spec.fleet and name not in own}
        landing = [name for name, vote in votes.items() if vote.vote == "landing"]
        if landing:
            self.end_reason = f"{landing[0]} began its landing at the end of the mission"
            return self.end_reason
        if not at_rest or self._shared_offset_s is None:
            return None
        shared_s = now_s + self._shared_offset_s
        for name in self.spec.fleet:
            if name in own:
                continue
            vote = votes.get(name)
            if vote is None or not (vote.vote == "out" or (vote.vote == "at_rest"
                                                             and shared_s - vote.time_s <= END_VOTE_FRESH_S)):
                return None
        self.end_reason = "at rest"
        return self.end_reason

    async def before_tick(self, now_s: float, state: FleetState, sequencer: Sequencer, motion: OwnMotion) -> None:
        """Publish the shard's vehicles' states (and their ready time while waiting for the
        others); in the formation on the vehicle clock, wait for the fresh remote neighbours'
        states of this time (agents on a lockstep simulator step together). On the wall clock
        the neighbours tick at their own phases: waiting for their state of this very time cost
        up to a period per tick (agents on real PX4 ticked at 25 Hz, not 50, and cycled at the
        tilt limit), so their latest states are carried forward by their age instead."""
        heard = state.has_position()
        if not heard.any():
            return
        self._shared_offset_s = state.clock.shared_offset_s()
        shared_s = now_s + self._shared_offset_s
        if self.link.neighbours.shared_now is None:
            clock, offset = state.clock, self._shared_offset_s
            self.link.neighbours.shared_now = lambda: clock.now() + offset
        commanded = np.array([track.role is Role.COMMANDED for track in sequencer.tracks])
        in_formation = commanded & (sequencer.phase is Phase.FORMATION)
        self._guard_cut_off(now_s, sequencer, np.flatnonzero(in_formation))
        try:
            await self._obey_operator(shared_s, sequencer)
            await self._publish_states(now_s, shared_s, state, motion, heard, in_formation)
            await self._announce_ready(now_s, sequencer, commanded)
            await self._vote_on_the_end(now_s, shared_s, sequencer, commanded)
        except aiomqtt.MqttError:
            self.publish_errors += 1
        if in_formation.any() and not isinstance(state.clock, WallClock):
            if not await self.link.wait_for_neighbours_at(shared_s, NEIGHBOUR_WAIT_S, fresh_only=True):
                self.neighbour_wait_timeouts += 1

    async def _obey_operator(self, shared_s: float, sequencer: Sequencer) -> None:
        """The operator's commands heard since the last tick, for the shard's sequencer:
        ``land``/``leave``/``rtl`` naming a vehicle of another shard are that agent's business;
        ``hold``/``resume`` are proposed to the others ``lead_s`` ahead, and every agreed
        change whose time has come is handed to the sequencer at that exact time."""
        for change in self.link.take_clock_changes():
            self.clock_changes.propose(change.command, change.time_s)
        names = list(self.spec.names)
        for command in self.link.take_commands():
            if command.command in FORMATION_COMMANDS:
                proposed_s = self.clock_changes.operator_command(command.command, shared_s)
                if proposed_s is not None:
                    self.operator_commands.append(command.command)
                    await self.link.publish_clock_change(command.command, proposed_s)
            elif command.vehicle is None or command.vehicle in names:
                self.operator_commands.append(f"{command.command} {command.vehicle or ''}".strip())
                apply_command(CommandPayload(command.command, command.vehicle), sequencer, names)
        assert self._shared_offset_s is not None
        for command, at_shared_s in self.clock_changes.due(shared_s):
            sequencer.request_hold(command == "hold", at_shared_s - self._shared_offset_s)

    async def _publish_states(self, now_s: float, shared_s: float, state: FleetState, motion: OwnMotion,
                              heard: np.ndarray, in_formation: np.ndarray) -> None:
        """Each heard vehicle's state as this agent's law sees it, on its own topic: positions
        carried to ``now_s``, the velocity made consistent with them, and the modelled
        acceleration (field ``a``)."""
        positions = state.predicted_positions_enu(now_s, self.telemetry_timeout_s)
        yaws = state.euler_enu()[:, 2].tolist()
        accelerations = np.clip(motion.accelerations_enu, -MAX_STATE_ACCELERATION_MPS2, MAX_STATE_ACCELERATION_MPS2)
        names, modes, flying = self.spec.names, state.modes, in_formation.tolist()
        for k in np.flatnonzero(heard).tolist():
            mode = modes[k]
            await self.link.publish(VehicleStatePayload(
                name=names[k],
                time_s=shared_s,
                position_enu=positions[k],
                velocity_enu=motion.velocities_enu[k],
                yaw_rad=yaws[k],
                mode=mode.label if mode is not None else "",
                armed=bool(mode is not None and mode.armed),
                in_formation=flying[k],
                acceleration_enu=accelerations[k],
                hops=int(self._hops[k]),
            ))
            self.published_states += 1

    async def _announce_ready(self, now_s: float, sequencer: Sequencer, commanded: np.ndarray) -> None:
        """The shard's settle time, for each vehicle it still commands, every
        :data:`READY_REPEAT_S` (QoS 1: all at once, so that the broker's acknowledgements are
        awaited together, not one after the other); a takeoff hover longer than
        :data:`AGREEMENT_TIMEOUT_S` fails."""
        if self._ready_shared_s is None or sequencer.phase not in (Phase.TAKEOFF, Phase.FORMATION):
            return
        assert self._settled_s is not None
        if sequencer.phase is Phase.TAKEOFF and now_s - self._settled_s > AGREEMENT_TIMEOUT_S:
            missing = [name for name in self.spec.fleet if name not in self.link.ready_times]
            sequencer.abort(f"not every agent ready within {AGREEMENT_TIMEOUT_S:g} s: {', '.join(missing)}", now_s)
            return
        if now_s - self._last_ready_s >= READY_REPEAT_S:
            self._last_ready_s = now_s
            ready_s = self._ready_shared_s
            await asyncio.gather(*(self.link.publish_ready(self.spec.names[k], ready_s)
                                   for k in np.flatnonzero(commanded).tolist()))

    def _guard_cut_off(self, now_s: float, sequencer: Sequencer, members: np.ndarray) -> None:
        """Each flying vehicle's hop count to a configured pin
        (:func:`~ftf_offboard.bus.shard.hops_to_leader`); one cut off from the leader for
        :data:`CUT_OFF_GRACE_S` is re-pinned to it (its slot tracked from p_d, until a pinned
        vehicle is within reach again) or landed, by ``failsafe.on_disconnect``, as the
        supervisor does with the vehicles a loss cuts off."""
        n = self.spec.graph.n
        if members.size == 0 or sequencer.landing_at_the_end:
            self._hops = np.full(len(self.spec.names), n)
            self._cut_off_since.clear()
            self._repinned.clear()
            self._pins = None
            return
        fresh = self.link.neighbours.fresh()
        key = (tuple(members.tolist()), tuple(sorted((name, state.hops) for name, state in fresh.items())))
        if key != self._hops_key:
            self._hops_key = key
            self._hops = np.full(len(self.spec.names), n)
            self._hops[members] = hops_to_leader(self.spec, members, dict(key[1]))
        names = self.spec.names
        for k in members.tolist():
            if self._hops[k] < n:
                self._cut_off_since.pop(k, None)
                if k in self._repinned:
                    self._repinned.discard(k)
                    sequencer.report(f"{names[k]} reaches a pinned vehicle again: unpinned", now_s)
                continue
            since = self._cut_off_since.setdefault(k, now_s)
            if now_s - since < CUT_OFF_GRACE_S or k in self._repinned:
                continue
            if self.on_disconnect == failsafe.LAND:
                sequencer.request_leave(k, "cut off from the leader (no pinned vehicle within reach)")
                self._cut_off_since.pop(k)
            else:
                self._repinned.add(k)
                sequencer.report(f"{names[k]} cut off from the leader (no pinned vehicle within reach): "
                                 "pinned to the leader", now_s)
        self._repinned &= set(members.tolist())
        repinned_members = np.array([k in self._repinned for k in members.tolist()])
        self._pins = repinned(self.spec, members, repinned_members) if repinned_members.any() else None

    async def _vote_on_the_end(self, now_s: float, shared_s: float, sequencer: Sequencer,
                               commanded: np.ndarray) -> None:
        """Each vehicle's vote on the mission's end: ``out`` for the ones it no longer commands
        (from the moment they leave, at any phase: a vehicle that left never rejoins, so the
        others need not wait for it), ``at_rest`` or ``moving`` for the others in the settle
        hold, ``landing`` for all once the end-of-mission landing began; published when they
        change and every :data:`END_VOTE_REPEAT_S` while there is anything but ``moving`` to say
        or the hold lasts."""
        if sequencer.phase not in (Phase.FORMATION, Phase.LAND):
            return
        if sequencer.landing_at_the_end:
            votes = ["landing"] * len(self.spec.names)
        else:
            holding = self._in_settle_hold and sequencer.phase is Phase.FORMATION
            rest = "at_rest" if holding and self._own_at_rest else "moving"
            votes = [rest if flying else "out" for flying in commanded.tolist()]
            if not holding and "out" not in votes:
                return
        if votes == self._last_votes and now_s - self._last_vote_s < END_VOTE_REPEAT_S:
            return
        self._last_votes, self._last_vote_s = votes, now_s
        await asyncio.gather(*(self.link.publish_end(name, shared_s, vote)
                               for name, vote in zip(self.spec.names, votes)))

    def remote_states(self, shared_s: float, leads_s: np.ndarray, leader_acceleration: np.ndarray) -> RemoteStates:
        """The fresh remote neighbours carried forward to ``shared_s`` plus each axis's lead
        ``leads_s``, as the own states were predicted, at the acceleration the neighbour's agent
        models for it (or the leader's p̈_d from a sender that does not say)."""
        fresh = self.link.neighbours.fresh()
        if not fresh:
            return {}
        heard = list(fresh.values())
        times = np.array([state.time_s for state in heard])
        positions = np.array([state.position_enu for state in heard], dtype=float)
        velocities = np.array([state.velocity_enu for state in heard], dtype=float)
        accelerations = np.array([leader_acceleration if state.acceleration_enu is None else state.acceleration_enu
                                  for state in heard], dtype=float)
        ages = np.clip(shared_s - times, 0.0, self.telemetry_timeout_s)[:, None] + leads_s
        carried = positions + velocities * ages + 0.5 * accelerations * ages * ages
        return dict(zip(fresh, zip(carried, velocities + accelerations * ages)))

    def setpoints(self, now_s: float, phase: Phase, plan: TickPlan, positions: np.ndarray,
                  velocities: np.ndarray, yaw_enu: np.ndarray, limits: Limits,
                  compensation: Compensation) -> Setpoints:
        """In the formation μ_i of (10) for every vehicle of the plan at once (the shard's
        own vehicles as predicted, the remote neighbours by :meth:`remote_states`), then
        −d̂ → limits → (23), with e_i = p_i − (p_d + Δ_i − Δ̄) of (11) recorded; before it the
        takeoff's tracking law (:func:`compute_setpoints`)."""
        assert plan.formation is not None and plan.leader is not None
        if phase is not Phase.FORMATION or self._shared_offset_s is None:
            return compute_setpoints(positions, velocities, plan.formation, plan.leader, yaw_enu, limits,
                                     disturbance=compensation.disturbance)
        remote = self.remote_states(now_s + self._shared_offset_s, compensation.leads_s,
                                    np.asarray(plan.leader[2], dtype=float))
        mu = shard_acceleration(self.spec, plan.vehicles, positions, velocities, remote, plan.leader, self._pins)
        errors, error_rates = self.tracking_errors(phase, plan, positions, velocities)
        return setpoints_from_acceleration(errors, error_rates, mu, yaw_enu, limits,
                                           disturbance=compensation.disturbance)

    def tracking_errors(self, phase: Phase, plan: TickPlan, positions: np.ndarray,
                        velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """In the formation e_i = p_i − (p_d + Δ_i − Δ̄) of the whole formation (the shard's
        plan holds its vehicles at zero offsets); before it the takeoff's (11)."""
        assert plan.leader is not None
        if phase is not Phase.FORMATION or self._shared_offset_s is None:
            return formation_tracking_errors(plan, positions, velocities)
        leader_position, leader_velocity, _ = plan.leader
        return (positions - (leader_position + self.spec.slot_offsets[plan.vehicles]),
                velocities - leader_velocity)

    def summary(self) -> dict[str, Any]:
        """run.json's ``agent`` entry: what this agent heard and published (``pin`` too for a
        one-vehicle agent, as before shards)."""
        names = self.spec.names
        one_vehicle = {"pin": self.spec.pin(names[0])} if len(names) == 1 else {}
        return {"agent": {
            "name": self.spec.name,
            "vehicles": list(names),
            "neighbours": sorted(self.spec.heard),
            **one_vehicle,
            "pins": {name: self.spec.pin(name) for name in names},
            "received_states": dict(self.link.received_states),
            "rejected_messages": self.link.rejected,
            "published_states": self.published_states,
            "publish_errors": self.publish_errors,
            "neighbour_wait_timeouts": self.neighbour_wait_timeouts,
            "ready_times_s": dict(self.link.ready_times),
            "formation_start_shared_s": self._start_shared_s,
            "end_votes": {name: vote.vote for name, vote in sorted(self.link.end_votes.items())},
            "end_reason": self.end_reason,
            "operator_commands": self.operator_commands,
        }}
