"""One agent's MQTT link: publish its own state, hear its neighbours' (distributed mode)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from types import TracebackType

import aiomqtt

from ftf_offboard.bus.agent import AgentSpec, NeighbourStates
from ftf_offboard.bus.bridge import BrokerAddress
from ftf_offboard.bus.payloads import PayloadError, VehicleStatePayload, decode_state, encode_state
from ftf_offboard.bus.topics import Topics
from ftf_offboard.errors import UsageError

log = logging.getLogger(__name__)


class AgentLink:
    """Subscribes to the state topics of ``spec``'s neighbours only and keeps
    :attr:`neighbours` current; bad payloads are counted in :attr:`rejected`, never raised.

    Use as ``async with AgentLink(broker, topics, spec) as link:``.
    """

    def __init__(self, broker: BrokerAddress, topics: Topics, spec: AgentSpec, *, stale_after_s: float = 0.5) -> None:
        self.broker = broker
        self.topics = topics
        self.spec = spec
        self.neighbours = NeighbourStates(spec, stale_after_s)
        self.rejected = 0
        self._heard = asyncio.Event()
        self._client = aiomqtt.Client(broker.host, broker.port, identifier=f"ftf-agent-{topics.fleet}-{spec.name}", timeout=5.0)
        self._reader: asyncio.Task[None] | None = None

    async def __aenter__(self) -> AgentLink:
        try:
            await self._client.__aenter__()
        except (aiomqtt.MqttError, OSError) as error:
            raise UsageError(f"mqtt broker {self.broker}: cannot connect ({error})") from None
        for name in self.spec.neighbour_weights:
            await self._client.subscribe(self.topics.state(name), qos=0)
        self._reader = asyncio.create_task(self._read(), name=f"mqtt-agent-{self.spec.name}")
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if self._reader is not None:
            self._reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reader
        with contextlib.suppress(aiomqtt.MqttError, OSError):
            await self._client.__aexit__(exc_type, exc, tb)

    async def _read(self) -> None:
        with contextlib.suppress(aiomqtt.MqttError):
            async for message in self._client.messages:
                topic = message.topic.value
                try:
                    state = decode_state(topic, message.payload)  # type: ignore[arg-type]
                except PayloadError as error:
                    self.rejected += 1
                    log.warning("%s", error)
                    continue
                if state.name != self.topics.vehicle_of_state_topic(topic):
                    self.rejected += 1
                    log.warning("mqtt %s: field 'name' is %r, not the topic's vehicle", topic, state.name)
                    continue
                if self.neighbours.update(state):
                    self._heard.set()

    async def publish(self, state: VehicleStatePayload) -> None:
        """Publish this agent's own state."""
        await self._client.publish(self.topics.state(self.spec.name), encode_state(state), qos=0)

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
