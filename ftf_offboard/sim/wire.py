"""Telemetry frames packed straight from a fleet snapshot, several per datagram, a fleet at a time.

The four high-rate streams (ATTITUDE 100 Hz, ATTITUDE_QUATERNION 50, GLOBAL_POSITION_INT 50,
LOCAL_POSITION_NED 30: 230 of PX4's ~243 onboard messages a second) skip pymavlink's message
objects: their payload values are read from the :class:`~ftf_offboard.sim.telemetry.FleetSnapshot`
in wire order and packed by a prepared :class:`~ftf_offboard.mavlink.codec.FramePacker`.
Every other message is built by :data:`~ftf_offboard.sim.telemetry.BUILDERS` and packed as
before. :func:`telemetry_frames` gives a link's due messages as frames, which the endpoint sends
several to a datagram, as PX4 does with its network buffer. :func:`fleet_telemetry_frames` does
the same for many links whose due messages are the same (in lockstep, every vehicle's): each
high-rate message is packed for all of them in one call of a
:class:`~ftf_offboard.mavlink.batch_packer.BatchFramePacker`, from the snapshot's arrays. The
frames are byte-for-byte those of packing the builders' messages with pymavlink
(``tests/sim/test_wire.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.mavlink.batch_packer import BatchFramePacker
from ftf_offboard.mavlink.codec import FramePacker
from ftf_offboard.mavlink.transport import MavlinkEndpoint
from ftf_offboard.sim.telemetry import (
    _INT16,
    _INT32,
    BUILDERS,
    FleetSnapshot,
    TelemetrySource,
    _wire_int,
    wire_int_array,
)

WireValues = Callable[[TelemetrySource, FleetSnapshot], Sequence[Any]]
WireColumns = Callable[[FleetSnapshot, np.ndarray], Sequence[Any]]

_NO_OFFSET = (0.0, 0.0, 0.0, 0.0)


def attitude_wire(vehicle: TelemetrySource, snap: FleetSnapshot) -> Sequence[Any]:
    """ATTITUDE's payload in wire order (as :func:`~ftf_offboard.sim.telemetry.attitude`)."""
    i = vehicle.index
    return (snap.time_boot_ms, *snap.euler_ned[i], *snap.rates_frd[i])


def attitude_quaternion_wire(vehicle: TelemetrySource, snap: FleetSnapshot) -> Sequence[Any]:
    """ATTITUDE_QUATERNION's payload in wire order."""
    i = vehicle.index
    return (snap.time_boot_ms, *snap.quaternion[i], *snap.rates_frd[i], *_NO_OFFSET)


def local_position_ned_wire(vehicle: TelemetrySource, snap: FleetSnapshot) -> Sequence[Any]:
    """LOCAL_POSITION_NED's payload in wire order."""
    i = vehicle.index
    return (snap.time_boot_ms, *snap.position_ned[i], *snap.velocity_ned[i])


def global_position_int_wire(vehicle: TelemetrySource, snap: FleetSnapshot) -> Sequence[Any]:
    """GLOBAL_POSITION_INT's payload in wire order."""
    i = vehicle.index
    vx, vy, vz = snap.velocity_ned[i]
    return (snap.time_boot_ms, snap.lat_e7[i], snap.lon_e7[i], _wire_int(snap.alt_m[i] * 1000.0, _INT32),
            _wire_int(snap.relative_alt_m[i] * 1000.0, _INT32), _wire_int(vx * 100.0, _INT16),
            _wire_int(vy * 100.0, _INT16), _wire_int(vz * 100.0, _INT16), snap.heading_cdeg[i])


WIRE_BUILDERS: dict[int, tuple[FramePacker, WireValues]] = {
    message_id: (FramePacker(message_id), values)
    for message_id, values in (
        (mavlink.MAVLINK_MSG_ID_ATTITUDE, attitude_wire),
        (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, attitude_quaternion_wire),
        (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, local_position_ned_wire),
        (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, global_position_int_wire),
    )
}
"""The streams packed without message objects, by id."""


def telemetry_frames(vehicle: TelemetrySource, snap: FleetSnapshot, due: Sequence[int],
                     endpoint: MavlinkEndpoint) -> list[bytes]:
    """The frames of the messages ``due`` (ids) of ``vehicle``, packed by ``endpoint`` in order
    (its sequence numbers, its signing)."""
    frames = []
    for message_id in due:
        fast = WIRE_BUILDERS.get(message_id)
        if fast is not None:
            frames.append(endpoint.pack_fast(fast[0], fast[1](vehicle, snap)))
        else:
            frames.append(endpoint.pack(BUILDERS[message_id](vehicle, snap)))
    return frames


