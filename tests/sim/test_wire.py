"""Telemetry packed without message objects (:mod:`ftf_offboard.sim.wire`) is byte-for-byte what
pymavlink packs from the builders' messages, and several frames share a datagram on the wire."""

from __future__ import annotations

import asyncio
import math
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.frames import PX4_SITL_HOME
from ftf_offboard.mavlink.codec import (
    FramePacker,
    decode_valid_unsigned,
    pack_wire_values,
    split_unsigned,
)
from ftf_offboard.mavlink.transport import (
    MAX_DATAGRAM_BYTES,
    MavlinkEndpoint,
    new_codec,
)
from ftf_offboard.sim.clock import SimClock
from ftf_offboard.sim.fleet import Fleet
from ftf_offboard.sim.telemetry import BUILDERS, capture_snapshot
from ftf_offboard.sim.vehicle import Vehicle
from ftf_offboard.sim.wire import (
    BATCH_BUILDERS,
    WIRE_BUILDERS,
    fleet_telemetry_frames,
    telemetry_frames,
)


def _snapshot(rng: np.random.Generator, n: int, odd: bool) -> Any:
    def arr(scale: float) -> np.ndarray:
        values = rng.normal(scale=scale, size=(n, 3))
        if odd:
            values[0, 0], values[-1, 1] = np.nan, np.inf
        return values

    return capture_snapshot(int(rng.integers(0, 2**31)), arr(50.0), arr(400.0), arr(2.0), arr(3.0),
                            rng.normal(size=(n, 3)), PX4_SITL_HOME, arr(0.5), rng.uniform(-0.2, 1.2, n), arr(10.0),
                            rng.integers(0, 3, n))


@pytest.mark.parametrize("odd", [False, True], ids=["finite", "nan-and-inf"])
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_fast_frames_are_pymavlinks_frames(odd: bool) -> None:
    rng = np.random.default_rng(7)
    n = 5
    fleet = Fleet(np.zeros((n, 3)), list(range(1, n + 1)), {}, SimClock(1000, 1.0))
    for trial in range(20):
        snap = _snapshot(rng, n, odd)
        vehicles = [Vehicle(i, fleet, PX4_SITL_HOME, lambda snap=snap: snap, lambda _: None) for i in range(n)]
        for message_id, (packer, values) in WIRE_BUILDERS.items():
            for vehicle in vehicles:
                sequence = (trial * 7 + vehicle.index) % 256
                message = BUILDERS[message_id](vehicle, snap)
                expected = bytes(message.pack(mavlink.MAVLink(None, srcSystem=vehicle.system_id, srcComponent=1)
                                              if sequence == 0 else _codec_at(vehicle.system_id, sequence)))
                assert packer.pack(values(vehicle, snap), sequence, vehicle.system_id, 1) == expected


@pytest.mark.parametrize("odd", [False, True], ids=["finite", "nan-and-inf"])
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_a_fleets_frames_packed_together_are_each_links_frames(odd: bool) -> None:
    rng = np.random.default_rng(11)
    n = 6
    fleet = Fleet(np.zeros((n, 3)), list(range(1, n + 1)), {}, SimClock(1000, 1.0))
    wall_clock = {mavlink.MAVLINK_MSG_ID_SYSTEM_TIME}  # reads the wall clock: differs call to call
    due = [mavlink.MAVLINK_MSG_ID_HEARTBEAT, *BATCH_BUILDERS,
           *sorted(set(BUILDERS) - set(BATCH_BUILDERS) - wall_clock)]
    assert set(WIRE_BUILDERS) <= set(BATCH_BUILDERS)

    def endpoints(first_sequences: list[int]) -> list[MavlinkEndpoint]:
        links = []
        for vehicle, sequence in enumerate(first_sequences):
            endpoint = MavlinkEndpoint(source_system=vehicle + 1, source_component=1, on_message=lambda m, a: None)
            endpoint.codec.seq = sequence
            links.append(endpoint)
        return links

    async def run() -> None:
        for _trial in range(5):
            snap = _snapshot(rng, n, odd)
            vehicles = [Vehicle(i, fleet, PX4_SITL_HOME, lambda snap=snap: snap, lambda _: None) for i in range(n)]
            order = rng.permutation(n)
            members = [vehicles[i] for i in order[:4]]
            first = rng.integers(0, 256, 4).tolist()
            together, alone = endpoints(first), endpoints(first)
            frames = fleet_telemetry_frames(members, together, snap, due)
            for j, (vehicle, endpoint) in enumerate(zip(members, alone)):
                assert [column[j] for column in frames] == telemetry_frames(vehicle, snap, due, endpoint)
            assert [e.codec.seq for e in together] == [e.codec.seq for e in alone] == [(s + len(due)) % 256 for s in first]

    asyncio.run(run())


