"""MavlinkEndpoint over real UDP sockets on 127.0.0.1: delivery, peers, garbage, signing."""

from __future__ import annotations

import asyncio
import os
import struct
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from ftf_offboard.errors import UsageError
from ftf_offboard.mavlink.transport import _PEER_LIMIT, MavlinkEndpoint, new_codec

LOCALHOST = "127.0.0.1"


class Inbox:
    """Collects delivered messages and lets a test wait for a count."""

    def __init__(self) -> None:
        self.messages: list[tuple[Any, tuple[str, int]]] = []
        self._event = asyncio.Event()

    def __call__(self, message: Any, addr: tuple[str, int]) -> None:
        self.messages.append((message, addr))
        self._event.set()

    async def wait_for(self, count: int, timeout_s: float = 5.0) -> None:
        async def _wait() -> None:
            while len(self.messages) < count:
                self._event.clear()
                await self._event.wait()

        await asyncio.wait_for(_wait(), timeout_s)


def _heartbeat(codec: Any) -> Any:
    return codec.heartbeat_encode(2, 12, 81, 196608, 3)


async def _pair(udp_ports: Any, **server_kwargs: Any) -> tuple[MavlinkEndpoint, MavlinkEndpoint, Inbox, Inbox]:
    port = udp_ports(1)
    server_inbox, client_inbox = Inbox(), Inbox()
    server = await MavlinkEndpoint.open(
        source_system=1, source_component=1, on_message=server_inbox, local=(LOCALHOST, port), **server_kwargs
    )
    client = await MavlinkEndpoint.open(
        source_system=255, source_component=190, on_message=client_inbox, remote=(LOCALHOST, port)
    )
    return server, client, server_inbox, client_inbox


def test_messages_flow_both_ways_and_peers_are_learned(udp_ports: Any) -> None:
    async def scenario() -> None:
        server, client, server_inbox, client_inbox = await _pair(udp_ports)
        client.send(_heartbeat(client.codec))
        await server_inbox.wait_for(1)
        message, addr = server_inbox.messages[0]
        assert message.get_type() == "HEARTBEAT" and message.get_srcSystem() == 255
        assert addr[1] == client.local_address[1]
        server.send(_heartbeat(server.codec))  # no address: goes to every peer heard from
        await client_inbox.wait_for(1)
        assert client_inbox.messages[0][0].custom_mode == 196608
        assert server.counters.messages_received == 1 and server.counters.rejected == 0
        client.close(), server.close()

    asyncio.run(scenario())


def test_at_the_peer_limit_the_peer_heard_longest_ago_is_forgotten(udp_ports: Any) -> None:
    """More senders than the endpoint remembers (a shared port of a large fleet, or spoofing):
    the peers stay at the limit, a peer heard again is kept, the one unheard longest goes."""
    async def scenario() -> None:
        port = udp_ports(1)
        inbox = Inbox()
        server = await MavlinkEndpoint.open(source_system=1, source_component=1, on_message=inbox,
                                            local=(LOCALHOST, port))
        clients = [await MavlinkEndpoint.open(source_system=2 + k, source_component=1, on_message=Inbox(),
                                              remote=(LOCALHOST, port)) for k in range(_PEER_LIMIT + 2)]
        addresses = [(LOCALHOST, client.local_address[1]) for client in clients]

        async def heard(k: int) -> None:
            clients[k].send(_heartbeat(clients[k].codec))
            await inbox.wait_for(len(inbox.messages) + 1)

        for k in range(_PEER_LIMIT):
            await heard(k)
        assert list(server.peers) == addresses[:_PEER_LIMIT]
        await heard(0)  # heard again: now the most recent
        await heard(_PEER_LIMIT)  # one over the limit: the first heard and not since (client 1) goes
        assert len(server.peers) == _PEER_LIMIT
        assert addresses[1] not in server.peers and addresses[0] in server.peers
        await heard(_PEER_LIMIT + 1)
        assert addresses[2] not in server.peers
        assert list(server.peers)[-3:] == [addresses[0], addresses[_PEER_LIMIT], addresses[_PEER_LIMIT + 1]]
        for endpoint in (server, *clients):
            endpoint.close()

    asyncio.run(scenario())


def test_garbage_is_counted_and_the_link_keeps_working(udp_ports: Any) -> None:
    async def scenario() -> None:
        server, client, server_inbox, _ = await _pair(udp_ports)
        good = client.pack(_heartbeat(client.codec))
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        unknown_codec = new_codec(255, 190)
        unknown = bytearray(unknown_codec.heartbeat_encode(2, 12, 81, 0, 3).pack(unknown_codec))
        unknown[7:10] = (60000).to_bytes(3, "little")  # a message id no dialect defines
        raw = client._transport  # the client's own socket, to send raw bytes
        assert raw is not None
        addr = (LOCALHOST, server.local_address[1])
        for datagram in (os.urandom(40), bytes(bad_crc), good[:7], bytes(unknown), b"\xfd" + b"\x00" * 3):
            raw.sendto(datagram, addr)
        raw.sendto(good, addr)
        await server_inbox.wait_for(1)
        await asyncio.sleep(0.05)
        counters = server.counters
        assert len(server_inbox.messages) == 1
        assert counters.bad_crc >= 1 and counters.unknown_message_id == 1 and counters.malformed >= 2
        assert counters.datagrams_received == 6
        client.close(), server.close()

    asyncio.run(scenario())


