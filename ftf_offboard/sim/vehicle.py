"""One simulated vehicle's MAVLink side: what it answers, accepts and streams on its links.

Incoming messages are routed by ``target_system`` (messages for another system are dropped and
counted, so several vehicles can share one link) and parsed NaN-safe; every command gets a
COMMAND_ACK from compid 1 addressed to its sender. Setpoints are converted from NED/FRD into the
world ENU/FLU frame here, at the edge, through :mod:`ftf_offboard.frames`.

SETUP_SIGNING (MAVLink 2 signing, msg 256) is taken as PX4's spec-aligned signing control
(``mavlink_sign_control.cpp``, after v1.16) takes it: on any link, the first key unsigned (trust
on first use), later ones only signed with the current key (the link refuses anything else
unsigned, HEARTBEAT and RADIO_STATUS excepted); the key then holds on every UDP link of the
vehicle at once (PX4 keeps one key file for all its MAVLink instances), for as long as the
process runs (PX4 persists it on the SD card). An all-zero key with timestamp 0 switches signing
off, and only in a signed message.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.frames import GeodeticOrigin, euler_enu_from_unit_quaternion_ned, frd_to_flu, geodetic_from_enu, ned_to_enu, wrap_angle
from ftf_offboard.mavlink.codec import padded_payload
from ftf_offboard.mavlink.px4 import Px4Mode
from ftf_offboard.mavlink.transport import Address, MavlinkEndpoint
from ftf_offboard.sim.commander import (
    ACCEPTED,
    DENIED,
    FORCE_DISARM_MAGIC,
    MANUAL_MODES,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
)
from ftf_offboard.sim.ardupilot import data_stream_messages
from ftf_offboard.sim.fleet import Fleet
from ftf_offboard.sim.firmware import KIND_ATTITUDE, KIND_POSITION, KIND_RATES
from ftf_offboard.sim.navigator import OffboardSetpoint
from ftf_offboard.sim.personality import AUTOPILOT_ARDUPILOT
from ftf_offboard.sim.streams import LinkSchedule, StreamSchedule
from ftf_offboard.sim.telemetry import BUILDERS, FleetSnapshot
from ftf_offboard.sim.wire import FLEET_PACKING_MIN_LINKS, fleet_telemetry_frames, telemetry_frames

COMPONENT_ID = 1
"""The autopilot's component id (MAV_COMP_ID_AUTOPILOT1)."""
UNSIGNED_ALLOWED_IDS = (mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS)
"""What a signing vehicle still accepts unsigned (PX4's ``unsigned_messages``: link discovery
and radios, which cannot sign)."""
SIGNING_KEY_BYTES = 32
STATUSTEXT_CHUNK_CHARS = 50

_ATT_IGNORE_ROLL_RATE = 1
_ATT_IGNORE_PITCH_RATE = 2
_ATT_THRUST_BODY_SET = 32
_ATT_IGNORE_THROTTLE = 64
_ATT_IGNORE_ATTITUDE = 128
_SET_ATTITUDE_TARGET = struct.Struct("<I4f3ffBBB")
"""SET_ATTITUDE_TARGET's payload in wire order: time, q[4], body rates, thrust, target system and
component, type mask (pymavlink's layout here, which predates the thrust_body extension: a frame
carrying it is longer than the dialect allows and is refused before it reaches the vehicle)."""
_POS_IGNORE_POSITION = (1, 2, 4)
_POS_IGNORE_VELOCITY = (8, 16, 32)
_POS_IGNORE_ACCELERATION = (64, 128, 256)
_POS_FORCE_SET = 512
_POS_IGNORE_YAW = 1024
_MAX_MESSAGE_ID = 0xFFFF
"""MESSAGE_INTERVAL carries a 16-bit message id (no larger id is defined in the dialect)."""
_FTP_HEADER_BYTES = 12
_FTP_OPCODE_OPEN_FILE_RO = 4
_FTP_OPCODE_NAK = 129
_FTP_ERROR_UNKNOWN_COMMAND = 7
_FTP_ERROR_FILE_NOT_FOUND = 10
"""MAVLink FTP: no file system here; every request is refused at once with a NAK, so clients
(MAVProxy's parameter download, QGroundControl's metadata) fall back without waiting."""


