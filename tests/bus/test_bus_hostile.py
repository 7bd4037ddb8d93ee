"""A bus that survives its clients, over a real mosquitto: garbage on the commands topic never
stops the reader, a state stamped 1e300 cannot silence a neighbour, forged ready times outside
the window are refused."""

from __future__ import annotations

import asyncio
from typing import Any

import aiomqtt
import numpy as np
import pytest

from ftf_offboard.bus import Topics, VehicleStatePayload
from ftf_offboard.bus.agent import AgentSpec, NeighbourStates
from ftf_offboard.bus.agent_link import AgentLink
from ftf_offboard.bus.bridge import BrokerAddress, MqttBridge
from ftf_offboard.bus.payloads import (
    EndPayload,
    ReadyPayload,
    encode_end,
    encode_ready,
    encode_state,
)
from ftf_offboard.bus.session import MqttSession

pytestmark = pytest.mark.timeout(120)

GARBAGE = (b"[" * 60000, b'{"command": ' + b"9" * 5000 + b"}", b"\0" * 300_000, b'{"command": 3}', b"{}", b"")
SPEC = AgentSpec("b", {"a": 1.0}, 0.0, {"a": np.zeros(3), "b": np.ones(3)})


def _state(t: float, x: float = 0.0) -> VehicleStatePayload:
    return VehicleStatePayload("a", t, np.array([x, 0.0, 1.0]), np.zeros(3))


def test_garbage_on_the_commands_topic_never_stops_a_land_after_it(mosquitto_broker: tuple[str, int]) -> None:
    broker = BrokerAddress(*mosquitto_broker)
    topics = Topics("hostile")

    async def scenario() -> None:
        async with MqttBridge(broker, topics, ("a", "b")) as bridge, aiomqtt.Client(broker.host, broker.port) as operator:
            await asyncio.sleep(0.2)
            for round_ in range(2):
                for payload in GARBAGE:
                    await operator.publish(topics.commands, payload, qos=1)
                await operator.publish(topics.commands, b'{"command": "land"}', qos=1)
                command = await asyncio.wait_for(bridge.commands.get(), 5)
                assert command.command == "land" and command.vehicle is None
                assert bridge.rejected == (round_ + 1) * len(GARBAGE)
            assert bridge.handler_errors == 0

    asyncio.run(scenario())


class _Fragile(MqttSession):
    """A session whose handler raises on every second message."""

    def __init__(self, broker: BrokerAddress, topic: str) -> None:
        super().__init__(broker)
        self.topic = topic
        self.seen: list[Any] = []

    def subscriptions(self) -> list[tuple[str, int]]:
        return [(self.topic, 1)]

    def handle(self, topic: str, payload: Any) -> None:
        self.seen.append(payload)
        if payload.startswith(b"boom"):
            raise RecursionError("maximum recursion depth exceeded")


def test_a_handler_that_raises_is_counted_and_the_reader_goes_on(mosquitto_broker: tuple[str, int]) -> None:
    broker = BrokerAddress(*mosquitto_broker)

    async def scenario() -> None:
        async with _Fragile(broker, "fragile/x") as session, aiomqtt.Client(broker.host, broker.port) as client:
            await asyncio.sleep(0.2)
            for k in range(3):
                await client.publish("fragile/x", b"boom", qos=1)
                await client.publish("fragile/x", f"ok{k}".encode(), qos=1)
            async with asyncio.timeout(5):
                while len(session.seen) < 6:
                    await asyncio.sleep(0.02)
            assert session.seen[-1] == b"ok2" and session.handler_errors == 3

    asyncio.run(scenario())


def test_a_state_from_the_far_future_cannot_silence_a_neighbour() -> None:
    now = [100.0]
    states = NeighbourStates(SPEC, stale_after_s=5.0)
    assert states.update(_state(100.0))
    # before the shared time is known: a jump of more than the skew is refused
    assert not states.update(_state(1e300)) and "jumps" in states.last_refusal
    assert states.update(_state(100.02, x=1.0))
    states.shared_now = lambda: now[0]
    assert not states.update(_state(1e300)) and "from now" in states.last_refusal
    assert not states.update(_state(-1e300))
    now[0] = 100.04
    assert states.update(_state(100.04, x=2.0))
    assert states.fresh()["a"].position_enu[0] == 2.0


