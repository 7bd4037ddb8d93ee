"""Telemetry frames packed straight from a fleet snapshot, several per datagram.

The four high-rate streams (ATTITUDE 100 Hz, ATTITUDE_QUATERNION 50, GLOBAL_POSITION_INT 50,
LOCAL_POSITION_NED 30: 230 of PX4's ~243 onboard messages a second) skip pymavlink's message
objects: their payload values are read from the :class:`~ftf_offboard.sim.telemetry.FleetSnapshot`
in wire order and packed by a prepared :class:`~ftf_offboard.mavlink.codec.FramePacker`.
Every other message is built by :data:`~ftf_offboard.sim.telemetry.BUILDERS` and packed as
before. :func:`telemetry_frames` gives a link's due messages as frames, which the endpoint sends
several to a datagram, as PX4 does with its network buffer. The frames are byte-for-byte those of
packing the builders' messages with pymavlink (``tests/sim/test_wire.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.mavlink.codec import FramePacker
from ftf_offboard.mavlink.transport import MavlinkEndpoint
from ftf_offboard.sim.telemetry import (
    _INT16,
    _INT32,
    BUILDERS,
    FleetSnapshot,
    TelemetrySource,
    _wire_int,
)

WireValues = Callable[[TelemetrySource, FleetSnapshot], Sequence[Any]]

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