@dataclass
class VehicleCounters:
    """Messages a vehicle dropped instead of acting on (transport-level garbage is counted by
    each link's :class:`~ftf_offboard.mavlink.transport.LinkCounters`)."""

    other_system: int = 0
    not_handled: int = 0
    invalid: int = 0
    commands: int = 0
    setpoints: int = 0
    heartbeats: int = 0
    """HEARTBEATs of other systems (a ground station's, a supervisor's)."""
    signing_setups: int = 0
    """SETUP_SIGNING messages that set or cleared the key."""

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass
class Link:
    """One MAVLink link of a vehicle: its socket and its telemetry schedule."""

    endpoint: MavlinkEndpoint
    schedule: StreamSchedule | LinkSchedule
    pack_datagrams: bool = False
    """Send a batch of due telemetry as one datagram (several frames), as PX4 does."""

    def send(self, frames: Sequence[bytes]) -> None:
        """Send a batch of packed frames: one datagram with ``pack_datagrams``, else one each."""
        if self.pack_datagrams:
            self.endpoint.send_frames(frames)
        else:
            for frame in frames:
                self.endpoint.send_frame(frame)


def _finite_int(value: float) -> int | None:
    """``round(value)`` for a finite float, None for NaN/inf (MAVSDK sends NaN for unused params)."""
    return round(value) if math.isfinite(value) else None


