"""One agent's MQTT link: publish its own state, hear its neighbours' (distributed mode)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import Any

from ftf_offboard.bus.agent import AgentSpec, NeighbourStates
from ftf_offboard.bus.bridge_address import BrokerAddress
from ftf_offboard.bus.payloads import PayloadError, VehicleStatePayload, decode_state, encode_state
from ftf_offboard.bus.session import MqttSession
from ftf_offboard.bus.topics import Topics

log = logging.getLogger(__name__)


class AgentLink(MqttSession):
    """Subscribes to the state topics of ``spec``'s neighbours only and keeps
    :attr:`neighbours` current; bad payloads are counted in :attr:`rejected`, never raised.

    Use as ``async with AgentLink(broker, topics, spec) as link:``.
    """

    def __init__(self, broker: BrokerAddress, topics: Topics, spec: AgentSpec, *, stale_after_s: float = 0.5) -> None:
        super().__init__(broker, identifier=f"ftf-agent-{topics.fleet}-{spec.name}")
        self.topics = topics
        self.spec = spec
        self.neighbours = NeighbourStates(spec, stale_after_s)
        self.rejected = 0
        self._heard = asyncio.Event()

    def subscriptions(self) -> list[tuple[str, int]]:
        """The neighbours' state topics, QoS 0 (a state is superseded by the next one)."""
        return [(self.topics.state(name), 0) for name in self.spec.neighbour_weights]

    def handle(self, topic: str, payload: Any) -> None:
        """Record a neighbour's state; count and log anything unusable."""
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

    async def publish(self, state: VehicleStatePayload) -> None:
        """Publish this agent's own state."""
        await self.client.publish(self.topics.state(self.spec.name), encode_state(state), qos=0)

    async def wait_for_neighbours_at(self, time_s: float, timeout_s: float) -> bool:
        """Wait until every neighbour has reported a state stamped ``time_s`` or later.

        Returns False on timeout (the agent then uses whatever is fresh). This lets agents on
        simulated vehicles step in lockstep over the broker.
        """
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not self.neighbours.all_at_least(time_s):
            remaining = deadline - loop.time()
            if remaining <= 0:
                return False
            self._heard.clear()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._heard.wait(), remaining)
        return True
