"""The runner uses uvloop when installed, and the transport works on it over real UDP."""

from __future__ import annotations

import asyncio
from typing import Any

from ftf_offboard import aio
from ftf_offboard.mavlink.transport import MavlinkEndpoint


def test_transport_round_trip_on_the_runner_loop(udp_ports: Any) -> None:
    async def scenario() -> tuple[str, int]:
        received: list[Any] = []
        port = udp_ports(1)
        server = await MavlinkEndpoint.open(
            source_system=1, source_component=1, on_message=lambda m, a: received.append(m), local=("127.0.0.1", port)
        )
        client = await MavlinkEndpoint.open(
            source_system=255, source_component=190, on_message=lambda m, a: None, remote=("127.0.0.1", port)
        )
        for _ in range(100):
            client.send(client.codec.heartbeat_encode(6, 8, 0, 0, 4))
        for _ in range(200):
            if len(received) == 100:
                break
            await asyncio.sleep(0.01)
        client.close(), server.close()
        return type(asyncio.get_running_loop()).__module__, len(received)

    loop_module, count = aio.run(scenario())
    assert count == 100
    assert loop_module.startswith("uvloop") == (aio.event_loop_name() == "uvloop")
