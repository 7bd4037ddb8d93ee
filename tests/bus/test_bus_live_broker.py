"""The bus over a real mosquitto broker on 127.0.0.1: the bridge, bad payloads, and three
distributed agents that fly a formation talking only through the broker."""

from __future__ import annotations

import asyncio
import json

import aiomqtt
import numpy as np
import pytest

from ftf_offboard.ports import free_tcp_port
from ftf_offboard.bus import Topics, VehicleStatePayload, decode_state
from ftf_offboard.bus.agent import AgentSpec, agent_acceleration
from ftf_offboard.bus.agent_link import AgentLink
from ftf_offboard.bus.bridge import BrokerAddress, MqttBridge
from ftf_offboard.errors import UsageError
from ftf_offboard.metrics import convergence_time, formation_error_norms
from ftf_offboard.trajectories import CircleTrajectory

pytestmark = pytest.mark.timeout(120)


def test_bridge_publishes_states_and_queues_only_valid_commands(mosquitto_broker: tuple[str, int]) -> None:
    broker = BrokerAddress(*mosquitto_broker)
    topics = Topics("lab")

    async def scenario() -> None:
        async with aiomqtt.Client(broker.host, broker.port) as operator:
            await operator.subscribe(topics.all_states)
            await operator.subscribe(topics.status)
            async with MqttBridge(broker, topics, ("a", "b")) as bridge:
                await asyncio.sleep(0.2)
                for payload in (b"not json", b'{"command": "flip"}', b'{"command": "leave", "vehicle": "b"}'):
                    await operator.publish(topics.commands, payload, qos=1)
                command = await asyncio.wait_for(bridge.commands.get(), 5)
                assert (command.command, command.vehicle) == ("leave", "b")
                assert bridge.rejected == 2 and "field 'command'" in (bridge.last_rejection or "")
                await bridge.publish_state(VehicleStatePayload("a", 2.0, np.ones(3), np.zeros(3), mode="OFFBOARD", armed=True))
                await bridge.publish_status(2.0, "formation", 0.012, ["a", "b"])
                seen: dict[str, bytes] = {}
                async with asyncio.timeout(5):
                    async for message in operator.messages:
                        seen[message.topic.value] = message.payload  # type: ignore[assignment]
                        if len(seen) == 2:
                            break
                assert decode_state(topics.state("a"), seen[topics.state("a")]).mode == "OFFBOARD"
                assert json.loads(seen[topics.status])["phase"] == "formation"

    asyncio.run(scenario())


def test_unreachable_broker_is_a_one_line_usage_error() -> None:
    async def scenario() -> None:
        with pytest.raises(UsageError, match=r"mqtt broker mqtt://127\.0\.0\.1:\d+: cannot connect"):
            async with MqttBridge(BrokerAddress("127.0.0.1", free_tcp_port()), Topics("lab"), ("a",)):
                pass

    asyncio.run(scenario())


def test_three_agents_fly_the_formation_through_the_broker_alone(mosquitto_broker: tuple[str, int]) -> None:
    """Path graph a–b–c, only a sees the leader; each agent integrates its own double integrator
    and knows the others only from what the broker delivers."""
    broker = BrokerAddress(*mosquitto_broker)
    topics = Topics("distributed")
    names = ("a", "b", "c")
    offsets = {"a": np.array([0.0, 1.0, 0.0]), "b": np.array([-0.866, -0.5, 0.0]), "c": np.array([0.866, -0.5, 0.0])}
    neighbours = {"a": {"b": 1.0}, "b": {"a": 1.0, "c": 1.0}, "c": {"b": 1.0}}
    leader = CircleTrajectory(center=(0.0, 0.0, 5.0), radius_m=5.0, angular_rate_rad_s=-0.2, phase_rad=np.pi / 2)
    start = {"a": np.array([-5.0, 2.0, 1.0]), "b": np.array([2.0, -4.0, 0.0]), "c": np.array([1.0, 3.0, 0.0])}
    dt, steps = 0.02, 1000
    history = np.zeros((steps, 3, 3))

    async def agent(index: int, name: str) -> None:
        spec = AgentSpec(name, neighbours[name], 1.0 if name == "a" else 0.0, offsets)
        position, velocity = start[name].copy(), np.zeros(3)
        async with AgentLink(broker, topics, spec, stale_after_s=5.0) as link:
            await asyncio.sleep(0.3)  # every agent subscribed before the first state goes out
            for k in range(steps):
                t = k * dt
                await link.publish(VehicleStatePayload(name, t, position, velocity))
                assert await link.wait_for_neighbours_at(t, timeout_s=10.0), f"{name} lost its neighbours at t={t}"
                heard = {n: (s.position_enu, s.velocity_enu) for n, s in link.neighbours.fresh().items()}
                mu = agent_acceleration(spec, position, velocity, heard, leader.sample(t))
                history[k, index] = position
                position, velocity = position + dt * velocity, velocity + dt * mu
            await link.publish(VehicleStatePayload(name, steps * dt, position, velocity))
            assert link.rejected == 0

    async def scenario() -> None:
        await asyncio.gather(*(agent(i, n) for i, n in enumerate(names)))

    asyncio.run(scenario())
    times = np.arange(steps) * dt
    errors = np.array(
        [formation_error_norms(history[k], np.array([offsets[n] for n in names]), leader.sample(times[k])[0]).max() for k in range(steps)]
    )
    assert errors[0] > 1.0
    settled = convergence_time(times, errors, 1e-2)
    assert settled is not None and settled < 15.0
