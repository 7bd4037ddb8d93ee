"""The runner uses uvloop when installed, and the transport works on it over real UDP."""

from __future__ import annotations

import asyncio
import logging
from typing import Any

import pytest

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


def test_an_exception_in_a_loop_callback_is_one_line_and_the_loop_goes_on(caplog: pytest.LogCaptureFixture) -> None:
    """What a broker dying under paho-mqtt once did on uvloop: a loop callback raising KeyError.
    It is logged in one line, without a traceback, and the program carries on."""
    def broken_callback() -> None:
        raise KeyError(19)

    async def scenario() -> str:
        asyncio.get_running_loop().call_soon(broken_callback)
        await asyncio.sleep(0.05)
        return "went on"

    with caplog.at_level(logging.DEBUG):
        assert aio.run(scenario()) == "went on"
    assert len(caplog.records) == 1, caplog.text
    record = caplog.records[0]
    assert record.exc_info is None and "\n" not in record.getMessage(), caplog.text
    assert "event loop: Exception in callback" in record.getMessage() and "KeyError: 19" in record.getMessage()