def attitude_columns(snap: FleetSnapshot, rows: np.ndarray) -> Sequence[Any]:
    """ATTITUDE's payload columns in wire order for the vehicles ``rows`` (as :func:`attitude_wire`)."""
    euler, rates = snap.euler_ned_array[rows], snap.rates_frd_array[rows]
    return (snap.time_boot_ms, *euler.T, *rates.T)


def attitude_quaternion_columns(snap: FleetSnapshot, rows: np.ndarray) -> Sequence[Any]:
    """ATTITUDE_QUATERNION's payload columns in wire order."""
    quaternion, rates = snap.quaternion_array[rows], snap.rates_frd_array[rows]
    return (snap.time_boot_ms, *quaternion.T, *rates.T, *_NO_OFFSET)


def local_position_ned_columns(snap: FleetSnapshot, rows: np.ndarray) -> Sequence[Any]:
    """LOCAL_POSITION_NED's payload columns in wire order."""
    position, velocity = snap.position_ned_array[rows], snap.velocity_ned_array[rows]
    return (snap.time_boot_ms, *position.T, *velocity.T)


def global_position_int_columns(snap: FleetSnapshot, rows: np.ndarray) -> Sequence[Any]:
    """GLOBAL_POSITION_INT's payload columns in wire order."""
    velocity = snap.velocity_ned_array[rows]
    return (snap.time_boot_ms, snap.lat_e7_array[rows], snap.lon_e7_array[rows],
            wire_int_array(snap.alt_m_array[rows] * 1000.0, _INT32),
            wire_int_array(snap.relative_alt_m_array[rows] * 1000.0, _INT32),
            *(wire_int_array(velocity[:, axis] * 100.0, _INT16) for axis in range(3)),
            snap.heading_cdeg_array[rows])


BATCH_BUILDERS: dict[int, tuple[BatchFramePacker, WireColumns]] = {
    message_id: (BatchFramePacker(message_id), columns)
    for message_id, columns in (
        (mavlink.MAVLINK_MSG_ID_ATTITUDE, attitude_columns),
        (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, attitude_quaternion_columns),
        (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, local_position_ned_columns),
        (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, global_position_int_columns),
    )
}
"""The streams packed for many vehicles at once, by id (the same as :data:`WIRE_BUILDERS`)."""


FLEET_PACKING_MIN_LINKS = 16
"""Fewer links than this that share their due messages are packed link by link: packing one
message for a group costs ≈ 10–15 µs however small the group, against ≈ 1.2–1.5 µs a frame
link by link and ≈ 0.3–0.5 µs a frame for a large group (measured here, 2026-12-24: the two
break even near 16 links)."""


def fleet_telemetry_frames(vehicles: Sequence[TelemetrySource], endpoints: Sequence[MavlinkEndpoint],
                           snap: FleetSnapshot, due: Sequence[int]) -> list[list[bytes]]:
    """``frames[k][j]``: message ``due[k]`` of ``vehicles[j]``, packed for ``endpoints[j]`` (its
    ids, its next sequence numbers in the order of ``due``), exactly as
    :func:`telemetry_frames` would pack each link's; every endpoint's sequence advances by
    ``len(due)``. Unsigned endpoints only (a signed frame needs the link's own signing state)."""
    codecs = [endpoint.codec for endpoint in endpoints]
    count = len(codecs)
    first_sequences = np.fromiter((codec.seq for codec in codecs), np.int64, count)
    system_ids = np.fromiter((codec.srcSystem for codec in codecs), np.int64, count)
    component_ids = np.fromiter((codec.srcComponent for codec in codecs), np.int64, count)
    rows = np.fromiter((vehicle.index for vehicle in vehicles), np.intp, count)
    frames: list[list[bytes]] = []
    for position, message_id in enumerate(due):
        sequences = (first_sequences + position) % 256
        batch = BATCH_BUILDERS.get(message_id)
        if batch is not None:
            frames.append(batch[0].pack(batch[1](snap, rows), sequences, system_ids, component_ids))
            continue
        built = []
        for codec, endpoint, vehicle, sequence in zip(codecs, endpoints, vehicles, sequences.tolist()):
            codec.seq = sequence
            built.append(endpoint.pack(BUILDERS[message_id](vehicle, snap)))
        frames.append(built)
    for codec, sequence in zip(codecs, ((first_sequences + len(due)) % 256).tolist()):
        codec.seq = sequence
    return frames
