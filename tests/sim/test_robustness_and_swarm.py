"""Garbage on the wire, other systems' messages, signing, and three vehicles in one process."""

from __future__ import annotations

import os
import random
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.ports import free_udp_port_block
from tests.sim.conftest import Client, fly_for, lockstep_step, running_swarm, start_offboard

pytestmark = pytest.mark.timeout(60)


def _frame(message: object, system: int = 245, component: int = 190) -> bytes:
    codec = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    return bytes(message.pack(codec))  # type: ignore[attr-defined]


def test_garbage_and_other_systems_are_counted_and_flight_continues() -> None:
    with running_swarm(lockstep=True) as (thread, port):
        client = Client(port)
        client.heartbeat()
        start_offboard(client)
        fly_for(client, 0.6, lambda: client.send_attitude(thrust=0.56))
        vehicle_port = port + 1
        rng = random.Random(3)
        arm_other = _frame(mavlink.MAVLink_command_long_message(9, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0))
        bad_crc = bytearray(_frame(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)))
        bad_crc[-1] ^= 0xFF
        unknown = bytearray(_frame(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)))
        unknown[7:10] = (50000).to_bytes(3, "little")
        garbage = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))) for _ in range(100)]
        garbage += [bytes(bad_crc)] * 10 + [arm_other[:-5]] * 10 + [bytes(unknown)] * 10 + [arm_other] * 10
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        before = thread.call(lambda: thread.swarm.counters(0))

        def send_with_garbage() -> None:
            for _ in range(4):
                if garbage:
                    sender.sendto(garbage.pop(), ("127.0.0.1", vehicle_port))
            client.send_attitude(thrust=0.56)

        flying = fly_for(client, 1.5, send_with_garbage)
        sender.close()
        after = thread.call(lambda: thread.swarm.counters(0))
        assert after["bad_crc"] - before["bad_crc"] >= 10
        assert after["unknown_message_id"] - before["unknown_message_id"] >= 1
        assert after["malformed"] > before["malformed"]
        assert after["other_system"] - before["other_system"] == 10
        heartbeat = client.heartbeat()
        assert heartbeat.base_mode & 128 and heartbeat.system_status == mavlink.MAV_STATE_ACTIVE
        assert flying.z < -0.3
        client.mav.param_request_read_send(1, 1, b"MPC_THR_HOVER", -1)
        assert client.wait("PARAM_VALUE").param_value == pytest.approx(0.5)
        client.close()


def test_signing_rejects_unsigned_frames() -> None:
    key = os.urandom(32)
    with running_swarm(signing_key=key) as (thread, port):
        plain = Client(port)
        plain.wait("HEARTBEAT", 3.0, lambda m: True)
        plain.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        with pytest.raises(AssertionError):
            plain.wait("COMMAND_ACK", 1.0)
        assert thread.call(lambda: thread.swarm.counters(0))["bad_signature"] >= 1
        plain.close()
        signed = Client(port)
        signed.mav.signing.secret_key = key
        signed.mav.signing.sign_outgoing = True
        signed.mav.signing.link_id = 1
        signed.mav.signing.timestamp = 1 << 40
        signed.heartbeat()
        assert signed.command_acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == [0]
        signed.close()


def test_three_vehicles_fly_independently() -> None:
    starts = [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 5.0, 1.0]]
    with running_swarm(count=3, lockstep=True, initial_positions_enu=starts) as (thread, port):
        clients = [Client(port + i, target_system=i + 1) for i in range(3)]
        for c in clients:
            assert c.heartbeat().get_srcSystem() == c.target_system
        for c in clients:
            c.set_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000)
        thrusts = [0.6, 0.45, 0.55]
        positions = {}
        for period in range(75):
            for c, thrust in zip(clients, thrusts):
                c.send_attitude(thrust=thrust)
            for c in clients:
                positions[c.target_system] = lockstep_step(c, lambda: None)
            if period == 10:
                for c, thrust in zip(clients, thrusts):
                    c.send_attitude(thrust=thrust)
                    assert c.command_acks(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0, count=2) == [0, 0]
                    assert c.command_acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == [0]
        heights = [-positions[i].z for i in (1, 2, 3)]
        assert heights[0] > heights[2] > 0.2 and heights[1] == pytest.approx(0.0, abs=1e-6)
        truth = thread.call(thread.swarm.true_positions_enu)
        assert truth[2][2] == pytest.approx(1.0 + heights[2], abs=0.05), "local frames start at each vehicle"
        globals_ = [c.wait("GLOBAL_POSITION_INT") for c in clients]
        assert globals_[1].lon > globals_[0].lon and globals_[2].lat > globals_[0].lat
        for c in clients:
            c.close()


