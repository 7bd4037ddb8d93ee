"""SETUP_SIGNING on the built-in vehicle, as PX4's spec-aligned signing control takes it: the
first key on trust, later keys and switching off only signed with the current key, one key for
every UDP link of the vehicle, HEARTBEAT still accepted unsigned. Real UDP, a pymavlink client."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.mavlink.transport import signing_timestamp_now
from ftf_offboard.ports import free_udp_port_block
from tests.sim.conftest import Client, running_swarm

pytestmark = pytest.mark.timeout(60)

KEY = bytes(range(1, 33))
NEW_KEY = bytes(range(101, 133))
BLANK = bytes(32)
_IFLAG_SIGNED = 0x01


def _v2_client(port: int) -> Client:
    """A :class:`Client` once it speaks MAVLink 2 (mavutil switches its codec to MAVLink 2 on
    the first MAVLink 2 frame it hears; signing and message 256 need it)."""
    client = Client(port)
    client.heartbeat()
    client.mav = client.connection.mav
    assert hasattr(client.mav, "setup_signing_send")
    return client


def _signs(message) -> bool:
    """The frame carries a signature (whether or not this client checked it)."""
    return bool(message.get_msgbuf()[2] & _IFLAG_SIGNED)


def _use_key(client: Client, key: bytes | None) -> None:
    """Sign and check with ``key`` from now on (None: neither)."""
    if key is None:
        client.mav.signing.secret_key = None
        client.mav.signing.sign_outgoing = False
    else:
        client.mav.signing.secret_key = key
        client.mav.signing.sign_outgoing = True
        client.mav.signing.timestamp = signing_timestamp_now()
        client.mav.signing.stream_timestamps = {}


def _setup_signing(client: Client, key: bytes, timestamp: int | None = None) -> None:
    client.drain()
    client.mav.setup_signing_send(1, 1, list(key), signing_timestamp_now() if timestamp is None else timestamp)


def _counter(thread, name: str) -> int:
    return thread.call(lambda: thread.swarm.counters(0))[name]


def _settle_counter(thread, name: str, before: int, timeout_s: float = 3.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = _counter(thread, name)
        if value != before:
            return value
        time.sleep(0.05)
    return _counter(thread, name)


def test_the_first_key_is_taken_unsigned_and_then_holds_on_every_link() -> None:
    gcs_port = free_udp_port_block(1)
    with running_swarm(gcs_port=gcs_port) as (thread, port):
        client, gcs = _v2_client(port), _v2_client(gcs_port)
        assert not _signs(client.heartbeat())
        _setup_signing(client, KEY)
        assert _settle_counter(thread, "signing_setups", 0) == 1
        _use_key(client, KEY)
        _use_key(gcs, KEY)
        client.drain()
        gcs.drain()
        heartbeat = client.heartbeat()
        assert _signs(heartbeat) and heartbeat.get_signed()  # checked against KEY by pymavlink
        assert gcs.heartbeat().get_signed()  # the ground-station link signs with it too
        assert client.command_acks(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == [0]  # a signed command obeyed

        refused = _counter(thread, "bad_signature")
        client.mav.signing.sign_outgoing = False
        client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
        assert _settle_counter(thread, "bad_signature", refused) == refused + 1  # unsigned: refused
        heard = _counter(thread, "heartbeats")
        client.mav.heartbeat_send(6, 8, 0, 0, 0)
        assert _settle_counter(thread, "heartbeats", heard) == heard + 1  # HEARTBEAT still gets in
        assert _counter(thread, "bad_signature") == refused + 1
        client.close()
        gcs.close()


def test_a_new_key_or_switching_off_takes_the_current_key() -> None:
    with running_swarm(signing_key=KEY) as (thread, port):
        client = _v2_client(port)
        _use_key(client, KEY)
        assert client.heartbeat().get_signed()

        refused = _counter(thread, "bad_signature")
        client.mav.signing.sign_outgoing = False
        _setup_signing(client, NEW_KEY)  # unsigned: an active key is not replaced on trust
        assert _settle_counter(thread, "bad_signature", refused) == refused + 1
        assert _counter(thread, "signing_setups") == 0
        client.mav.signing.sign_outgoing = True
        client.drain()
        assert client.heartbeat().get_signed()  # still KEY

        _setup_signing(client, NEW_KEY)  # signed with the current key: taken
        assert _settle_counter(thread, "signing_setups", 0) == 1
        _use_key(client, NEW_KEY)
        client.drain()
        assert client.heartbeat().get_signed()

        _setup_signing(client, BLANK, timestamp=0)  # all-zero key, timestamp 0, signed: off
        assert _settle_counter(thread, "signing_setups", 1) == 2
        _use_key(client, None)
        client.drain()
        assert not _signs(client.heartbeat())
        assert client.command_acks(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == [0]  # unsigned obeyed again
        client.close()


def test_setup_signing_for_another_system_or_component_changes_nothing() -> None:
    with running_swarm() as (thread, port):
        client = _v2_client(port)
        client.heartbeat()
        client.mav.setup_signing_send(2, 1, list(KEY), signing_timestamp_now())
        assert _settle_counter(thread, "other_system", 0) == 1
        client.mav.setup_signing_send(1, 190, list(KEY), signing_timestamp_now())
        assert _settle_counter(thread, "invalid", 0) == 1
        client.drain()
        assert not _signs(client.heartbeat()) and _counter(thread, "signing_setups") == 0
        client.close()