class Vehicle:
    """The MAVLink face of vehicle ``index`` of a :class:`~ftf_offboard.sim.fleet.Fleet`."""

    def __init__(
        self,
        index: int,
        fleet: Fleet,
        home: GeodeticOrigin,
        snapshot: Callable[[], FleetSnapshot],
        on_setpoint: Callable[[int], None],
    ) -> None:
        self.index = index
        self.fleet = fleet
        self.params = fleet.wire_params[index]
        self.system_id = int(fleet.params[index]["MAV_SYS_ID"])
        self.commander = fleet.commanders[index]
        self.navigator = fleet.navigators[index]
        self.counters = VehicleCounters()
        self.links: list[Link] = []
        self._snapshot = snapshot
        self._on_setpoint = on_setpoint
        self._rates_only = False
        self._statustext_id = 0
        lat, lon, alt = geodetic_from_enu(fleet.origins_enu[index], home)
        self.home_geodetic = (round(float(lat) * 1e7), round(float(lon) * 1e7), round(float(alt) * 1000.0))

    # -- state the telemetry reads -------------------------------------------------------------

    def offboard_signal(self) -> bool:
        """The offboard setpoint stream is fresh (within COM_OF_LOSS_T of simulated time)."""
        return self.fleet.is_streaming(self.index)

    def offboard_attitude_fresh(self) -> bool:
        """Fresh attitude or position setpoints (HEARTBEAT base_mode 17 rather than 1 in OFFBOARD)."""
        return self.offboard_signal() and not self._rates_only

    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE.landed_state."""
        if self.fleet.landed[self.index]:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        mode = self.commander.mode
        if mode is Px4Mode.AUTO_TAKEOFF:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if mode is Px4Mode.AUTO_LAND or (self.commander.armed and mode in MANUAL_MODES):
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def applied_thrust(self) -> float:
        """The normalized thrust the motors produce, 0..1."""
        return min(max(float(self.fleet.thrust_command[self.index]), 0.0), 1.0)

    # -- sending ---------------------------------------------------------------------------------

    def next_due_us(self) -> int | None:
        """When this vehicle's next periodic message falls due (simulated µs)."""
        dues = [d for d in (link.schedule.next_due_us() for link in self.links) if d is not None]
        return min(dues) if dues else None

    def send_due(self, now_us: int) -> None:
        """Send the STATUSTEXT lines queued and every periodic message due by ``now_us``."""
        for link, due in self.pop_due(now_us):
            link.send(telemetry_frames(self, self._snapshot(), due, link.endpoint))

    def pop_due(self, now_us: int) -> list[tuple[Link, tuple[int, ...]]]:
        """Send the STATUSTEXT lines queued; the links with periodic messages due by ``now_us``,
        each with those messages (ids, in sending order), which the caller must send."""
        if self.commander.messages:
            self._flush_statustext()
        batches = []
        for link in self.links:
            due = link.schedule.pop_due(now_us)
            if due:
                batches.append((link, due))
        return batches

    def _flush_statustext(self) -> None:
        lines, self.commander.messages = self.commander.messages, []
        for severity, text in lines:
            chunks = [text[k : k + STATUSTEXT_CHUNK_CHARS] for k in range(0, len(text), STATUSTEXT_CHUNK_CHARS)]
            if len(chunks) > 1 and len(chunks[-1]) == STATUSTEXT_CHUNK_CHARS:
                chunks.append("")  # the last chunk is the one with a NUL in it (MAVLink's STATUSTEXT)
            text_id = 0
            if len(chunks) > 1:
                self._statustext_id = self._statustext_id % 65535 + 1
                text_id = self._statustext_id
            for seq, chunk in enumerate(chunks):
                message = mavlink.MAVLink_statustext_message(severity, chunk.encode(), text_id, seq)
                for link in self.links:
                    link.endpoint.send(message)

    # -- receiving -------------------------------------------------------------------------------

    def handle(self, link: Link, message: Any, addr: Address) -> None:
        """Act on one valid message received on ``link`` from ``addr``."""
        handler = _HANDLERS.get(message.get_msgId())
        if handler is None:
            self.counters.not_handled += 1
            return
        target = getattr(message, "target_system", None)
        if target is not None and target != self.system_id and not (target == 0 and handler.broadcast_ok):
            self.counters.other_system += 1
            return
        handler.function(self, link, message, addr)
        if self.commander.messages:
            self._flush_statustext()

    def _ack(self, link: Link, addr: Address, message: Any, command: int, result: int) -> None:
        link.endpoint.send(
            mavlink.MAVLink_command_ack_message(command, result, 0, 0, message.get_srcSystem(), message.get_srcComponent()),
            addr,
        )

    def _command_long(self, link: Link, message: Any, addr: Address) -> None:
        params = [message.param1, message.param2, message.param3, message.param4, message.param5,
                  message.param6, message.param7]
        self._command(link, message, addr, message.command, params)

    def _command_int(self, link: Link, message: Any, addr: Address) -> None:
        params = [message.param1, message.param2, message.param3, message.param4, float(message.x),
                  float(message.y), message.z]
        self._command(link, message, addr, message.command, params)

    def _command(self, link: Link, message: Any, addr: Address, command: int, p: list[float]) -> None:
        self.counters.commands += 1
        if message.target_component not in (0, COMPONENT_ID):
            self.counters.other_system += 1
            return
        fleet, commander, now_s = self.fleet, self.commander, self.fleet.clock.now_s
        landed = bool(fleet.landed[self.index])
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            arm = _finite_int(p[0])
            if arm == 1:
                result = commander.arm(now_s, self.offboard_signal(), landed)
            elif arm == 0:
                result = commander.disarm(landed, forced=_finite_int(p[1]) == FORCE_DISARM_MAGIC)
            else:
                result = UNSUPPORTED
        elif command == mavlink.MAV_CMD_DO_SET_MODE:
            base_mode = _finite_int(p[0])
            if base_mode is None or not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = DENIED
            else:
                if commander.DOUBLE_MODE_ACK:
                    self._ack(link, addr, message, command, ACCEPTED)
                mode = commander.mode_from_do_set_mode(_finite_int(p[1]) or 0, _finite_int(p[2]) or 0)
                result = TEMPORARILY_REJECTED if mode is None else commander.select_mode(mode, self.offboard_signal())
        elif command == mavlink.MAV_CMD_NAV_TAKEOFF:
            result = commander.command_mode(Px4Mode.AUTO_TAKEOFF)
        elif command == mavlink.MAV_CMD_NAV_LAND:
            result = commander.command_mode(Px4Mode.AUTO_LAND)
        elif command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = commander.command_mode(Px4Mode.AUTO_RTL)
        elif command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval = _finite_int(p[0]), _finite_int(p[1])
            ok = msg_id is not None and interval is not None and link.schedule.set_interval(
                msg_id, interval, fleet.clock.now_us
            )
            result = ACCEPTED if ok else UNSUPPORTED
        elif command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = _finite_int(p[0])
            if msg_id is not None and not 0 <= msg_id <= _MAX_MESSAGE_ID:
                msg_id = None
            result = ACCEPTED if msg_id is not None else DENIED
            self._ack(link, addr, message, command, result)
            if msg_id is not None:
                link.endpoint.send(mavlink.MAVLink_message_interval_message(msg_id, link.schedule.interval_us(msg_id)), addr)
            return
        elif command in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = (
                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
                if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
                else _finite_int(p[0])
            )
            builder = BUILDERS.get(msg_id) if msg_id is not None else None
            if builder is None:
                known = msg_id is not None and msg_id in mavlink.mavlink_map
                self._ack(link, addr, message, command, UNSUPPORTED if known else DENIED)
                return
            self._ack(link, addr, message, command, ACCEPTED)
            link.endpoint.send(builder(self, self._snapshot()), addr)
            return
        else:
            result = UNSUPPORTED
        self._ack(link, addr, message, command, result)

    def _heartbeat(self, link: Link, message: Any, addr: Address) -> None:
        self.counters.heartbeats += 1
        self.commander.heard(message.get_srcSystem(), self.fleet.clock.now_s)

    def _set_mode(self, link: Link, message: Any, addr: Address) -> None:
        if not message.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.counters.invalid += 1
            return
        mode = self.commander.mode_from_custom_mode(message.custom_mode)
        if mode is None:
            self.counters.invalid += 1
            return
        self.commander.select_mode(mode, self.offboard_signal())

    def _set_attitude_target(self, link: Link, message: Any, addr: Address) -> None:
        self._attitude_target(message.target_component, message.type_mask, *(float(value) for value in message.q),
                              float(message.body_roll_rate), float(message.body_pitch_rate),
                              float(message.body_yaw_rate), float(message.thrust))

    def attitude_target_frame(self, frame: bytes) -> None:
        """:meth:`handle` of a checked unsigned SET_ATTITUDE_TARGET frame, read from its bytes
        (the lockstep's hot path: no message object); the same checks, the same setpoint."""
        (_, w, x, y, z, roll_rate, pitch_rate, yaw_rate, thrust, target_system, target_component,
         mask) = _SET_ATTITUDE_TARGET.unpack_from(padded_payload(frame, _SET_ATTITUDE_TARGET.size))
        if target_system != self.system_id:
            self.counters.other_system += 1
            return
        self._attitude_target(target_component, mask, w, x, y, z, roll_rate, pitch_rate, yaw_rate, thrust)
        if self.commander.messages:
            self._flush_statustext()

    def _attitude_target(self, target_component: int, mask: int, w: float, x: float, y: float, z: float,
                         roll_rate: float, pitch_rate: float, yaw_rate: float, thrust_field: float) -> None:
        """SET_ATTITUDE_TARGET's fields (quaternion FRD → NED, body rates FRD, thrust) into an
        offboard setpoint, or counted as invalid. THRUST_BODY_SET gives zero thrust: the
        thrust_body extension never reaches the vehicle (see :data:`_SET_ATTITUDE_TARGET`), and an
        extension not sent is zero."""
        if target_component not in (0, COMPONENT_ID):
            self.counters.other_system += 1
            return
        use_attitude = not mask & _ATT_IGNORE_ATTITUDE
        use_rates = not mask & _ATT_IGNORE_ROLL_RATE and not mask & _ATT_IGNORE_PITCH_RATE
        if mask & (_ATT_THRUST_BODY_SET | _ATT_IGNORE_THROTTLE):
            thrust = 0.0
        else:
            thrust = thrust_field
        rates = (roll_rate, pitch_rate, yaw_rate)
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        valid = (
            (use_attitude or use_rates)
            and math.isfinite(thrust)
            and (not use_attitude or (math.isfinite(norm) and norm > 1e-3))
            and (use_attitude or all(math.isfinite(rate) for rate in rates))
        )
        if not valid:
            self.counters.invalid += 1
            return
        if use_attitude:
            euler = np.array(euler_enu_from_unit_quaternion_ned(w, x, y, z))
            setpoint = OffboardSetpoint(KIND_ATTITUDE, euler, np.zeros(3), thrust)
        else:
            setpoint = OffboardSetpoint(KIND_RATES, np.zeros(3), frd_to_flu(rates), thrust)
        self._rates_only = not use_attitude
        self._accept_setpoint(setpoint)

    def _set_position_target(self, link: Link, message: Any, addr: Address) -> None:
        mask = message.type_mask
        if (
            message.target_component not in (0, COMPONENT_ID)
            or message.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED
            or mask & _POS_FORCE_SET
        ):
            self.counters.invalid += 1
            return

        def used(values: tuple[float, float, float], bits: tuple[int, int, int]) -> list[float]:
            return [math.nan if mask & bit else float(v) for v, bit in zip(values, bits)]

        position = used((message.x, message.y, message.z), _POS_IGNORE_POSITION)
        velocity = used((message.vx, message.vy, message.vz), _POS_IGNORE_VELOCITY)
        acceleration = used((message.afx, message.afy, message.afz), _POS_IGNORE_ACCELERATION)
        used_values = [
            float(v) for v, bit in zip(
                (message.x, message.y, message.z, message.vx, message.vy, message.vz, message.afx, message.afy,
                 message.afz), _POS_IGNORE_POSITION + _POS_IGNORE_VELOCITY + _POS_IGNORE_ACCELERATION,
            ) if not mask & bit
        ]
        yaw_used = not mask & _POS_IGNORE_YAW
        if not used_values or not all(math.isfinite(v) for v in used_values) or (
            yaw_used and not math.isfinite(message.yaw)
        ):
            self.counters.invalid += 1
            return
        origin = self.fleet.origins_enu[self.index]
        setpoint = OffboardSetpoint(
            KIND_POSITION, np.zeros(3), np.zeros(3), 0.0,
            position=tuple(ned_to_enu(position) + origin),
            velocity=tuple(ned_to_enu(velocity)),
            acceleration=tuple(ned_to_enu(acceleration)),
            yaw=float(wrap_angle(0.5 * math.pi - message.yaw)) if yaw_used else math.nan,
        )
        self._rates_only = False
        self._accept_setpoint(setpoint)

    def _accept_setpoint(self, setpoint: OffboardSetpoint) -> None:
        self.counters.setpoints += 1
        self.navigator.offboard = setpoint
        self.navigator.offboard_dirty = True
        self.fleet.record_setpoint(self.index)
        self._on_setpoint(self.index)

    def _param_value(self, link: Link, index: int, addr: Address | None) -> None:
        spec = self.params.spec_at(index)
        if spec is None:
            return
        link.endpoint.send(
            mavlink.MAVLink_param_value_message(
                spec.name.encode(), self.params.wire_value(spec), spec.param_type, len(self.params), index
            ),
            addr,
        )

    def _param_request_list(self, link: Link, message: Any, addr: Address) -> None:
        for index in range(len(self.params)):
            self._param_value(link, index, addr)

    def _param_request_read(self, link: Link, message: Any, addr: Address) -> None:
        index = message.param_index
        if index < 0:
            found = self.params.index_of(str(message.param_id))
            if found is None:
                return
            index = found
        self._param_value(link, index, addr)

    def _param_set(self, link: Link, message: Any, addr: Address) -> None:
        revision = self.params.revision
        spec = self.params.set_from_wire(str(message.param_id), message.param_value, message.param_type)
        if spec is None:
            self.counters.invalid += 1
            return
        if self.params.revision != revision:
            self.fleet.refresh_params(self.index)
        index = self.params.index_of(spec.name)
        if index is not None:
            self._param_value(link, index, None)

    def _request_data_stream(self, link: Link, message: Any, addr: Address) -> None:
        if self.fleet.autopilot != AUTOPILOT_ARDUPILOT:
            self.counters.not_handled += 1
            return
        interval = -1 if not message.start_stop or message.req_message_rate <= 0 else round(
            1_000_000 / message.req_message_rate)
        for msg_id in data_stream_messages(message.req_stream_id):
            link.schedule.set_interval(msg_id, interval, self.fleet.clock.now_us)

    def _timesync(self, link: Link, message: Any, addr: Address) -> None:
        if message.tc1 != 0:
            return
        link.endpoint.send(mavlink.MAVLink_timesync_message(self.fleet.clock.now_us * 1000, message.ts1), addr)

    def _ping(self, link: Link, message: Any, addr: Address) -> None:
        if message.target_system != 0:
            return
        link.endpoint.send(
            mavlink.MAVLink_ping_message(message.time_usec, message.seq, message.get_srcSystem(),
                                         message.get_srcComponent()),
            addr,
        )

    def _file_transfer(self, link: Link, message: Any, addr: Address) -> None:
        request = bytes(message.payload)
        if len(request) < _FTP_HEADER_BYTES:
            self.counters.invalid += 1
            return
        sequence = int.from_bytes(request[0:2], "little")
        reply = bytearray(251)
        reply[0:2] = ((sequence + 1) % 65536).to_bytes(2, "little")
        reply[2] = request[2]
        reply[3] = _FTP_OPCODE_NAK
        reply[4] = 1
        reply[5] = request[3]
        reply[_FTP_HEADER_BYTES] = _FTP_ERROR_FILE_NOT_FOUND if request[3] == _FTP_OPCODE_OPEN_FILE_RO else (
            _FTP_ERROR_UNKNOWN_COMMAND)
        link.endpoint.send(
            mavlink.MAVLink_file_transfer_protocol_message(
                0, message.get_srcSystem(), message.get_srcComponent(), list(reply)
            ),
            addr,
        )

    def _setup_signing(self, link: Link, message: Any, addr: Address) -> None:
        if message.target_component not in (0, COMPONENT_ID) or any(
                not isinstance(each.endpoint, MavlinkEndpoint) for each in self.links):
            self.counters.invalid += 1  # not for the autopilot, or a TCP link that cannot sign
            return
        key = bytes(message.secret_key)
        if len(key) != SIGNING_KEY_BYTES:
            self.counters.invalid += 1
            return
        # A signing link has already refused an unsigned SETUP_SIGNING (it is not among
        # UNSIGNED_ALLOWED_IDS): re-keying or switching off takes the current key.
        blank = message.initial_timestamp == 0 and not any(key)
        for each in self.links:
            each.endpoint.set_signing(None if blank else key, message.initial_timestamp, UNSIGNED_ALLOWED_IDS)
        self.counters.signing_setups += 1

    def _mission_request_list(self, link: Link, message: Any, addr: Address) -> None:
        link.endpoint.send(
            mavlink.MAVLink_mission_count_message(
                message.get_srcSystem(), message.get_srcComponent(), 0, message.mission_type
            ),
            addr,
        )