def test_single_target_port_and_gcs_link_carry_every_vehicle() -> None:
    ports = free_udp_port_block(5)
    api_port, gcs_port, bind_base = ports, ports + 1, ports + 2
    options = {"count": 2, "single_target_port": True, "gcs_port": gcs_port}
    from ftf_offboard.sim import SwarmOptions
    from tests.sim.conftest import SwarmThread

    thread = SwarmThread(SwarmOptions(target_base_port=api_port, bind_base_port=bind_base, **options))
    thread.start()
    try:
        api = Client(api_port, target_system=1)
        gcs = Client(gcs_port, target_system=2)
        seen = set()
        for _ in range(2000):
            message = api.recv(0.5)
            if message is not None and message.get_type() == "HEARTBEAT":
                seen.add(message.get_srcSystem())
            if seen == {1, 2}:
                break
        assert seen == {1, 2}, "both vehicles send to the one API port"
        assert gcs.heartbeat().get_srcSystem() == 2
        assert gcs.command_acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == [0]
        api.target_system = 2
        api.wait("HEARTBEAT", 3.0, lambda m: m.base_mode & 128)  # armed over the GCS link, seen on the API link
        api.close()
        gcs.close()
    finally:
        thread.stop()


def test_vehicles_per_target_port_spreads_the_fleet_over_ports_by_system_id() -> None:
    """Three vehicles, two per port: port P carries system ids 1 and 2, port P + 1 system id 1
    (vehicle 3), and each vehicle answers on its own bound port."""
    ports = free_udp_port_block(5)
    from ftf_offboard.sim import SwarmOptions
    from tests.sim.conftest import SwarmThread

    thread = SwarmThread(SwarmOptions(count=3, target_base_port=ports, bind_base_port=ports + 2,
                                      vehicles_per_target_port=2))
    thread.start()
    clients = [Client(ports), Client(ports + 1)]
    try:
        seen: list[set[int]] = [set(), set()]
        for _ in range(2000):
            for client, systems in zip(clients, seen):
                message = client.recv(0.05)
                if message is not None and message.get_type() == "HEARTBEAT":
                    systems.add(message.get_srcSystem())
            if seen == [{1, 2}, {1}]:
                break
        assert seen == [{1, 2}, {1}]
        assert clients[1].command_acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == [0]
        clients[1].wait("HEARTBEAT", 3.0, lambda m: m.base_mode & 128)  # vehicle 3 armed over its own port
        clients[0].drain()
        assert not clients[0].heartbeat().base_mode & 128, "vehicle 1, also system id 1, stays disarmed"
    finally:
        for client in clients:
            client.close()
        thread.stop()


def _odd_message(rng: random.Random, message_class: type) -> object | None:
    """A well-formed message of ``message_class`` with extreme field values (NaN, ±inf, limits)."""
    floats = [0.0, 1.0, -1.0, 0.5, 1e30, -1e30, float("nan"), float("inf"), 176.0, 400.0, 511.0, 512.0,
              510.0, 148.0, 242.0, 32.0, 6.0, 4.0, 3.0, 21196.0, 129.0, 65536.0]
    args: list[object] = []
    for name, kind, length in zip(message_class.fieldnames, message_class.fieldtypes,  # type: ignore[attr-defined]
                                  message_class.array_lengths):  # type: ignore[attr-defined]
        if name == "target_system":
            args.append(rng.choice([1, 1, 0, 2]))
        elif name == "command":
            args.append(rng.choice([176, 400, 511, 512, 510, 520, 21, 22, 20, 31999]))
        elif kind == "char":
            args.append(rng.choice([b"MPC_THR_HOVER", b"", b"\xff\xfe", b"MAV_SYS_ID"]))
        elif length:
            args.append([rng.choice(floats) if kind.startswith("float") else rng.randrange(256) for _ in range(length)])
        elif kind.startswith(("float", "double")):
            args.append(rng.choice(floats))
        else:
            bits = int("".join(c for c in kind if c.isdigit()) or 8)
            low, high = (0, 2**bits - 1) if kind.startswith("uint") else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
            args.append(rng.choice([low, high, 0, 1, 6, 3, rng.randint(low, high)]))
    try:
        message = message_class(*args)
        frame = message.pack(mavlink.MAVLink(None, srcSystem=245, srcComponent=190))
    except Exception:  # noqa: BLE001 - values the wire cannot carry are not sent
        return None
    return mavlink.MAVLink(None).parse_buffer(frame)[0]


def test_extreme_field_values_never_raise() -> None:
    from ftf_offboard.sim import Swarm, SwarmOptions
    from ftf_offboard.sim.vehicle import _HANDLERS

    async def run() -> dict[str, int]:
        base = free_udp_port_block(2)
        swarm = Swarm(SwarmOptions(target_base_port=base, bind_base_port=base + 1))
        await swarm.start(run_clock=False)
        try:
            vehicle, rng = swarm.vehicles[0], random.Random(7)
            for n in range(4000):
                message = _odd_message(rng, mavlink.mavlink_map[rng.choice(sorted(_HANDLERS))])
                if message is not None:
                    vehicle.handle(vehicle.links[0], message, ("127.0.0.1", base))
                if n % 100 == 0:
                    swarm.advance(0.02)
            return swarm.counters(0)
        finally:
            await swarm.stop()

    import asyncio

    counters = asyncio.run(run())
    assert counters["invalid"] > 0 and counters["other_system"] > 0 and counters["commands"] > 0
