"""The supervisor's receive path from bytes (``Links`` with ``raw_receive``) against the
reference path through message objects: the same datagrams over real UDP give the same state,
the same counters, rejections and events, and the same frames in every ``.tlog``."""

from __future__ import annotations

import asyncio
import math
import re
import socket
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.config import VehicleConfig
from ftf_offboard.laws import ActuatorLimits
from ftf_offboard.mavlink.codec import FramePacker
from ftf_offboard.mavlink.connection import parse_connection_url
from ftf_offboard.mavlink.px4 import Px4Mode, px4_base_mode
from ftf_offboard.ports import free_udp_port_block
from ftf_offboard.supervisor.autopilot import Px4Autopilot
from ftf_offboard.supervisor.clock import WallClock
from ftf_offboard.supervisor.links import Links
from ftf_offboard.supervisor.logs import RunLogs
from ftf_offboard.supervisor.state import FleetState

SYSTEM_IDS = (1, 2, 3)


def _frames(rng: np.random.Generator) -> list[list[bytes]]:
    """Datagrams from three vehicles: heartbeats (after one early frame), then telemetry with
    odd samples (NaN, a jump, time backwards), several frames per datagram, trimmed payloads,
    a frame from an unknown system and a heartbeat from another component."""
    codecs = {s: mavlink.MAVLink(None, srcSystem=s, srcComponent=1) for s in (*SYSTEM_IDS, 9)}
    packers = {m: FramePacker(m) for m in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED)}

    def pack(system_id: int, message: Any) -> bytes:
        return bytes(message.pack(codecs[system_id]))

    base = px4_base_mode(Px4Mode.OFFBOARD, True)
    datagrams = [[pack(1, codecs[1].attitude_encode(5, 0.1, 0.0, 0.0, 0, 0, 0))]]
    for s in SYSTEM_IDS:
        datagrams.append([pack(s, codecs[s].heartbeat_encode(2, 12, base, Px4Mode.OFFBOARD.custom_mode, 4))])
    gcs = mavlink.MAVLink(None, srcSystem=2, srcComponent=190)
    datagrams.append([bytes(gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs))])
    # Two senders in one datagram (taken frame by frame), and a heartbeat with telemetry.
    datagrams.append([pack(1, codecs[1].attitude_encode(10, 0.2, 0.0, 0.0, 0, 0, 0)),
                      pack(2, codecs[2].attitude_encode(10, 0.3, 0.0, 0.0, 0, 0, 0))])
    datagrams.append([pack(3, codecs[3].heartbeat_encode(2, 12, base, Px4Mode.OFFBOARD.custom_mode, 4)),
                      pack(3, codecs[3].attitude_encode(10, 0.4, 0.0, 0.0, 0, 0, 0))])
    for k in range(1, 40):
        for s in SYSTEM_IDS:
            time_ms = 20 * k
            x, y, z, vx, vy, vz = (rng.normal(size=6) * 0.1).tolist()
            if s == 2 and k == 10:
                x = math.nan
            if s == 3 and k == 15:
                x = 500.0
            if s == 1 and k == 20:
                time_ms = 5
            roll, pitch, yaw = rng.normal(scale=0.1, size=3).tolist()
            frames = [
                pack(s, codecs[s].local_position_ned_encode(time_ms, x, y, z, vx, vy, vz)),
                pack(s, codecs[s].attitude_encode(time_ms, roll, pitch, yaw, 0.0, 0.0, 0.0)),
                pack(s, codecs[s].global_position_int_encode(time_ms, 473977420 + k, 85455940, 488000, 0, 0, 0, 0,
                                                             0)),
                pack(s, codecs[s].attitude_quaternion_encode(time_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                             [0.0] * 4)),
                pack(s, codecs[s].extended_sys_state_encode(0, 2 if k > 5 else 1)),
                pack(s, codecs[s].sys_status_encode(1, 1, 1, 200, 12000, -1, 100 - k if s != 2 else -1, 0, 0, 0, 0,
                                                    0, 0, 1, 1, 1)),  # PX4 fills the extensions
            ]
            if k % 3 == 0:
                frames.append(pack(s, codecs[s].statustext_encode(6, f"line {k}".encode(), 0, 0)))
            codecs[s].seq = (codecs[s].seq + 1) % 256  # a lost frame, seen by the link quality
            frames.append(packers[mavlink.MAVLINK_MSG_ID_ATTITUDE].pack((0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0, s, 1))
            datagrams.append(frames if k % 2 else frames[:1])
        datagrams.append([pack(9, codecs[9].attitude_encode(20 * k, 0.0, 0.0, 0.0, 0, 0, 0))])
    return datagrams


async def _receive(raw: bool, tmp: Path, datagrams: list[list[bytes]]) -> dict[str, Any]:
    port = free_udp_port_block(1)
    spec = parse_connection_url(f"udpin://127.0.0.1:{port}")
    vehicles = [VehicleConfig(name=f"v{s}", url=str(spec), connection=spec, system_id=s, component_id=1,
                              autopilot="px4", hover_thrust=0.5, min_thrust=0.12, max_thrust=1.0,
                              actuator_limits=ActuatorLimits(), origin_enu_m=None) for s in SYSTEM_IDS]
    state = FleetState([Px4Autopilot() for _ in vehicles], WallClock(), None, [None] * len(vehicles))
    logs = RunLogs(tmp / ("raw" if raw else "objects"), [v.name for v in vehicles])
    links = await Links.open(vehicles, state, logs.tlogs, raw_receive=raw)
    sender, spoofer = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    sender.bind(("127.0.0.1", 0))
    sent = 0
    for index, frames in enumerate(datagrams):
        (spoofer if index == 30 else sender).sendto(b"".join(frames), ("127.0.0.1", port))
        sent += 1
        if sent % 20 == 0:
            await asyncio.sleep(0.005)
    for _ in range(200):
        if links.endpoints[0].counters.datagrams_received == sent:
            break
        await asyncio.sleep(0.01)
    counters = links.counters()
    counters.pop("addresses")
    for source in counters["unrouted_sources"]:  # each run sends from its own ephemeral port
        source["first_from"] = source["first_from"].rsplit(":", 1)[0]
    result = {
        "arrays": {name: getattr(state, name).copy() for name in (
            "position_ned", "velocity_ned", "euler_ned", "rates_frd", "heartbeats", "landed_state",
            "global_position", "origin_enu", "messages", "battery_pct")},
        "times": (state.position_time_s.tolist(), state.attitude_time_s.tolist()),
        "modes": [(m.label, m.armed) if m is not None else None for m in state.modes],
        "rejected": state.rejected_counts(),
        "events": [(e.texts, [re.sub(r"127\.0\.0\.1:\d+", "ADDRESS", note) for note in e.notes])
                   for e in state.events],
        "counters": counters,
        "sequences": [s.as_dict() for s in links.sequences()],
    }
    links.close()
    logs.close()
    sender.close()
    spoofer.close()
    records = {v.name: _tlog_records(tmp / ("raw" if raw else "objects") / f"{v.name}.tlog") for v in vehicles}
    result["tlogs"] = {name: [frame for _, frame in rows] for name, rows in records.items()}
    result["stamps"] = {name: [stamp for stamp, _ in rows] for name, rows in records.items()}
    return result


def _tlog_records(path: Path) -> list[tuple[bytes, bytes]]:
    """A .tlog's records: (timestamp, frame)."""
    data = path.read_bytes()
    records, start = [], 0
    while start < len(data):
        length = data[start + 9]
        records.append((data[start : start + 8], data[start + 8 : start + 8 + 12 + length]))
        start += 8 + 12 + length
    return records


def _stamped_together(stamps: list[bytes], frames: list[bytes], datagram: list[bytes]) -> bool:
    """True when ``datagram``'s frames are in the .tlog as consecutive records with one timestamp."""
    for start in range(len(frames) - len(datagram) + 1):
        if frames[start : start + len(datagram)] == datagram:
            return len(set(stamps[start : start + len(datagram)])) == 1
    return False


def test_bytes_path_folds_telemetry_exactly_like_message_objects(tmp_path: Path) -> None:
    datagrams = _frames(np.random.default_rng(11))
    reference = asyncio.run(_receive(False, tmp_path, datagrams))
    fast = asyncio.run(_receive(True, tmp_path, datagrams))
    assert reference["arrays"]["heartbeats"].tolist() == [1, 1, 2], "the reference heard every vehicle"
    assert all(sum(r.values()) > 0 for r in reference["rejected"]), "every vehicle had a sample refused"
    for name, array in reference["arrays"].items():
        np.testing.assert_array_equal(fast["arrays"][name], array, err_msg=name)
    for key in ("times", "modes", "rejected", "events", "counters", "sequences", "tlogs"):
        assert fast[key] == reference[key], key


def test_a_datagram_of_one_heard_vehicles_telemetry_is_taken_whole(tmp_path: Path) -> None:
    """Its frames share one .tlog timestamp (they were routed and written together), while a
    datagram with a STATUSTEXT (decoded into an object) is still in the log frame by frame."""
    datagrams = _frames(np.random.default_rng(12))
    fast = asyncio.run(_receive(True, tmp_path, datagrams))
    whole = [d for d in datagrams[10:] if len(d) == 7 and d[0][5] == 1]
    assert len(whole) >= 10
    assert all(_stamped_together(fast["stamps"]["v1"], fast["tlogs"]["v1"], d) for d in whole)
