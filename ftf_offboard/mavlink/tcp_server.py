"""A listening TCP MAVLink endpoint: the simulated vehicle's side of ``tcp://host:port``.

ArduPilot SITL listens on TCP 5760 + 10·i and a ground station or the supervisor connects; the
built-in vehicle's ArduPilot personality does the same with :class:`TcpServerEndpoint`. Every
client connection is one byte stream parsed by its own pymavlink parser (a frame split over two
reads is whole; garbage is counted, never raised); what the vehicle sends goes to the client a
reply is addressed to, or to every client connected. It offers the members of
:class:`~ftf_offboard.mavlink.transport.MavlinkEndpoint` the simulator uses (``send``,
``counters``, ``local_address``, ``close``, ``wait_closed``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from ftf_offboard.errors import UsageError
from ftf_offboard.mavlink.codec import FramePacker, pack_unsigned
from ftf_offboard.mavlink.transport import Address, LinkCounters, new_codec

log = logging.getLogger(__name__)

READ_SIZE = 65536
"""Bytes asked for per read."""
CLOSE_TIMEOUT_S = 2.0
"""Longest wait for the connections to end when the endpoint closes, s."""
_WRITE_BUFFER_LIMIT = 1 << 20
"""Bytes queued unsent to one client (it stopped reading) beyond which frames to it are dropped."""


def set_no_delay(writer: asyncio.StreamWriter) -> None:
    """Switch Nagle's algorithm off on the connection: every frame goes out at once (uvloop does
    not do it by itself, and a lockstep simulator waits for each round trip)."""
    sock = writer.get_extra_info("socket")
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


class TcpServerEndpoint:
    """MAVLink 2 over every TCP connection accepted on one listening port. Build with :meth:`open`."""

    def __init__(self, source_system: int, source_component: int, on_message: Callable[[Any, Address], None]) -> None:
        self.codec = new_codec(source_system, source_component)
        self.counters = LinkCounters()
        self._on_message = on_message
        self._server: asyncio.base_events.Server | None = None
        self._clients: dict[Address, asyncio.StreamWriter] = {}
        self._tasks: set[asyncio.Task[None]] = set()

    @classmethod
    async def open(cls, *, source_system: int, source_component: int, on_message: Callable[[Any, Address], None],
                   local: Address) -> TcpServerEndpoint:
        """Listen on ``local``; a UsageError naming the address when it cannot."""
        endpoint = cls(source_system, source_component, on_message)
        try:
            endpoint._server = await asyncio.start_server(endpoint._serve, local[0], local[1], reuse_address=True)
        except OSError as error:
            raise UsageError(f"cannot listen on TCP {local[0]}:{local[1]}: {error.strerror or error}") from error
        return endpoint

    @property
    def local_address(self) -> Address:
        """The (host, port) listened on."""
        if self._server is None:
            raise RuntimeError("endpoint is not open")
        host, port = self._server.sockets[0].getsockname()[:2]
        return host, port

    @property
    def client_count(self) -> int:
        """Connections open now."""
        return len(self._clients)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        if task is not None:
            self._tasks.add(task)
        peer: Address = writer.get_extra_info("peername")[:2]
        set_no_delay(writer)
        self._clients[peer] = writer
        parser = new_codec(self.codec.srcSystem, self.codec.srcComponent)
        try:
            while True:
                data = await reader.read(READ_SIZE)
                if not data:
                    break
                self._receive(parser, data, peer)
        except (OSError, asyncio.CancelledError):
            pass
        finally:
            self._clients.pop(peer, None)
            writer.close()
            with contextlib.suppress(OSError, asyncio.CancelledError):
                await writer.wait_closed()
            if task is not None:
                self._tasks.discard(task)

    def _receive(self, parser: Any, data: bytes, peer: Address) -> None:
        counters = self.counters
        counters.datagrams_received += 1
        try:
            messages = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a decoder error inside pymavlink: drop the buffer, go on
            counters.malformed += 1
            parser.buf = bytearray()
            parser.buf_index = 0
            return
        deliver_stream_messages(counters, messages, self._on_message, peer)

    @property
    def signing(self) -> bool:
        """Always False: TCP links are never signed."""
        return False

    def pack(self, message: Any) -> bytes:
        """Encode ``message`` as an unsigned MAVLink 2 frame from this endpoint's ids, advancing
        the sequence (TCP links are never signed)."""
        codec = self.codec
        frame = pack_unsigned(message, codec.seq, codec.srcSystem, codec.srcComponent)
        codec.seq = (codec.seq + 1) % 256
        return frame

    def pack_fast(self, packer: FramePacker, wire_values: Sequence[Any]) -> bytes:
        """Like :meth:`pack`, from the payload values in wire order with a prepared packer."""
        codec = self.codec
        frame = packer.pack(wire_values, codec.seq, codec.srcSystem, codec.srcComponent)
        codec.seq = (codec.seq + 1) % 256
        return frame

    def send(self, message: Any, addr: Address | None = None) -> None:
        """Send ``message`` to the client ``addr``, or to every client connected."""
        self.send_frame(self.pack(message), addr)

    def send_frame(self, frame: bytes, addr: Address | None = None) -> None:
        """Write a packed frame to the client ``addr``, or to every client connected; a client
        whose write buffer is full misses it (counted as a send error)."""
        targets = [self._clients[addr]] if addr in self._clients else [] if addr is not None else list(self._clients.values())
        sent = False
        for writer in targets:
            if writer.is_closing() or writer.transport.get_write_buffer_size() > _WRITE_BUFFER_LIMIT:
                self.counters.send_errors += 1
                continue
            writer.write(frame)
            sent = True
        if sent:
            self.counters.messages_sent += 1

    def send_frames(self, frames: Sequence[bytes], addr: Address | None = None) -> None:
        """Write several packed frames (a stream has no datagrams to fill), in order."""
        for frame in frames:
            self.send_frame(frame, addr)

    def close(self) -> None:
        """Stop listening and close every connection."""
        if self._server is not None:
            self._server.close()
        for writer in list(self._clients.values()):
            writer.close()

    async def wait_closed(self) -> None:
        """Wait until the listener and every connection have ended (after :meth:`close`; a
        connection's reader sees the end of its stream once its writer is closed)."""
        if self._tasks:
            await asyncio.wait(set(self._tasks), timeout=CLOSE_TIMEOUT_S)
        if self._server is not None:
            await self._server.wait_closed()


def deliver_stream_messages(counters: Any, messages: list[Any], on_message: Any, peer: Address) -> None:
    """Count what a TCP stream's parser returned and hand every good message to ``on_message``
    (a BAD_DATA counts as a bad CRC or as malformed, an unknown id as such); a handler that
    raises is counted and logged in one line, and the stream carries on."""
    for message in messages:
        message_id = message.get_msgId()
        if message_id == mavlink2.MAVLINK_MSG_ID_BAD_DATA:
            if "crc" in message.reason.lower():
                counters.bad_crc += 1
            else:
                counters.malformed += 1
            continue
        if message_id == mavlink2.MAVLINK_MSG_ID_UNKNOWN:
            counters.unknown_message_id += 1
            continue
        counters.messages_received += 1
        try:
            on_message(message, peer)
        except Exception as error:  # noqa: BLE001 - as the UDP endpoint: count, log, carry on
            counters.handler_errors += 1
            log.warning("%s from TCP %s:%d: handler failed: %s: %s", message.get_type(), *peer,
                        type(error).__name__, error)