@dataclass(frozen=True)
class _Handler:
    function: Callable[[Vehicle, Link, Any, Address], None]
    broadcast_ok: bool = False
    """Also act when target_system is 0 (PING requests are broadcast)."""


_HANDLERS: dict[int, _Handler] = {
    mavlink.MAVLINK_MSG_ID_COMMAND_LONG: _Handler(Vehicle._command_long),
    mavlink.MAVLINK_MSG_ID_COMMAND_INT: _Handler(Vehicle._command_int),
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: _Handler(Vehicle._heartbeat),
    mavlink.MAVLINK_MSG_ID_SET_MODE: _Handler(Vehicle._set_mode),
    mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: _Handler(Vehicle._set_attitude_target),
    mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: _Handler(Vehicle._set_position_target),
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _Handler(Vehicle._param_request_list),
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _Handler(Vehicle._param_request_read),
    mavlink.MAVLINK_MSG_ID_PARAM_SET: _Handler(Vehicle._param_set),
    mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: _Handler(Vehicle._request_data_stream),
    mavlink.MAVLINK_MSG_ID_TIMESYNC: _Handler(Vehicle._timesync),
    mavlink.MAVLINK_MSG_ID_PING: _Handler(Vehicle._ping, broadcast_ok=True),
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: _Handler(Vehicle._mission_request_list),
    mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: _Handler(Vehicle._file_transfer),
    mavlink.MAVLINK_MSG_ID_SETUP_SIGNING: _Handler(Vehicle._setup_signing),
}
"""Messages the vehicle acts on; everything else is counted as not handled."""