def test_truncated_frame_does_not_eat_the_next_datagram(udp_ports: Any) -> None:
    async def scenario() -> None:
        server, client, server_inbox, _ = await _pair(udp_ports)
        good = client.pack(_heartbeat(client.codec))
        assert client._transport is not None
        client._transport.sendto(good[:-4], (LOCALHOST, server.local_address[1]))
        client.send(_heartbeat(client.codec))
        await server_inbox.wait_for(1)
        assert server.counters.malformed == 1
        client.close(), server.close()

    asyncio.run(scenario())


def test_signing_rejects_unsigned_and_wrongly_signed_frames(udp_ports: Any) -> None:
    key = bytes(range(32))

    async def scenario() -> None:
        server, client, server_inbox, _ = await _pair(udp_ports, signing_key=key)
        client.send(_heartbeat(client.codec))  # unsigned
        wrong = new_codec(255, 190, signing_key=bytes(32))
        assert client._transport is not None
        client._transport.sendto(bytes(_heartbeat(wrong).pack(wrong)), (LOCALHOST, server.local_address[1]))
        right = new_codec(255, 190, signing_key=key)
        client._transport.sendto(bytes(_heartbeat(right).pack(right)), (LOCALHOST, server.local_address[1]))
        await server_inbox.wait_for(1)
        await asyncio.sleep(0.05)
        assert len(server_inbox.messages) == 1
        assert server.counters.bad_signature == 2
        signed = server.pack(_heartbeat(server.codec))
        assert signed[2] & mavlink2.MAVLINK_IFLAG_SIGNED
        client.close(), server.close()

    asyncio.run(scenario())


def test_binding_a_port_in_use_is_a_one_line_usage_error(udp_ports: Any) -> None:
    async def scenario() -> None:
        port = udp_ports(1)
        first = await MavlinkEndpoint.open(source_system=1, source_component=1, on_message=Inbox(), local=(LOCALHOST, port))
        with pytest.raises(UsageError, match=rf"cannot bind UDP 127\.0\.0\.1:{port}"):
            await MavlinkEndpoint.open(source_system=1, source_component=1, on_message=Inbox(), local=(LOCALHOST, port))
        first.close()

    asyncio.run(scenario())


def test_sequence_numbers_advance_per_frame(udp_ports: Any) -> None:
    async def scenario() -> None:
        endpoint = await MavlinkEndpoint.open(source_system=3, source_component=1, on_message=Inbox())
        frames = [endpoint.pack(_heartbeat(endpoint.codec)) for _ in range(3)]
        assert [f[4] for f in frames] == [0, 1, 2]
        assert struct.unpack_from("<BB", frames[0], 5) == (3, 1)
        endpoint.close()

    asyncio.run(scenario())


def test_a_handler_that_raises_is_counted_and_the_link_keeps_delivering(udp_ports: Any) -> None:
    async def scenario() -> None:
        delivered: list[Any] = []

        def fragile(message: Any, addr: tuple[str, int]) -> None:
            if message.custom_mode == 13:
                raise ValueError("cannot take this one")
            delivered.append(message)

        port = udp_ports(1)
        server = await MavlinkEndpoint.open(source_system=1, source_component=1, on_message=fragile, local=(LOCALHOST, port))
        client = await MavlinkEndpoint.open(source_system=255, source_component=190, on_message=Inbox(), remote=(LOCALHOST, port))
        client.send(client.codec.heartbeat_encode(2, 12, 81, 13, 3))
        client.send(client.codec.heartbeat_encode(2, 12, 81, 14, 3))
        for _ in range(200):
            if delivered:
                break
            await asyncio.sleep(0.01)
        assert [m.custom_mode for m in delivered] == [14]
        assert server.counters.handler_errors == 1
        client.close(), server.close()

    asyncio.run(scenario())


def test_the_receive_buffer_holds_a_shared_ports_burst() -> None:
    """SO_RCVBUF is at least 4 MiB, or the kernel's cap (Linux reports twice what it grants):
    1 MiB dropped ~5 % of a 100-vehicle grid's datagrams on a loaded machine."""
    import socket
    from pathlib import Path

    async def granted() -> int:
        endpoint = await MavlinkEndpoint.open(source_system=245, source_component=190,
                                              on_message=lambda message, addr: None, local=("127.0.0.1", 0))
        try:
            return endpoint._transport.get_extra_info("socket").getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        finally:
            endpoint.close()

    cap = int(Path("/proc/sys/net/core/rmem_max").read_text())
    assert asyncio.run(granted()) >= 2 * min(4 << 20, cap)
