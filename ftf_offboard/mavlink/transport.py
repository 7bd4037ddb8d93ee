"""One UDP socket speaking MAVLink 2: the transport under both the simulator and the supervisor.

:class:`MavlinkEndpoint` owns an asyncio datagram socket and a pymavlink ``MAVLink`` codec.
Every datagram is parsed on its own (a truncated frame in one datagram never corrupts the
next), with pymavlink's robust parsing, so garbage is counted instead of raised:

- ``bad_crc``: frames whose checksum (with the message's CRC_EXTRA) does not match;
- ``bad_signature``: with a signing key, unsigned or wrongly signed frames (MAVLink 2 signing);
- ``unknown_message_id``: well-formed frames of a message id the dialect does not define;
- ``malformed``: bytes that are no frame at all (bad prefix, bad length, truncated).

Unsigned traffic takes the fast codec of :mod:`ftf_offboard.mavlink.codec` (the same pymavlink
message objects, several times cheaper); signed traffic and anything unusual take pymavlink's
own parser. Peers are learned from incoming datagrams, the way PX4 and MAVSDK answer "whoever talks to
them"; :meth:`MavlinkEndpoint.send` goes to one address, or to the fixed remote plus every peer.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, fields
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from ftf_offboard.errors import UsageError
from ftf_offboard.mavlink.codec import (
    FramePacker,
    decode_valid_unsigned,
    message_from_wire_values,
    pack_unsigned,
    pack_wire_values,
)
from ftf_offboard.mavlink.frame_scan import FrameScanner, load_kernel

log = logging.getLogger(__name__)

Address = tuple[str, int]
MessageHandler = Callable[[Any, Address], None]
FrameHandler = Callable[[bytes, bool], None]
"""Called with each raw frame and True for incoming, False for outgoing (for .tlog writers)."""
RawHandler = Callable[[list[bytes], list[int], Address], None]
"""Called instead of the message handler with checked unsigned frames, their message ids and the
sender, for the ids the endpoint was given (:meth:`MavlinkEndpoint.take_raw`): a whole datagram's
frames in one call when they are all of those ids, else each such frame on its own."""

SIGNING_EPOCH_UNIX_S = 1_420_070_400
"""MAVLink 2 signing timestamps count 10 µs units from 2015-01-01T00:00:00Z."""

MAX_DATAGRAM_BYTES = 1400
"""Largest datagram :meth:`MavlinkEndpoint.send_frames` builds from several frames (below an
Ethernet MTU, as PX4 fills its network buffer)."""

RECEIVE_BUFFER_BYTES = 4 << 20
"""SO_RCVBUF asked for each socket, bytes (the kernel caps it at ``net.core.rmem_max``): a
supervisor port shared by 200 vehicles gets a period's telemetry in one burst, and a tick or a
preemption of a few periods must not overflow it (1 MiB dropped ~5 % of a 100-vehicle grid's
datagrams on a loaded machine, 4 MiB 0–4 %: it rides out bursts, not a receive path that falls
behind)."""
_PEER_LIMIT = 64
"""Most peers one endpoint remembers; the oldest is forgotten first (bounds memory under spoofing)."""


@dataclass
class LinkCounters:
    """What one endpoint has received, rejected and sent since it opened."""

    datagrams_received: int = 0
    messages_received: int = 0
    bad_crc: int = 0
    bad_signature: int = 0
    unknown_message_id: int = 0
    malformed: int = 0
    messages_sent: int = 0
    send_errors: int = 0
    handler_errors: int = 0

    @property
    def rejected(self) -> int:
        """Every frame or byte run that was dropped instead of delivered."""
        return self.bad_crc + self.bad_signature + self.unknown_message_id + self.malformed

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict, for logs and status lines."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def signing_timestamp_now() -> int:
    """The current MAVLink 2 signing timestamp (10 µs units since 2015)."""
    return int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000)


def new_codec(source_system: int, source_component: int, signing_key: bytes | None = None) -> Any:
    """A pymavlink MAVLink 2 codec (``MAVLink`` object) for the common dialect.

    With ``signing_key`` (32 bytes) outgoing frames are signed and incoming frames must carry a
    valid signature.
    """
    if not (1 <= source_system <= 255 and 0 <= source_component <= 255):
        raise ValueError(f"MAVLink ids must be bytes (system 1–255), got {source_system}/{source_component}")
    codec = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    codec.robust_parsing = True
    if signing_key is not None:
        configure_signing(codec, signing_key, signing_timestamp_now())
    return codec


def configure_signing(codec: Any, signing_key: bytes | None, timestamp: int,
                      accept_unsigned_ids: Collection[int] = ()) -> None:
    """Switch a pymavlink codec's MAVLink 2 signing on with ``signing_key`` (32 bytes) from
    ``timestamp`` (10 µs units since 2015), or off with None.

    With a key, outgoing frames are signed and incoming ones must carry a valid signature,
    except the message ids in ``accept_unsigned_ids`` (PX4 lets HEARTBEAT and RADIO_STATUS in
    unsigned).
    """
    signing = codec.signing
    if signing_key is None:
        signing.secret_key = None
        signing.sign_outgoing = False
        signing.allow_unsigned_callback = None
        return
    if len(signing_key) != 32:
        raise ValueError(f"a MAVLink 2 signing key is 32 bytes, got {len(signing_key)}")
    signing.secret_key = bytes(signing_key)
    signing.sign_outgoing = True
    signing.timestamp = int(timestamp)
    signing.stream_timestamps = {}
    allowed = frozenset(accept_unsigned_ids)
    signing.allow_unsigned_callback = (lambda _codec, message_id: message_id in allowed) if allowed else None


def _classify_rejection(reason: str) -> str:
    """Counter name for a pymavlink MAVLink_bad_data reason."""
    lowered = reason.lower()
    if "crc" in lowered:
        return "bad_crc"
    if "signature" in lowered:
        return "bad_signature"
    return "malformed"


def _datagrams_of(frames: Sequence[bytes]) -> list[bytes]:
    """Frames joined in order into datagrams of at most :data:`MAX_DATAGRAM_BYTES` (a frame is
    never split; one longer than that goes alone)."""
    datagrams: list[bytes] = []
    datagram: list[bytes] = []
    size = 0
    for frame in frames:
        if size + len(frame) > MAX_DATAGRAM_BYTES and datagram:
            datagrams.append(b"".join(datagram))
            datagram, size = [], 0
        datagram.append(frame)
        size += len(frame)
    datagrams.append(b"".join(datagram))
    return datagrams


class MavlinkEndpoint(asyncio.DatagramProtocol):
    """A MAVLink 2 endpoint on one UDP socket.

    Build it with :meth:`open`. ``on_message(message, address)`` is called for every valid
    message, in the event loop, as datagrams arrive; ``on_frame(raw, incoming)`` (optional) sees
    every valid frame's bytes in both directions.
    """

    def __init__(
        self,
        *,
        source_system: int,
        source_component: int,
        on_message: MessageHandler,
        remote: Address | None = None,
        on_frame: FrameHandler | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        self.codec = new_codec(source_system, source_component, signing_key)
        self._signing = signing_key is not None
        self.counters = LinkCounters()
        self.remote = remote
        self.peers: dict[Address, float] = {}
        self._on_message = on_message
        self._on_frame = on_frame
        self._raw_ids: frozenset[int] = frozenset()
        self._on_raw: RawHandler | None = None
        self._scanner = FrameScanner()
        self._transport: asyncio.DatagramTransport | None = None
        self._closed = asyncio.get_running_loop().create_future()

    @classmethod
    async def open(
        cls,
        *,
        source_system: int,
        source_component: int,
        on_message: MessageHandler,
        local: Address | None = None,
        remote: Address | None = None,
        on_frame: FrameHandler | None = None,
        signing_key: bytes | None = None,
    ) -> MavlinkEndpoint:
        """Open a socket bound to ``local`` (an ephemeral port if None) that also sends to ``remote``.

        Raises :class:`~ftf_offboard.errors.UsageError` naming the address when it cannot bind.
        """
        load_kernel()  # before the socket exists, so that no datagram waits for a compile
        loop = asyncio.get_running_loop()
        bind = local if local is not None else ("0.0.0.0", 0)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
            sock.bind(bind)
        except OSError as error:
            sock.close()
            raise UsageError(f"cannot bind UDP {bind[0]}:{bind[1]}: {error.strerror or error}") from error
        sock.setblocking(False)
        _, protocol = await loop.create_datagram_endpoint(
            lambda: cls(
                source_system=source_system,
                source_component=source_component,
                on_message=on_message,
                remote=remote,
                on_frame=on_frame,
                signing_key=signing_key,
            ),
            sock=sock,
        )
        return protocol

    @property
    def local_address(self) -> Address:
        """The (host, port) this endpoint's socket is bound to."""
        if self._transport is None:
            raise RuntimeError("endpoint is not open")
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    @property
    def is_open(self) -> bool:
        """True until :meth:`close` (or a transport error) closes the socket."""
        return self._transport is not None and not self._transport.is_closing()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:  # noqa: D102 - asyncio API
        self._transport = transport  # type: ignore[assignment]

    def connection_lost(self, exc: Exception | None) -> None:  # noqa: D102 - asyncio API
        if not self._closed.done():
            self._closed.set_result(None)

    def error_received(self, exc: Exception) -> None:
        """ICMP errors (a peer's port closed): counted, never fatal."""
        self.counters.send_errors += 1

    def datagram_received(self, data: bytes, addr: Address) -> None:
        """Parse one datagram on its own and deliver its valid messages.

        Without signing, the common cases (one valid unsigned frame, or several back to back)
        take the fast codec, checked in one compiled pass (:mod:`~ftf_offboard.mavlink.frame_scan`);
        everything else goes through pymavlink's robust parser, which classifies it.
        """
        counters = self.counters
        counters.datagrams_received += 1
        if not self._signing:
            scanned = self._scanner.scan(data)
            if scanned is not None:
                self._deliver_unsigned(*scanned, addr)
                return
        codec = self.codec
        codec.buf = bytearray()
        codec.buf_index = 0
        codec.expected_length = mavlink2.HEADER_LEN_V1 + 2
        try:
            messages = codec.parse_buffer(data) or []
        except Exception:  # noqa: BLE001
            # pymavlink's robust mode still raises on a few malformed payloads (struct errors
            # inside a message decoder); bad bytes from the wire must never stop the link.
            counters.malformed += 1
            return
        if codec.buf_len() > 0:
            counters.malformed += 1
        delivered = False
        for message in messages:
            message_id = message.get_msgId()
            if message_id == mavlink2.MAVLINK_MSG_ID_BAD_DATA:
                setattr(counters, name := _classify_rejection(message.reason), getattr(counters, name) + 1)
                continue
            if message_id == mavlink2.MAVLINK_MSG_ID_UNKNOWN:
                counters.unknown_message_id += 1
                continue
            counters.messages_received += 1
            delivered = True
            if self._on_frame is not None:
                self._on_frame(bytes(message.get_msgbuf()), True)
            self._deliver(message, addr)
        if delivered:
            self._remember_peer(addr)

    def take_raw(self, message_ids: Collection[int], handler: RawHandler) -> None:
        """From now on hand unsigned frames of ``message_ids`` to ``handler`` as checked bytes
        instead of building message objects (the supervisor's hot receive path): a datagram
        whose frames are all of those ids in one call."""
        self._raw_ids = frozenset(message_ids)
        self._on_raw = handler

    def _deliver_unsigned(self, frames: list[bytes], ids: list[int], addr: Address) -> None:
        """Deliver a datagram's checked unsigned frames (their message ids ``ids``)."""
        self.counters.messages_received += len(frames)
        raw_ids, on_frame = self._raw_ids, self._on_frame
        if on_frame is None and raw_ids.issuperset(ids):
            self._deliver_raw(frames, ids, addr)
        else:
            for frame, message_id in zip(frames, ids):
                if on_frame is not None:
                    on_frame(frame, True)
                if message_id in raw_ids:
                    self._deliver_raw([frame], [message_id], addr)
                else:
                    self._deliver(decode_valid_unsigned(frame, message_id), addr)
        self._remember_peer(addr)

    def _deliver_raw(self, frames: list[bytes], ids: list[int], addr: Address) -> None:
        """Hand checked frames to the raw handler; one that raises is counted and logged in one
        line, and the link carries on."""
        try:
            self._on_raw(frames, ids, addr)  # type: ignore[misc]
        except Exception as error:  # noqa: BLE001 - bad bytes or a handler's bug never stop the link
            self.counters.handler_errors += 1
            log.warning("message %d from %s:%d: handler failed: %s: %s", ids[0], addr[0], addr[1],
                        type(error).__name__, error)

    def _deliver(self, message: Any, addr: Address) -> None:
        """Hand one message to the handler; a handler that raises is counted and logged in one
        line, and the link carries on (a message a handler cannot take must not stop the socket)."""
        try:
            self._on_message(message, addr)
        except Exception as error:  # noqa: BLE001
            self.counters.handler_errors += 1
            log.warning(
                "%s from %s:%d: handler failed: %s: %s", message.get_type(), addr[0], addr[1], type(error).__name__, error
            )

    def _remember_peer(self, addr: Address) -> None:
        """Note ``addr`` as heard now. :attr:`peers` is kept in order of last hearing (a peer
        heard again moves to the end), so the one forgotten at the limit is the first: O(1) per
        datagram, where a search for the oldest cost ~4 µs on every datagram of a shared port
        with more vehicles than the limit."""
        peers = self.peers
        if peers.pop(addr, None) is None and len(peers) >= _PEER_LIMIT:
            del peers[next(iter(peers))]
        peers[addr] = time.monotonic()

    def pack(self, message: Any) -> bytes:
        """Encode ``message`` as a MAVLink 2 frame from this endpoint's ids, advancing the sequence."""
        codec = self.codec
        if self._signing:
            frame = bytes(message.pack(codec))
        else:
            frame = pack_unsigned(message, codec.seq, codec.srcSystem, codec.srcComponent)
        codec.seq = (codec.seq + 1) % 256
        return frame

    def pack_wire_values(self, message_id: int, wire_values: Sequence[Any]) -> bytes:
        """Like :meth:`pack`, from the payload values in wire order (arrays flattened) instead of
        a message object: the cheapest way to send one message type many times a second."""
        codec = self.codec
        if self._signing:
            frame = bytes(message_from_wire_values(message_id, wire_values).pack(codec))
        else:
            frame = pack_wire_values(message_id, wire_values, codec.seq, codec.srcSystem, codec.srcComponent)
        codec.seq = (codec.seq + 1) % 256
        return frame

    @property
    def signing(self) -> bool:
        """True when this endpoint signs what it sends (and requires signatures)."""
        return self._signing

    def set_signing(self, signing_key: bytes | None, timestamp: int | None = None,
                    accept_unsigned_ids: Collection[int] = ()) -> None:
        """Sign and check from now on with ``signing_key`` (None: stop signing), counting from
        ``timestamp`` (default: now), as a vehicle does on SETUP_SIGNING; the socket, its peers
        and the sequence numbers stay (:func:`configure_signing`)."""
        configure_signing(self.codec, signing_key, signing_timestamp_now() if timestamp is None else timestamp,
                          accept_unsigned_ids)
        self._signing = signing_key is not None

    def pack_fast(self, packer: FramePacker, wire_values: Sequence[Any]) -> bytes:
        """Like :meth:`pack_wire_values` with a prepared :class:`~ftf_offboard.mavlink.codec.FramePacker`."""
        codec = self.codec
        if self._signing:
            frame = bytes(message_from_wire_values(packer.message_id, wire_values).pack(codec))
        else:
            frame = packer.pack(wire_values, codec.seq, codec.srcSystem, codec.srcComponent)
        codec.seq = (codec.seq + 1) % 256
        return frame

    def send_frames(self, frames: Sequence[bytes], addr: Address | None = None) -> None:
        """Send packed frames like :meth:`send_frame`, several per datagram (up to
        :data:`MAX_DATAGRAM_BYTES`), in order."""
        transport = self._transport
        if transport is None or transport.is_closing() or not frames:
            return
        targets = self._targets(addr)
        if not targets:
            return
        joined = b"".join(frames)
        for datagram in (joined,) if len(joined) <= MAX_DATAGRAM_BYTES else _datagrams_of(frames):
            for target in targets:
                transport.sendto(datagram, target)
        self.counters.messages_sent += len(frames)
        if self._on_frame is not None:
            for frame in frames:
                self._on_frame(frame, False)

    def _targets(self, addr: Address | None) -> list[Address]:
        if addr is not None:
            return [addr]
        targets = list(self.peers)
        if self.remote is not None and self.remote not in self.peers:
            targets.append(self.remote)
        return targets

    def send(self, message: Any, addr: Address | None = None) -> None:
        """Send ``message`` to ``addr``, or to the fixed remote and every peer heard from."""
        self.send_frame(self.pack(message), addr)

    def send_frame(self, frame: bytes, addr: Address | None = None) -> None:
        """Send an already packed frame (see :meth:`pack`) like :meth:`send`."""
        transport = self._transport
        if transport is None or transport.is_closing():
            return
        targets = self._targets(addr)
        for target in targets:
            transport.sendto(frame, target)
        if targets:
            self.counters.messages_sent += 1
            if self._on_frame is not None:
                self._on_frame(frame, False)

    def close(self) -> None:
        """Close the socket; pending sends are dropped."""
        if self._transport is not None:
            self._transport.close()

    async def wait_closed(self) -> None:
        """Wait until the socket is closed."""
        await asyncio.shield(self._closed)