def send_fleet_due(vehicles: Sequence[Vehicle], now_us: int, snapshot: Callable[[], FleetSnapshot]) -> None:
    """:meth:`Vehicle.send_due` for every vehicle, the links that share the same due messages
    packed together (:func:`~ftf_offboard.sim.wire.fleet_telemetry_frames`) when there are at
    least :data:`~ftf_offboard.sim.wire.FLEET_PACKING_MIN_LINKS` of them; signed links, and
    smaller groups, are packed one by one. Each link's frames, their order and their sequence numbers are those of
    sending vehicle by vehicle."""
    if len(vehicles) < FLEET_PACKING_MIN_LINKS:
        for vehicle in vehicles:
            vehicle.send_due(now_us)
        return
    groups: dict[tuple[int, ...], tuple[list[Vehicle], list[Link]]] = {}
    for vehicle in vehicles:
        for link, due in vehicle.pop_due(now_us):
            if link.endpoint.signing:
                link.send(telemetry_frames(vehicle, snapshot(), due, link.endpoint))
                continue
            members, links = groups.setdefault(tuple(due), ([], []))
            members.append(vehicle)
            links.append(link)
    for due, (members, links) in groups.items():
        if len(links) < FLEET_PACKING_MIN_LINKS:
            for vehicle, link in zip(members, links):
                link.send(telemetry_frames(vehicle, snapshot(), due, link.endpoint))
            continue
        frames = fleet_telemetry_frames(members, [link.endpoint for link in links], snapshot(), due)
        for j, link in enumerate(links):
            link.send([column[j] for column in frames])
