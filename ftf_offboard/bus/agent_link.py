"""One agent's MQTT link: publish its vehicles' states, hear their neighbours' (distributed mode).

The agent flies one vehicle or a shard of them (:mod:`ftf_offboard.bus.shard`); either way it
subscribes to the state topics of the vehicles it needs and cannot see itself.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections import Counter
from collections.abc import Callable
from typing import Any, TypeVar

from ftf_offboard.bus.agent import HeardVehicles, NeighbourStates
from ftf_offboard.bus.bridge_address import BrokerAddress
from ftf_offboard.bus.payloads import (
    ClockChangePayload,
    CommandPayload,
    EndPayload,
    PayloadError,
    ReadyPayload,
    VehicleStatePayload,
    decode_clock_change,
    decode_command,
    decode_end,
    decode_ready,
    decode_state,
    encode_clock_change,
    encode_end,
    encode_ready,
    encode_state,
)
from ftf_offboard.bus.session import MqttSession
from ftf_offboard.bus.topics import Topics

log = logging.getLogger(__name__)

Announcement = TypeVar("Announcement", ReadyPayload, EndPayload)

MAX_QUEUED = 100
"""Operator commands (and hold/resume proposals) waiting for the agent beyond this are dropped."""


class AgentLink(MqttSession):
    """Subscribes to the state topics of ``spec``'s heard vehicles only (an agent's neighbours,
    a shard's neighbours in other shards) and keeps
    :attr:`neighbours` current; bad payloads are counted in :attr:`rejected`, never raised.
    :attr:`received_states` counts the state messages received, by the vehicle of their topic.

    Also subscribes to every agent's ready topic and keeps the announced times in
    :attr:`ready_times` (the formation start protocol of docs/mqtt.md), and to the operator's
    command topic and every agent's hold/resume proposals, queued in :attr:`commands` and
    :attr:`clock_changes` for the agent's law to take (at most :data:`MAX_QUEUED` each), and to
    every agent's end-of-mission votes, the latest per vehicle in :attr:`end_votes`.

    Use as ``async with AgentLink(broker, topics, spec) as link:``.
    """

    def __init__(self, broker: BrokerAddress, topics: Topics, spec: HeardVehicles, *, stale_after_s: float = 0.5,
                 ready_max_age_s: float = 60.0) -> None:
        super().__init__(broker, identifier=f"ftf-agent-{topics.fleet}-{spec.name}")
        self.topics = topics
        self.spec = spec
        self.neighbours = NeighbourStates(spec, stale_after_s)
        self.rejected = 0
        self.received_states: Counter[str] = Counter()
        self.ready_times: dict[str, float] = {}
        self.ready_max_age_s = ready_max_age_s
        self.commands: list[CommandPayload] = []
        self.clock_changes: list[ClockChangePayload] = []
        self.end_votes: dict[str, EndPayload] = {}
        """The latest end-of-mission vote heard for each vehicle (this agent's own included)."""
        self._heard = asyncio.Event()

    def subscriptions(self) -> list[tuple[str, int]]:
        """The heard vehicles' state topics, QoS 0 (a state is superseded by the next one), and
        every agent's ready and end-vote topics, the operator's commands and every agent's hold/resume
        proposals, QoS 1."""
        states = [(self.topics.state(name), 0) for name in self.spec.heard]
        return [*states, (self.topics.all_ready, 1), (self.topics.commands, 1), (self.topics.all_clock_changes, 1),
                (self.topics.all_ends, 1)]

    def handle(self, topic: str, payload: Any) -> None:
        """Record a neighbour's state, an agent's ready time or end-of-mission vote, an
        operator's command or an agent's hold/resume proposal; count and log anything unusable."""
        agent = self.topics.agent_of_ready_topic(topic)
        if agent is not None:
            self._handle_ready(topic, agent, payload)
            return
        if topic == self.topics.commands:
            self._queue(self.commands, topic, lambda: decode_command(topic, payload, tuple(self.spec.fleet)))
            return
        vehicle = self.topics.vehicle_of_end_topic(topic)
        if vehicle is not None:
            self._handle_end(topic, vehicle, payload)
            return
        if self.topics.agent_of_clock_topic(topic) is not None:
            self._queue(self.clock_changes, topic, lambda: decode_clock_change(topic, payload))
            return
        self.received_states[self.topics.vehicle_of_state_topic(topic) or topic] += 1
        try:
            state = decode_state(topic, payload)
        except PayloadError as error:
            self.rejected += 1
            log.warning("%s", error)
            return
        if state.name != self.topics.vehicle_of_state_topic(topic):
            self.rejected += 1
            log.warning("mqtt %s: field 'name' is %r, not the topic's vehicle", topic, state.name)
            return
        if self.neighbours.update(state):
            self._heard.set()
        elif self.neighbours.last_refusal:
            self.rejected += 1
            log.warning("mqtt %s: state refused: %s", topic, self.neighbours.last_refusal)

    def _queue(self, queue: list[Any], topic: str, decode: Any) -> None:
        try:
            message = decode()
        except PayloadError as error:
            self.rejected += 1
            log.warning("%s", error)
            return
        if len(queue) >= MAX_QUEUED:
            self.rejected += 1
            log.warning("mqtt %s: more than %d messages queued; dropped", topic, MAX_QUEUED)
            return
        queue.append(message)

    def take_commands(self) -> list[CommandPayload]:
        """The operator's commands received since the last call, oldest first."""
        taken, self.commands = self.commands, []
        return taken

    def take_clock_changes(self) -> list[ClockChangePayload]:
        """The agents' hold/resume proposals received since the last call, oldest first."""
        taken, self.clock_changes = self.clock_changes, []
        return taken

    def _announcement(self, topic: str, name: str, payload: Any, decode: Callable[[str, Any], Announcement],
                      what: str) -> Announcement | None:
        """A ready time or end vote decoded from ``payload``, or None (counted and logged) when it
        does not parse, names another vehicle than its topic's, one outside the formation (so no
        forger can grow the tables), or a time outside the window."""
        try:
            announcement = decode(topic, payload)
        except PayloadError as error:
            self.rejected += 1
            log.warning("%s", error)
            return None
        if announcement.name != name:
            self.rejected += 1
            log.warning("mqtt %s: field 'name' is %r, not the topic's vehicle", topic, announcement.name)
            return None
        if name not in self.spec.fleet:
            self.rejected += 1
            log.warning("mqtt %s: %r is no vehicle of this formation", topic, name)
            return None
        if not self.plausible_ready_time(announcement.time_s):
            self.rejected += 1
            log.warning("mqtt %s: %s time %g s is outside [now - %g s, now + %g s]", topic, what,
                        announcement.time_s, self.ready_max_age_s, self.neighbours.max_skew_s)
            return None
        return announcement

    def _handle_ready(self, topic: str, agent: str, payload: Any) -> None:
        ready = self._announcement(topic, agent, payload, decode_ready, "ready")
        if ready is not None:
            self.ready_times[agent] = ready.time_s

    def _handle_end(self, topic: str, vehicle: str, payload: Any) -> None:
        end = self._announcement(topic, vehicle, payload, decode_end, "vote")
        held = self.end_votes.get(vehicle)
        if end is not None and (held is None or end.time_s >= held.time_s):
            self.end_votes[vehicle] = end

    def plausible_ready_time(self, time_s: float) -> bool:
        """A ready time can be at most ``ready_max_age_s`` old (the agents' agreement timeout
        and a margin) and no further ahead than the clock skew allowed for states; True while
        the shared time is not known."""
        now = self.neighbours.shared_now
        if now is None:
            return True
        shared = now()
        return shared - self.ready_max_age_s <= time_s <= shared + self.neighbours.max_skew_s

    async def publish(self, state: VehicleStatePayload) -> None:
        """Publish the state of one of this agent's vehicles, on that vehicle's state topic."""
        await self.client.publish(self.topics.state(state.name), encode_state(state), qos=0)

    async def publish_ready(self, vehicle: str, time_s: float) -> None:
        """Announce that the takeoff of ``vehicle`` (one of this agent's) settled at ``time_s``
        (shared time)."""
        ready = ReadyPayload(vehicle, time_s)
        await self.client.publish(self.topics.ready(vehicle), encode_ready(ready), qos=1)

    async def publish_end(self, vehicle: str, time_s: float, vote: str) -> None:
        """Vote ``vote`` on the mission's end for ``vehicle`` (one of this agent's) at ``time_s``
        (shared time)."""
        end = EndPayload(vehicle, time_s, vote)
        await self.client.publish(self.topics.end(vehicle), encode_end(end), qos=1)

    async def publish_clock_change(self, command: str, time_s: float) -> None:
        """Propose to every agent that the operator's ``command`` take effect at ``time_s`` (shared time)."""
        change = ClockChangePayload(self.spec.name, command, time_s)
        await self.client.publish(self.topics.clock_change(self.spec.name), encode_clock_change(change), qos=1)

    async def wait_for_neighbours_at(self, time_s: float, timeout_s: float, *, fresh_only: bool = False) -> bool:
        """Wait until every neighbour has reported a state stamped ``time_s`` or later.

        With ``fresh_only``, only the neighbours currently fresh and in formation are waited
        for (a stale one is left out of the sum anyway). Returns False on timeout (the agent
        then uses whatever is fresh). This lets agents on simulated vehicles step in lockstep
        over the broker.
        """
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not self.neighbours.all_at_least(time_s, fresh_only=fresh_only):
            remaining = deadline - loop.time()
            if remaining <= 0:
                return False
            self._heard.clear()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._heard.wait(), remaining)
        return True