def _codec_at(system_id: int, sequence: int) -> Any:
    codec = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
    codec.seq = sequence
    return codec


def test_frame_packer_matches_pack_wire_values_for_every_field_type() -> None:
    rng = np.random.default_rng(3)
    cases = {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT: lambda: (int(rng.integers(0, 2**32)), 2, 12, 81, 4, 3),
        mavlink.MAVLINK_MSG_ID_STATUSTEXT: lambda: (6, b"Armed by external command", 0, 0),
        mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: lambda: (
            1234, *rng.normal(size=4), 0.0, 0.0, 0.0, 0.5, 1, 1, 7),
        mavlink.MAVLINK_MSG_ID_SYS_STATUS: lambda: (0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
    }
    for message_id, make in cases.items():
        packer = FramePacker(message_id)
        for sequence in (0, 1, 255):
            values = make()
            assert packer.pack(values, sequence, 9, 1) == pack_wire_values(message_id, values, sequence, 9, 1)


def test_split_unsigned_cuts_back_to_back_frames_and_refuses_anything_else() -> None:
    codec = new_codec(3, 1)
    frames = [bytes(codec.attitude_encode(k, 0.1, 0.2, 0.3, 0, 0, 0).pack(codec)) for k in range(3)]
    assert split_unsigned(b"".join(frames)) == frames
    assert split_unsigned(b"".join(frames)[:-1]) is None
    assert split_unsigned(b"".join(frames) + b"\x00") is None
    assert split_unsigned(b"\xfe" + frames[0][1:]) is None


def test_frames_share_datagrams_and_arrive_in_order_with_counters() -> None:
    async def run() -> None:
        received: list[Any] = []
        datagrams: list[int] = []
        server = await MavlinkEndpoint.open(source_system=245, source_component=191,
                                            on_message=lambda m, a: received.append(m), local=("127.0.0.1", 0))
        original = server.datagram_received

        def counting(data: bytes, addr: Any) -> None:
            datagrams.append(len(data))
            original(data, addr)

        server.datagram_received = counting  # type: ignore[method-assign]
        client = await MavlinkEndpoint.open(source_system=4, source_component=1, on_message=lambda m, a: None,
                                            remote=server.local_address)
        packer = FramePacker(mavlink.MAVLINK_MSG_ID_ATTITUDE)
        frames = [client.pack_fast(packer, (k, 0.1 * k, 0.2, 0.3, 0.0, 0.0, 0.0)) for k in range(60)]
        client.send_frames(frames)
        for _ in range(200):
            if len(received) == 60:
                break
            await asyncio.sleep(0.01)
        assert [m.time_boot_ms for m in received] == list(range(60))
        assert [m.get_seq() for m in received] == [k % 256 for k in range(60)]
        assert 1 < len(datagrams) < 60 and max(datagrams) <= MAX_DATAGRAM_BYTES
        assert client.counters.messages_sent == 60 and server.counters.messages_received == 60
        bad = bytearray(frames[1])
        bad[-1] ^= 0xFF
        server.datagram_received(frames[0] + bytes(bad) + frames[2], ("127.0.0.1", 9))
        assert len(received) == 62 and server.counters.bad_crc == 1
        client.close()
        server.close()

    asyncio.run(run())


@pytest.mark.parametrize("pack", [False, True], ids=["one-frame-per-datagram", "packed"])
def test_swarm_packs_a_periods_telemetry_into_one_datagram_only_when_asked(pack: bool) -> None:
    import socket

    from ftf_offboard.ports import free_udp_port_block
    from ftf_offboard.sim import Swarm, SwarmOptions

    async def run() -> list[list[bytes]]:
        base = free_udp_port_block(2)
        listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        listener.bind(("127.0.0.1", base))
        listener.setblocking(False)
        swarm = Swarm(SwarmOptions(count=1, target_base_port=base, bind_base_port=base + 1, pack_datagrams=pack))
        await swarm.start(run_clock=False)
        swarm.advance(0.2)
        await swarm.stop()
        datagrams = []
        while True:
            try:
                datagrams.append(listener.recv(65536))
            except BlockingIOError:
                break
        listener.close()
        return [split_unsigned(d) for d in datagrams]  # type: ignore[misc]

    datagrams = asyncio.run(run())
    assert datagrams and all(frames is not None for frames in datagrams)
    sizes = [len(frames) for frames in datagrams]
    assert (max(sizes) > 1) == pack
    codec = new_codec(245, 190)
    kinds = {codec.parse_buffer(frame)[0].get_type() for frames in datagrams for frame in frames}
    assert {"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"} <= kinds


def _swarm_telemetry(count: int, seconds: float, signing_key: bytes | None = None) -> list[bytes]:
    """Every datagram ``count`` vehicles sharing one target port send in ``seconds`` of lockstep
    time, stepped without a client; vehicle i starts at its own point (i, 2 i, 0) m, so every
    vehicle's positions differ from every other's."""
    import socket

    from ftf_offboard.ports import free_udp_port_block
    from ftf_offboard.sim import Swarm, SwarmOptions

    async def run() -> list[bytes]:
        base = free_udp_port_block(count + 1)
        listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        listener.bind(("127.0.0.1", base))
        listener.setblocking(False)
        swarm = Swarm(SwarmOptions(count=count, target_base_port=base, single_target_port=True,
                                   bind_base_port=base + 1, pack_datagrams=True, signing_key=signing_key,
                                   initial_positions_enu=[[i, 2.0 * i, 0.0] for i in range(count)]))
        await swarm.start(run_clock=False)
        datagrams = []
        for _ in range(round(seconds / 0.02)):
            swarm.advance(0.02)
            while True:
                try:
                    datagrams.append(listener.recv(65536))
                except BlockingIOError:
                    break
        await swarm.stop()
        listener.close()
        return datagrams

    return asyncio.run(run())


def test_a_large_fleet_packed_together_sends_what_a_small_one_sends_link_by_link() -> None:
    from ftf_offboard.sim.wire import FLEET_PACKING_MIN_LINKS

    seconds, large_count = 0.5, 2 * FLEET_PACKING_MIN_LINKS + 4
    per_vehicle: dict[int, dict[tuple[int, int], list[Any]]] = {}
    for count in (FLEET_PACKING_MIN_LINKS - 1, large_count):
        parser = new_codec(245, 190)
        received: dict[tuple[int, int], list[Any]] = {}
        sequences: dict[int, list[int]] = {}
        for datagram in _swarm_telemetry(count, seconds):
            for message in parser.parse_buffer(datagram) or []:
                received.setdefault((message.get_srcSystem(), message.get_msgId()), []).append(message)
                sequences.setdefault(message.get_srcSystem(), []).append(message.get_seq())
        assert parser.total_receive_errors == 0
        assert set(sequences) == set(range(1, count + 1))
        for system, seqs in sequences.items():
            assert len(seqs) > 100 and seqs == [k % 256 for k in range(len(seqs))], f"system {system}"
        per_vehicle[count] = received
    small, large = per_vehicle.values()
    for (system, message_id), messages in small.items():
        assert len(large[(system, message_id)]) == len(messages), (system, message_id)
        if message_id in BATCH_BUILDERS:  # the fleet-packed streams: the same payload bytes, vehicle by vehicle
            assert [bytes(m.get_payload()) for m in large[(system, message_id)]] == [
                bytes(m.get_payload()) for m in messages], (system, message_id)
    first_fixes = {(large[(system, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)][0].lat,
                    large[(system, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)][0].lon)
                   for system in range(1, large_count + 1)}
    assert len(first_fixes) == large_count, "every vehicle reports its own position, not another's"


def test_a_large_signed_fleet_signs_every_frame_link_by_link() -> None:
    from ftf_offboard.mavlink.transport import configure_signing, signing_timestamp_now
    from ftf_offboard.sim.wire import FLEET_PACKING_MIN_LINKS

    key = bytes(range(32))
    count = FLEET_PACKING_MIN_LINKS + 2
    parser = new_codec(245, 190)
    configure_signing(parser, key, signing_timestamp_now())
    sequences: dict[int, list[int]] = {}
    for datagram in _swarm_telemetry(count, 0.3, signing_key=key):
        for message in parser.parse_buffer(datagram) or []:
            assert message.get_signed(), message.get_type()
            sequences.setdefault(message.get_srcSystem(), []).append(message.get_seq())
    assert parser.total_receive_errors == 0 and set(sequences) == set(range(1, count + 1))
    assert all(seqs == [k % 256 for k in range(len(seqs))] for seqs in sequences.values())


def test_setpoints_read_from_bytes_act_exactly_like_message_objects() -> None:
    """SET_ATTITUDE_TARGET through the bytes path (``Vehicle.attitude_target_frame``, what the
    swarm's unsigned links take) and through pymavlink's message (``Vehicle.handle``): the same
    setpoint and the same counters for attitudes, body rates, ignored thrust, the thrust_body
    bit (its extension not sent: zero thrust), another system or component, a zero and a NaN
    quaternion, a non-finite rate."""
    from ftf_offboard.ports import free_udp_port_block
    from ftf_offboard.sim import Swarm, SwarmOptions

    codec = new_codec(245, 190)
    cases = [  # (target system, target component, type mask, q, body rates, thrust)
        (1, 1, 7, [0.9, 0.1, -0.2, 0.37], [0.0, 0.0, 0.0], 0.55),
        (1, 0, 7, [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0], 0.25),
        (1, 1, 128, [1.0, 0.0, 0.0, 0.0], [0.3, -0.2, 0.1], 0.4),
        (1, 1, 7 | 64, [0.7, 0.7, 0.0, 0.0], [0.0, 0.0, 0.0], 0.9),
        (1, 1, 7 | 32, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.9),
        (2, 1, 7, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.5),
        (1, 9, 7, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.5),
        (1, 1, 7, [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.5),
        (1, 1, 7, [math.nan, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0], 0.5),
        (1, 1, 128, [1.0, 0.0, 0.0, 0.0], [math.inf, 0.0, 0.0], 0.5),
    ]

    def frame_of(target: int, component: int, mask: int, q: list[float], rates: list[float],
                 thrust: float) -> tuple[bytes, Any]:
        frame = bytes(codec.set_attitude_target_encode(20, target, component, mask, q, *rates, thrust).pack(codec))
        return frame, decode_valid_unsigned(frame, mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET)

    async def outcomes(from_bytes: bool) -> list[tuple[Any, ...]]:
        base = free_udp_port_block(2)
        swarm = Swarm(SwarmOptions(count=1, target_base_port=base, bind_base_port=base + 1))
        await swarm.start(run_clock=False)
        vehicle = swarm.vehicles[0]
        seen = []
        for case in cases:
            frame, message = frame_of(*case)
            if from_bytes:
                vehicle.attitude_target_frame(frame)
            else:
                vehicle.handle(vehicle.links[0], message, ("127.0.0.1", base))
            setpoint = vehicle.navigator.offboard
            seen.append((setpoint.kind, setpoint.attitude.tolist(), setpoint.body_rates_flu.tolist(),
                         setpoint.thrust, vehicle.counters.as_dict()) if setpoint is not None else
                        (None, vehicle.counters.as_dict()))
        await swarm.stop()
        return seen

    from_bytes, from_messages = asyncio.run(outcomes(True)), asyncio.run(outcomes(False))
    assert from_bytes == from_messages
    assert [seen[3] for seen in from_bytes[:5]] == [pytest.approx(t) for t in (0.55, 0.25, 0.4, 0.0, 0.0)]
    assert from_bytes[2][0] != from_bytes[0][0], "body rates, not an attitude"
    final = from_bytes[-1][-1]
    assert final["other_system"] == 2 and final["invalid"] == 3 and final["setpoints"] == 5
