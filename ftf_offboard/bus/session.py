"""The lifecycle every MQTT user here shares: connect, subscribe, read in a task, disconnect."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from types import TracebackType
from typing import Any, Self

import aiomqtt

from ftf_offboard.bus.bridge_address import BrokerAddress
from ftf_offboard.errors import UsageError

log = logging.getLogger(__name__)

_LOGGED_HANDLER_ERRORS = 10
"""Only the first few handler errors are logged (a flood must not flood the log)."""

CONNECT_TIMEOUT_S = 5.0
"""How long connecting to the broker may take before it is an error, seconds."""

NO_DELAY = (socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
"""Every message leaves at once (paho-mqtt leaves Nagle's algorithm on): with it, a small
message written while the previous one was unacknowledged waited for the broker's delayed ACK,
≈ 40 ms on Linux; a shard's QoS 1 ready announcements, one after the other, then took 0.4 s of
its tick and the lockstep simulator stopped waiting for it."""


class MqttSession:
    """An aiomqtt client that subscribes to :meth:`subscriptions` and hands every incoming
    message to :meth:`handle` from a reader task.

    Use as ``async with Subclass(...) as session:``. Failing to reach the broker is a
    one-line :class:`~ftf_offboard.errors.UsageError` naming it.
    """

    def __init__(self, broker: BrokerAddress, identifier: str | None = None) -> None:
        self.broker = broker
        tls = None
        if broker.tls:
            tls = aiomqtt.TLSParameters(ca_certs=broker.ca_file, certfile=broker.cert_file, keyfile=broker.key_file)
        self.client = aiomqtt.Client(broker.host, broker.port, identifier=identifier, timeout=CONNECT_TIMEOUT_S,
                                     username=broker.username, password=broker.password, tls_params=tls,
                                     socket_options=(NO_DELAY,))
        self._reader: asyncio.Task[None] | None = None
        self.handler_errors = 0
        """Messages whose handling raised (dropped; the reader went on)."""

    def subscriptions(self) -> list[tuple[str, int]]:
        """(topic, QoS) pairs to subscribe to once connected."""
        raise NotImplementedError

    def handle(self, topic: str, payload: Any) -> None:
        """Take one incoming message; must not raise for bad payloads."""
        raise NotImplementedError

    async def __aenter__(self) -> Self:
        try:
            await self.client.__aenter__()
        except (aiomqtt.MqttError, OSError) as error:
            raise UsageError(f"mqtt broker {self.broker}: cannot connect ({error})") from None
        for topic, qos in self.subscriptions():
            await self.client.subscribe(topic, qos=qos)
        self._reader = asyncio.create_task(self._read(), name=f"mqtt-{type(self).__name__}")
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if self._reader is not None:
            self._reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reader
        # Leaving must never hang or fail on the broker: the session is over either way.
        with contextlib.suppress(aiomqtt.MqttError, OSError, asyncio.TimeoutError):
            await asyncio.wait_for(self.client.__aexit__(exc_type, exc, tb), CONNECT_TIMEOUT_S)

    async def _read(self) -> None:
        """Hand each message to :meth:`handle`; whatever one message raises is counted in
        :attr:`handler_errors`, logged in one line, and the reader goes on with the next: one
        client's payload must never stop the commands of the others."""
        with contextlib.suppress(aiomqtt.MqttError):
            async for message in self.client.messages:
                try:
                    self.handle(message.topic.value, message.payload)
                except Exception as error:  # noqa: BLE001 - the reader must survive any payload
                    self.handler_errors += 1
                    if self.handler_errors <= _LOGGED_HANDLER_ERRORS:
                        log.warning("mqtt %s: message dropped (%s: %.200s)", message.topic.value,
                                    type(error).__name__, error)
