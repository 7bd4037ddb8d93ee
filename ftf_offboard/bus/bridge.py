"""The supervisor's MQTT bridge: vehicle states and status out, validated commands in."""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from dataclasses import dataclass
from types import TracebackType

import aiomqtt

from ftf_offboard.bus.payloads import CommandPayload, PayloadError, VehicleStatePayload, decode_command, encode_state
from ftf_offboard.bus.topics import Topics
from ftf_offboard.errors import UsageError

log = logging.getLogger(__name__)

DEFAULT_MQTT_PORT = 1883


@dataclass(frozen=True)
class BrokerAddress:
    """Host and TCP port of an MQTT broker."""

    host: str
    port: int = DEFAULT_MQTT_PORT

    def __str__(self) -> str:
        return f"mqtt://{self.host}:{self.port}"


def parse_broker_url(url: str) -> BrokerAddress:
    """Parse ``mqtt://HOST[:PORT]``; a ValueError names the URL and what was expected."""
    if not isinstance(url, str) or not url.startswith("mqtt://"):
        raise ValueError(f"broker URL {url!r}: expected mqtt://HOST[:PORT]")
    rest = url[len("mqtt://") :].rstrip("/")
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        host, port_text = rest, str(DEFAULT_MQTT_PORT)
    if not host or not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise ValueError(f"broker URL {url!r}: expected mqtt://HOST[:PORT] with a port from 1 to 65535")
    return BrokerAddress(host, int(port_text))


class MqttBridge:
    """Publishes vehicle states and the supervisor status; queues validated commands.

    Use as ``async with MqttBridge(broker, topics, vehicles) as bridge:``. A command payload
    that does not validate is dropped, counted in :attr:`rejected` and logged as one line
    naming the topic and the field; it never stops the bridge.
    """

    def __init__(self, broker: BrokerAddress, topics: Topics, vehicles: tuple[str, ...], *, identifier: str | None = None) -> None:
        self.broker = broker
        self.topics = topics
        self.vehicles = vehicles
        self.commands: asyncio.Queue[CommandPayload] = asyncio.Queue()
        self.rejected = 0
        self.last_rejection: str | None = None
        self._client = aiomqtt.Client(broker.host, broker.port, identifier=identifier, timeout=5.0)
        self._reader: asyncio.Task[None] | None = None

    async def __aenter__(self) -> MqttBridge:
        try:
            await self._client.__aenter__()
        except (aiomqtt.MqttError, OSError) as error:
            raise UsageError(f"mqtt broker {self.broker}: cannot connect ({error})") from None
        await self._client.subscribe(self.topics.commands, qos=1)
        self._reader = asyncio.create_task(self._read_commands(), name="mqtt-commands")
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if self._reader is not None:
            self._reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reader
        with contextlib.suppress(aiomqtt.MqttError, OSError):
            await self._client.__aexit__(exc_type, exc, tb)

    async def _read_commands(self) -> None:
        with contextlib.suppress(aiomqtt.MqttError):
            async for message in self._client.messages:
                topic = message.topic.value
                try:
                    command = decode_command(topic, message.payload, self.vehicles)  # type: ignore[arg-type]
                except PayloadError as error:
                    self.rejected += 1
                    self.last_rejection = str(error)
                    log.warning("%s", error)
                    continue
                self.commands.put_nowait(command)

    async def publish_state(self, state: VehicleStatePayload) -> None:
        """Publish one vehicle's state (QoS 0: telemetry is superseded by the next sample)."""
        await self._client.publish(self.topics.state(state.name), encode_state(state), qos=0)

    async def publish_status(self, time_s: float, phase: str, formation_error_m: float | None, in_formation: list[str]) -> None:
        """Publish the supervisor status, retained so a late subscriber sees the last one."""
        payload = {
            "t": round(time_s, 6),
            "phase": phase,
            "formation_error_m": None if formation_error_m is None else round(float(formation_error_m), 6),
            "in_formation": in_formation,
        }
        await self._client.publish(self.topics.status, json.dumps(payload).encode(), qos=0, retain=True)
