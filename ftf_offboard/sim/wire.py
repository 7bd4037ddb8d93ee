"""Telemetry frames packed straight from a fleet snapshot, several per datagram, a fleet at a time.

The four high-rate streams (ATTITUDE 100 Hz, ATTITUDE_QUATERNION 50, GLOBAL_POSITION_INT 50,
LOCAL_POSITION_NED 30: 230 of PX4's ~243 onboard messages a second) skip pymavlink's message
objects: their payload values are read from the :class:`~ftf_offboard.sim.telemetry.FleetSnapshot`
in wire order and packed by a prepared :class:`~ftf_offboard.mavlink.codec.FramePacker`.
Every other message is built by :data:`~ftf_offboard.sim.telemetry.BUILDERS` and packed as
before. :func:`telemetry_frames` gives a link's due messages as frames, which the endpoint sends
several to a datagram, as PX4 does with its network buffer. :func:`fleet_telemetry_frames` does
the same for many links whose due messages are the same (in lockstep, every vehicle's): each
high-rate message, and each 10 Hz one that reads only the snapshot (:data:`BATCH_BUILDERS`), is
packed for all of them in one call of a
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
from ftf_offboard.sim.firmware import KIND_POSITION, KIND_RATES
from ftf_offboard.sim.telemetry import (
    _ATTITUDE_TARGET_ATTITUDE_IGNORED,
    _ATTITUDE_TARGET_RATES_IGNORED,
    _INT16,
    _INT32,
    _POSITION_TARGET_ALL_IGNORED,
    _UINT16,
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


def _in_wire_order(message_class: Any, values: dict[str, Any]) -> list[Any]:
    """``message_class``'s payload columns in wire order from ``values`` by field name (the
    order of its constructor, as the builders of :mod:`~ftf_offboard.sim.telemetry` give them);
    an array field's value is its columns, one per element."""
    columns: list[Any] = []
    for name, length in zip(message_class.ordered_fieldnames, message_class.array_lengths):
        columns.extend(values[name] if length else (values[name],))
    return columns


def gps_raw_int_columns(snap: FleetSnapshot, rows: np.ndarray) -> Sequence[Any]:
    """GPS_RAW_INT's payload columns (as :func:`~ftf_offboard.sim.telemetry.gps_raw_int`)."""
    velocity = snap.velocity_ned_array[rows]
    north, east = velocity[:, 0], velocity[:, 1]
    alt_mm = wire_int_array(snap.alt_m_array[rows] * 1000.0, _INT32)
    return _in_wire_order(mavlink.MAVLink_gps_raw_int_message, {
        "time_usec": snap.time_usec, "fix_type": mavlink.GPS_FIX_TYPE_3D_FIX,
        "lat": snap.lat_e7_array[rows], "lon": snap.lon_e7_array[rows], "alt": alt_mm, "eph": 80, "epv": 120,
        "vel": wire_int_array(np.hypot(north, east) * 100.0, _UINT16),
        "cog": wire_int_array(np.degrees(np.arctan2(east, north)) % 360.0 * 100.0, _UINT16) % 36000,
        "satellites_visible": 10, "alt_ellipsoid": alt_mm, "h_acc": 500, "v_acc": 800, "vel_acc": 100,
        "hdg_acc": 0, "yaw": 0})


def altitude_columns(snap: FleetSnapshot, rows: np.ndarray) -> Sequence[Any]:
    """ALTITUDE's payload columns (as :func:`~ftf_offboard.sim.telemetry.altitude`)."""
    amsl = snap.alt_m_array[rows]
    local_up = -snap.position_ned_array[rows, 2]
    return _in_wire_order(mavlink.MAVLink_altitude_message, {
        "time_usec": snap.time_usec, "altitude_monotonic": amsl, "altitude_amsl": amsl, "altitude_local": local_up,
        "altitude_relative": snap.relative_alt_m_array[rows], "altitude_terrain": np.nan,
        "bottom_clearance": local_up})


def attitude_target_columns(snap: FleetSnapshot, rows: np.ndarray) -> Sequence[Any]:
    """ATTITUDE_TARGET's payload columns (as :func:`~ftf_offboard.sim.telemetry.attitude_target`)."""
    masks = np.where(snap.target_kind_array[rows] == KIND_RATES, _ATTITUDE_TARGET_ATTITUDE_IGNORED,
                     _ATTITUDE_TARGET_RATES_IGNORED)
    return _in_wire_order(mavlink.MAVLink_attitude_target_message, {
        "time_boot_ms": snap.time_boot_ms, "type_mask": masks, "q": snap.target_quaternion_array[rows].T,
        "body_roll_rate": 0.0, "body_pitch_rate": 0.0, "body_yaw_rate": 0.0,
        "thrust": snap.target_thrust_array[rows]})


def position_target_local_ned_columns(snap: FleetSnapshot, rows: np.ndarray) -> Sequence[Any]:
    """POSITION_TARGET_LOCAL_NED's payload columns (as
    :func:`~ftf_offboard.sim.telemetry.position_target_local_ned`)."""
    flying_to = snap.target_kind_array[rows] == KIND_POSITION
    target = np.where(flying_to[:, None], snap.target_position_ned_array[rows], np.nan)
    return _in_wire_order(mavlink.MAVLink_position_target_local_ned_message, {
        "time_boot_ms": snap.time_boot_ms, "coordinate_frame": mavlink.MAV_FRAME_LOCAL_NED,
        "type_mask": np.where(flying_to, 0x0DF8, _POSITION_TARGET_ALL_IGNORED),
        "x": target[:, 0], "y": target[:, 1], "z": target[:, 2],
        **dict.fromkeys(("vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate"), np.nan)})


BATCH_BUILDERS: dict[int, tuple[BatchFramePacker, WireColumns]] = {
    message_id: (BatchFramePacker(message_id), columns)
    for message_id, columns in (
        (mavlink.MAVLINK_MSG_ID_ATTITUDE, attitude_columns),
        (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, attitude_quaternion_columns),
        (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, local_position_ned_columns),
        (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, global_position_int_columns),
        (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, gps_raw_int_columns),
        (mavlink.MAVLINK_MSG_ID_ALTITUDE, altitude_columns),
        (mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, attitude_target_columns),
        (mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, position_target_local_ned_columns),
    )
}
"""The streams packed for many vehicles at once, by id: the four of :data:`WIRE_BUILDERS` and
the four 10 Hz streams that read only the snapshot (GPS_RAW_INT, ALTITUDE, ATTITUDE_TARGET,
POSITION_TARGET_LOCAL_NED). Until 2026-12-25 those four were built as pymavlink messages
vehicle by vehicle, and cost the 100-vehicle grid's simulator as much as the 230 high-rate
messages a second packed together (py-spy: 44 % of its packing each)."""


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