def test_a_held_state_from_the_future_is_replaced_once_the_shared_time_is_known() -> None:
    """A forged state heard first (before the agent knew the shared time) is superseded by the
    genuine ones as soon as it is known to be out of the window."""
    states = NeighbourStates(SPEC, stale_after_s=5.0)
    assert states.update(_state(1e300))
    states.shared_now = lambda: 50.0
    assert states.update(_state(50.0, x=3.0))
    assert states.fresh()["a"].time_s == 50.0


def test_the_agent_link_refuses_forged_times_over_the_broker(mosquitto_broker: tuple[str, int]) -> None:
    broker = BrokerAddress(*mosquitto_broker)
    topics = Topics("skew")

    async def scenario() -> None:
        async with AgentLink(broker, topics, SPEC, stale_after_s=5.0) as link, aiomqtt.Client(broker.host, broker.port) as forger:
            link.neighbours.shared_now = lambda: 200.0
            await asyncio.sleep(0.2)
            await forger.publish(topics.state("a"), encode_state(_state(1e300)), qos=1)
            await forger.publish(topics.ready("a"), b'{"name": "a", "t": 1e300}', qos=1)
            await forger.publish(topics.ready("a"), b'{"name": "a", "t": 5.0}', qos=1)  # 195 s before now
            await forger.publish(topics.state("a"), encode_state(_state(200.0, x=4.0)), qos=1)
            await forger.publish(topics.ready("a"), encode_ready(ReadyPayload("a", 190.0)), qos=1)
            async with asyncio.timeout(5):
                while "a" not in link.neighbours.fresh() or "a" not in link.ready_times:
                    await asyncio.sleep(0.02)
            assert link.neighbours.fresh()["a"].position_enu[0] == 4.0
            assert link.ready_times == {"a": 190.0}
            assert link.rejected == 3

    asyncio.run(scenario())


def test_the_agent_link_keeps_each_vehicles_latest_plausible_end_vote(mosquitto_broker: tuple[str, int]) -> None:
    """A vote for a vehicle outside the formation, under another vehicle's topic, outside the
    time window or older than the one held is refused or ignored; the dictionary of votes
    cannot be grown by a forger."""
    broker = BrokerAddress(*mosquitto_broker)
    topics = Topics("end-votes")

    async def scenario() -> None:
        async with AgentLink(broker, topics, SPEC) as link, aiomqtt.Client(broker.host, broker.port) as forger:
            link.neighbours.shared_now = lambda: 200.0
            await asyncio.sleep(0.2)
            for k in range(20):
                await forger.publish(topics.end(f"x{k}"), encode_end(EndPayload(f"x{k}", 200.0, "landing")), qos=1)
            await forger.publish(topics.end("a"), encode_end(EndPayload("b", 200.0, "landing")), qos=1)
            await forger.publish(topics.end("a"), encode_end(EndPayload("a", 1e300, "landing")), qos=1)
            await forger.publish(topics.end("a"), b'{"name": "a", "t": 200, "vote": "halt"}', qos=1)
            await forger.publish(topics.end("a"), encode_end(EndPayload("a", 199.5, "at_rest")), qos=1)
            await forger.publish(topics.end("a"), encode_end(EndPayload("a", 199.0, "moving")), qos=1)  # older
            await forger.publish(topics.end("b"), encode_end(EndPayload("b", 199.8, "out")), qos=1)
            async with asyncio.timeout(5):
                while "b" not in link.end_votes:
                    await asyncio.sleep(0.02)
            assert link.end_votes == {"a": EndPayload("a", 199.5, "at_rest"), "b": EndPayload("b", 199.8, "out")}
            assert link.rejected == 23

    asyncio.run(scenario())
