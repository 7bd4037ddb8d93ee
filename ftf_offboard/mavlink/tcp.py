"""A TCP client MAVLink link (``tcp://host:port``): ArduPilot SITL's default connection.

ArduPilot SITL (and MAVProxy's ``--out tcpin:``, mavlink-routerd's TCP server) listens; we
connect. A TCP connection is one byte stream, so frames are parsed with pymavlink's robust
stream parser kept across reads (a frame split over two reads is whole; garbage becomes
BAD_DATA and is counted, never raised). When the connection drops or cannot be made, the
endpoint connects again every :data:`RECONNECT_S` until it is closed; frames sent meanwhile
are dropped and counted (``send_errors``), as a datagram to nowhere would be on UDP. While
disconnected the vehicle's telemetry stops, so the supervisor's own staleness watchdog acts
exactly as on a UDP link loss.

It offers the members of :class:`~ftf_offboard.mavlink.transport.MavlinkEndpoint` that
:class:`~ftf_offboard.supervisor.links.Links` uses (``codec``, ``counters``, ``pack``,
``pack_wire_values``, ``send_frame``, ``close``); every message is delivered from the remote's
address (the connection is point to point).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from ftf_offboard.mavlink.codec import pack_unsigned, pack_wire_values
from ftf_offboard.mavlink.tcp_server import deliver_stream_messages, set_no_delay
from ftf_offboard.mavlink.transport import Address, LinkCounters, new_codec

log = logging.getLogger(__name__)

RECONNECT_S = 0.5
"""Wait between connection attempts, seconds."""
CONNECT_TIMEOUT_S = 2.0
"""Longest wait for one connection attempt, seconds."""
READ_SIZE = 65536
"""Bytes asked for per read."""
_WRITE_BUFFER_LIMIT = 1 << 20
"""Bytes queued unsent (a peer that stopped reading) beyond which frames are dropped."""


class TcpEndpoint:
    """A MAVLink 2 client on one TCP connection, reconnecting until :meth:`close`.

    Build it in a running event loop; it starts connecting at once. ``connections`` counts the
    connections made, ``last_error`` says why the latest attempt or connection failed ("" when
    connected).
    """

    def __init__(self, address: Address, source_system: int, source_component: int,
                 on_message: Callable[[Any, Address], None]) -> None:
        self.address = address
        self.codec = new_codec(source_system, source_component)
        self.counters = LinkCounters()
        self.connections = 0
        self.last_error = "not connected yet"
        self._on_message = on_message
        self._writer: asyncio.StreamWriter | None = None
        self._closing = False
        self._task = asyncio.get_running_loop().create_task(self._run(), name=f"mavlink tcp {address[0]}:{address[1]}")

    @property
    def connected(self) -> bool:
        """True while a connection is up."""
        return self._writer is not None

    async def _run(self) -> None:
        host, port = self.address
        while not self._closing:
            try:
                reader, writer = await asyncio.wait_for(asyncio.open_connection(host, port), CONNECT_TIMEOUT_S)
            except (OSError, asyncio.TimeoutError) as error:
                self.last_error = f"cannot connect to TCP {host}:{port}: {_reason(error)}"
                await asyncio.sleep(RECONNECT_S)
                continue
            self.connections += 1
            self.last_error = ""
            set_no_delay(writer)
            self._writer = writer
            self._reset_parser()
            try:
                while True:
                    data = await reader.read(READ_SIZE)
                    if not data:
                        self.last_error = f"TCP {host}:{port} closed the connection"
                        break
                    self._receive(data)
            except OSError as error:
                self.last_error = f"TCP {host}:{port}: {_reason(error)}"
            finally:
                self._writer = None
                writer.close()
                with contextlib.suppress(OSError):
                    await writer.wait_closed()
            if not self._closing:
                log.info("%s; connecting again", self.last_error)
                await asyncio.sleep(RECONNECT_S)

    def _reset_parser(self) -> None:
        codec = self.codec
        codec.buf = bytearray()
        codec.buf_index = 0
        codec.expected_length = mavlink2.HEADER_LEN_V1 + 2

    def _receive(self, data: bytes) -> None:
        counters = self.counters
        counters.datagrams_received += 1
        try:
            messages = self.codec.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a decoder error inside pymavlink: drop the buffer, go on
            counters.malformed += 1
            self._reset_parser()
            return
        deliver_stream_messages(counters, messages, self._on_message, self.address)

    def pack(self, message: Any) -> bytes:
        """Encode ``message`` as a frame from our ids, advancing the sequence."""
        codec = self.codec
        frame = pack_unsigned(message, codec.seq, codec.srcSystem, codec.srcComponent)
        codec.seq = (codec.seq + 1) % 256
        return frame

    def pack_wire_values(self, message_id: int, wire_values: Sequence[Any]) -> bytes:
        """:meth:`pack` of the message whose payload values (wire order) are ``wire_values``."""
        codec = self.codec
        frame = pack_wire_values(message_id, wire_values, codec.seq, codec.srcSystem, codec.srcComponent)
        codec.seq = (codec.seq + 1) % 256
        return frame

    def send_frame(self, frame: bytes, addr: object = None) -> None:
        """Write one frame; dropped and counted while disconnected or when the peer stopped reading."""
        writer = self._writer
        if writer is None or writer.is_closing() or writer.transport.get_write_buffer_size() > _WRITE_BUFFER_LIMIT:
            self.counters.send_errors += 1
            return
        writer.write(frame)
        self.counters.messages_sent += 1

    def close(self) -> None:
        """Stop reconnecting and close the connection."""
        self._closing = True
        self._task.cancel()
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    async def wait_closed(self) -> None:
        """Wait until the connection task has ended (after :meth:`close`)."""
        with contextlib.suppress(asyncio.CancelledError):
            await self._task


def _reason(error: BaseException) -> str:
    if isinstance(error, asyncio.TimeoutError):
        return f"no answer within {CONNECT_TIMEOUT_S:g} s"
    return getattr(error, "strerror", None) or str(error) or type(error).__name__

