"""The supervisor's MAVLink links: one endpoint per connection, vehicles told apart by system id.

A connection is a UDP socket (``udpin``/``udpout``), a TCP client connection (``tcp``, connected
again whenever it drops: :mod:`ftf_offboard.mavlink.tcp`) or a serial device (``serial``, read in a
thread: :mod:`ftf_offboard.supervisor.serial_link`). Several vehicles may share one connection (PX4 puts every instance beyond 10 on port 14549):
all of them arrive on one socket and are demultiplexed by the frame's source system id. One
socket per *connection*, not per vehicle, is also what scales: DESIGN.md measured one socket
per vehicle starving a 100 Hz tick beyond ~100 vehicles, and one shared socket not.

Every frame to or from a vehicle is appended to that vehicle's ``.tlog``. Frames from system
ids no vehicle has are counted (``unrouted``, and per connection and system id where they came
from: ``unrouted_sources``) and dropped.

A vehicle's address is fixed once: a serial device's or a TCP connection's own, or for UDP the source of its first
HEARTBEAT from its autopilot component (a ``udpout`` remote is where we send from the start).
Frames carrying its system id from any other address are dropped and counted (``spoofed``, per
vehicle), the first one noted as an event: anyone on the network can forge a system id, but not
receive at the vehicle's own address and port. Until a vehicle's first plausible autopilot
HEARTBEAT — from its configured component, with an autopilot (not MAV_AUTOPILOT_INVALID) and not
of MAV_TYPE_GCS, which is what a ground station or a companion sends — every other frame with its
system id is dropped and counted (``before_heartbeat``), on every kind of connection, so nothing
(forged or not) is cached, and no UDP address learned, before the vehicle is known. With MAVLink
2 signing (a key in the config) the endpoint also refuses every frame without a valid signature.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20.common import MAVLINK_MSG_ID_SET_ATTITUDE_TARGET as MSG_SET_ATTITUDE_TARGET

from ftf_offboard.config import VehicleConfig
from ftf_offboard.errors import UsageError
from ftf_offboard.mavlink.codec import FramePacker, padded_payload
from ftf_offboard.mavlink.connection import ConnectionSpec
from ftf_offboard.mavlink.tcp import TcpEndpoint
from ftf_offboard.mavlink.transport import Address, MavlinkEndpoint
from ftf_offboard.supervisor.autopilot import MAV_CMD_SET_MESSAGE_INTERVAL, CommandLong
from ftf_offboard.supervisor.link_quality import VehicleSequences
from ftf_offboard.supervisor.logs import TlogWriter, tlog_stamp
from ftf_offboard.supervisor.serial_link import SerialEndpoint
from ftf_offboard.supervisor.state import RAW_MESSAGE_IDS, FleetState

SUPERVISOR_SYSTEM_ID = 245
"""Our MAVLink system id: MAVSDK's ground-station default, never a vehicle's."""
SUPERVISOR_COMPONENT_ID = 191
"""MAV_COMP_ID_ONBOARD_COMPUTER: an offboard computer commanding the autopilot."""

_SECONDS_TO_MS = 1000.0
_ATTITUDE_TARGET_PACKER = FramePacker(MSG_SET_ATTITUDE_TARGET)
_MSG_HEARTBEAT = 0
_MAV_TYPE_GCS = 6
_MAV_TYPE_ONBOARD_CONTROLLER = 18
_MAV_AUTOPILOT_INVALID = 8
_MAV_STATE_ACTIVE = 4
_HEARTBEAT_TYPE_OFFSET = 4
"""HEARTBEAT's payload: custom_mode (uint32), then type and autopilot (uint8 each)."""


Endpoint = MavlinkEndpoint | SerialEndpoint | TcpEndpoint

_MAVLINK2_MARKER = 0xFD
_MAVLINK_IFLAG_SIGNED = 0x01


def _carries_signature(message: Any) -> bool:
    """True when the frame is MAVLink 2 with the signed flag (pymavlink only marks a message
    signed when it checked the signature, which it does not without a key)."""
    frame = message.get_msgbuf()
    return len(frame) > 2 and frame[0] == _MAVLINK2_MARKER and bool(frame[2] & _MAVLINK_IFLAG_SIGNED)


@dataclass
class _Route:
    """Where one vehicle is: its endpoint, ids and (once heard) its address."""

    endpoint: Endpoint
    system_id: int
    component_id: int
    address: Address | None
    """Where we send to: configured, or learned from the first heartbeat."""
    tlog: TlogWriter | None
    source: Address | None = None
    """The only address frames for this vehicle are accepted from (None: not yet known)."""
    spoofed: int = 0
    """Frames with this vehicle's system id from another address, dropped."""
    before_heartbeat: int = 0
    """Frames dropped because they came before the vehicle's first plausible autopilot heartbeat."""
    heard: bool = False
    """Its first plausible autopilot heartbeat has arrived."""
    signing: bool = False
    """Its connection signs and checks MAVLink 2 signatures."""
    signed_unverified: int = 0
    """Signed frames accepted unchecked because the config has no key for it."""
    sequences: VehicleSequences = field(default_factory=VehicleSequences)
    """Frames received and lost per component, from the MAVLink sequence numbers (link quality)."""


def _is_autopilot(mav_type: int, autopilot: int) -> bool:
    """A HEARTBEAT's type and autopilot fields are an autopilot's (a ground station or companion
    sends MAV_TYPE_GCS or MAV_AUTOPILOT_INVALID)."""
    return mav_type != _MAV_TYPE_GCS and autopilot != _MAV_AUTOPILOT_INVALID


class Links:
    """Open with :meth:`open`; then :meth:`send_*` by vehicle index; :meth:`close` at the end."""

    def __init__(self, raw_receive: bool = True) -> None:
        self.raw_receive = raw_receive
        """UDP telemetry of :data:`~ftf_offboard.supervisor.state.RAW_MESSAGE_IDS` is read
        straight from its bytes (False: every frame becomes a message object, the reference)."""
        self._routes: list[_Route] = []
        self._by_endpoint_sysid: dict[tuple[int, int], int] = {}
        self.endpoints: list[Endpoint] = []
        self.unrouted = 0
        self._unrouted_sources: dict[tuple[int, int], dict[str, Any]] = {}
        """Per (connection, system id) no vehicle has: its frames and the first one's ids and
        sender (at most 256 per connection, so a flood of forged ids cannot grow it further)."""
        self._state: FleetState | None = None
        self._names: list[str] = []

    @classmethod
    async def open(cls, vehicles: Sequence[VehicleConfig], state: FleetState,
                   tlogs: dict[str, TlogWriter] | None = None, *, raw_receive: bool = True) -> Links:
        """Open one endpoint per distinct connection of ``vehicles`` and route into ``state``.

        Raises UsageError naming the vehicle and URL when a socket or device cannot be opened.
        """
        links = cls(raw_receive)
        links._state = state
        links._names = [v.name for v in vehicles]
        by_connection: dict[ConnectionSpec, Endpoint] = {}
        try:
            for index, vehicle in enumerate(vehicles):
                spec = vehicle.connection
                endpoint = by_connection.get(spec)
                if endpoint is None:
                    endpoint = await links._open_endpoint(vehicle, len(links.endpoints))
                    by_connection[spec] = endpoint
                    links.endpoints.append(endpoint)
                address = {"udpout": spec.address, "tcp": spec.address,
                           "serial": (spec.device, 0)}.get(spec.scheme)
                tlog = tlogs.get(vehicle.name) if tlogs else None
                # A serial device or a TCP connection is point to point; a UDP vehicle's source is
                # its first heartbeat's (also for udpout: a reply from "localhost:P" arrives from 127.0.0.1:P).
                source = address if spec.scheme in ("serial", "tcp") else None
                links._routes.append(_Route(endpoint, vehicle.system_id, vehicle.component_id, address, tlog,
                                            source=source, signing=vehicle.signing_key is not None))
                links._by_endpoint_sysid[(links.endpoints.index(endpoint), vehicle.system_id)] = index
        except BaseException:
            links.close()
            raise
        return links

    async def _open_endpoint(self, vehicle: VehicleConfig, endpoint_index: int) -> Endpoint:
        spec = vehicle.connection

        def on_message(message: Any, address: Address) -> None:
            self._deliver(endpoint_index, message, address)

        if spec.scheme == "serial":
            try:
                return SerialEndpoint(spec, SUPERVISOR_SYSTEM_ID, SUPERVISOR_COMPONENT_ID, on_message)
            except UsageError as error:
                raise UsageError(f"vehicle {vehicle.name!r}: url {vehicle.url!r}: {error}") from None

        if spec.scheme == "tcp":
            return TcpEndpoint(spec.address, SUPERVISOR_SYSTEM_ID, SUPERVISOR_COMPONENT_ID, on_message)

        local = spec.address if spec.scheme == "udpin" else None
        remote = spec.address if spec.scheme == "udpout" else None
        try:
            endpoint = await MavlinkEndpoint.open(source_system=SUPERVISOR_SYSTEM_ID,
                                                  source_component=SUPERVISOR_COMPONENT_ID,
                                                  on_message=on_message, local=local, remote=remote,
                                                  signing_key=vehicle.signing_key)
        except UsageError as error:
            raise UsageError(f"vehicle {vehicle.name!r}: url {vehicle.url!r}: {error}") from None
        if self.raw_receive:
            endpoint.take_raw(RAW_MESSAGE_IDS, lambda frames, message_ids, address: self._deliver_frames(
                endpoint_index, frames, message_ids, address))
        return endpoint

    def _deliver(self, endpoint_index: int, message: Any, address: Address) -> None:
        """Route one incoming message by its source system id."""
        component = message.get_srcComponent()
        message_id = message.get_msgId()
        autopilot_heartbeat = message_id == _MSG_HEARTBEAT and _is_autopilot(message.type, message.autopilot)
        vehicle = self._accept(endpoint_index, message.get_srcSystem(), component, message_id,
                               message.get_seq(), address, autopilot_heartbeat)
        if vehicle is None:
            return
        route = self._routes[vehicle]
        if not route.signing and _carries_signature(message):
            route.signed_unverified += 1
            if route.signed_unverified == 1 and self._state is not None:
                self._state.events[vehicle].notes.append(
                    "it signs its frames (MAVLink 2 signing) but the config has no signing key for it: "
                    "it will refuse our unsigned commands (set signing_key_env or signing_key_file)")
        if route.tlog is not None:
            route.tlog.write(bytes(message.get_msgbuf()))
        assert self._state is not None
        self._state.handle(vehicle, message, component)

    def _deliver_frames(self, endpoint_index: int, frames: list[bytes], message_ids: list[int],
                        address: Address) -> None:
        """:meth:`_deliver_frame` for a datagram's checked unsigned frames of the streamed telemetry.

        A datagram from one sender (one system and component id, as PX4 and the built-in
        vehicle pack them) of a vehicle already heard from its own address is routed once: its
        sequence numbers counted, one ``.tlog`` write with one timestamp (its frames arrived
        together), its frames folded into the state together. Anything else (several senders,
        a vehicle not yet heard, whose first autopilot heartbeat must be found, another
        address) is taken frame by frame, where each is counted or dropped on its own."""
        first = frames[0]
        system_id, component = first[5], first[6]
        vehicle = self._by_endpoint_sysid.get((endpoint_index, system_id))
        route = self._routes[vehicle] if vehicle is not None else None
        if (route is None or not route.heard or address != route.source
                or any(frame[5] != system_id or frame[6] != component for frame in frames)):
            for frame, message_id in zip(frames, message_ids):
                self._deliver_frame(endpoint_index, frame, message_id, address)
            return
        route.sequences.observe_frames(component, frames)
        if route.tlog is not None:
            route.tlog.write_frames(frames)
        assert self._state is not None
        self._state.handle_frames(vehicle, frames, message_ids, component)  # type: ignore[arg-type]

    def _deliver_frame(self, endpoint_index: int, frame: bytes, message_id: int, address: Address) -> None:
        """:meth:`_deliver` for a checked unsigned frame of the streamed telemetry, from its bytes."""
        component = frame[6]
        autopilot_heartbeat = False
        if message_id == _MSG_HEARTBEAT:
            payload = padded_payload(frame, _HEARTBEAT_TYPE_OFFSET + 2)
            autopilot_heartbeat = _is_autopilot(payload[_HEARTBEAT_TYPE_OFFSET], payload[_HEARTBEAT_TYPE_OFFSET + 1])
        vehicle = self._accept(endpoint_index, frame[5], component, message_id, frame[4], address,
                               autopilot_heartbeat)
        if vehicle is None:
            return
        route = self._routes[vehicle]
        if route.tlog is not None:
            route.tlog.write(frame)
        assert self._state is not None
        self._state.handle_frame(vehicle, frame, message_id, component)

    def _accept(self, endpoint_index: int, system_id: int, component: int, message_id: int, sequence: int,
                address: Address, autopilot_heartbeat: bool) -> int | None:
        """The vehicle a frame is from, or None (counted) when it is unrouted, early or spoofed.
        ``autopilot_heartbeat``: the frame is a HEARTBEAT whose type and autopilot say autopilot."""
        vehicle = self._by_endpoint_sysid.get((endpoint_index, system_id))
        if vehicle is None:
            self.unrouted += 1
            source = self._unrouted_sources.get((endpoint_index, system_id))
            if source is None:
                self._unrouted_sources[(endpoint_index, system_id)] = source = {
                    "connection": endpoint_index, "system_id": system_id, "component_id": component,
                    "first_message_id": message_id, "first_from": f"{address[0]}:{address[1]}", "frames": 0}
            source["frames"] += 1
            return None
        route = self._routes[vehicle]
        if route.source is not None and address != route.source:
            route.spoofed += 1
            if route.spoofed == 1 and self._state is not None:
                self._state.events[vehicle].notes.append(
                    f"frames with its system id {route.system_id} from {address[0]}:{address[1]}, not its "
                    f"address {route.source[0]}:{route.source[1]}: dropped and counted (links.spoofed in run.json)")
            return None
        if not route.heard:
            if not (autopilot_heartbeat and component == route.component_id):
                route.before_heartbeat += 1
                return None
            route.heard = True
            route.source = route.address = address
        route.sequences.observe(component, sequence)
        return vehicle

    def sequences(self) -> list[VehicleSequences]:
        """Per vehicle, its frames received and lost (from their sequence numbers)."""
        return [route.sequences for route in self._routes]

    def is_reachable(self, vehicle: int) -> bool:
        """True once the vehicle's address is known (its first heartbeat, or a udpout remote)."""
        return self._routes[vehicle].address is not None

    def _send(self, vehicle: int, message: Any) -> None:
        self._send_frame(vehicle, self._routes[vehicle].endpoint.pack(message))

    def _send_frame(self, vehicle: int, frame: bytes) -> None:
        route = self._routes[vehicle]
        if route.address is None:
            return
        route.endpoint.send_frame(frame, route.address)
        if route.tlog is not None:
            route.tlog.write(frame)

    def codec(self, vehicle: int) -> Any:
        """The pymavlink codec of the vehicle's endpoint (to build messages with)."""
        return self._routes[vehicle].endpoint.codec

    def send_attitude_target(self, vehicle: int, time_s: float, type_mask: int,
                             quaternion: Sequence[float], thrust: float) -> None:
        """SET_ATTITUDE_TARGET to the vehicle's autopilot component."""
        self.send_attitude_targets((vehicle,), time_s, (type_mask,), (quaternion,), (thrust,))

    def send_attitude_targets(self, vehicles: Sequence[int], time_s: float, type_masks: Sequence[int],
                              quaternions: Sequence[Sequence[float]], thrusts: Sequence[float]) -> None:
        """SET_ATTITUDE_TARGET to each of ``vehicles`` (one tick's setpoints, body rates ignored
        by the type mask): packed by one prepared packer (no layout look-up, no message object),
        one timestamp for their ``.tlog`` records. Byte-identical to pymavlink (tested)."""
        time_ms = int(time_s * _SECONDS_TO_MS) & 0xFFFFFFFF
        stamp = tlog_stamp()
        for vehicle, type_mask, (w, x, y, z), thrust in zip(vehicles, type_masks, quaternions, thrusts):
            route = self._routes[vehicle]
            address = route.address
            if address is None:
                continue
            endpoint = route.endpoint
            # SET_ATTITUDE_TARGET's payload in wire order: time, q[4], body rates, thrust, target
            # system and component, type mask.
            values = (time_ms, w, x, y, z, 0.0, 0.0, 0.0, thrust, route.system_id, route.component_id, type_mask)
            frame = (endpoint.pack_fast(_ATTITUDE_TARGET_PACKER, values) if isinstance(endpoint, MavlinkEndpoint)
                     else endpoint.pack_wire_values(MSG_SET_ATTITUDE_TARGET, values))
            endpoint.send_frame(frame, address)
            if route.tlog is not None:
                route.tlog.write(frame, stamp)

    def send_heartbeat(self, vehicle: int) -> None:
        """HEARTBEAT to the vehicle as an onboard controller (MAV_TYPE_ONBOARD_CONTROLLER,
        MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE), which every MAVLink component sends once a second.
        ArduPilot's GCS failsafe (``FS_GCS_ENABLE``) watches the heartbeats of system
        ``MAV_GCS_SYSID``; PX4 counts an onboard controller as no ground station, so its data-link
        loss action stays what it was."""
        codec = self._routes[vehicle].endpoint.codec
        self._send(vehicle, codec.heartbeat_encode(_MAV_TYPE_ONBOARD_CONTROLLER, _MAV_AUTOPILOT_INVALID, 0, 0,
                                                   _MAV_STATE_ACTIVE))

    def send_command(self, vehicle: int, command: CommandLong, confirmation: int = 0) -> None:
        """COMMAND_LONG to the vehicle's autopilot component."""
        route = self._routes[vehicle]
        message = route.endpoint.codec.command_long_encode(
            route.system_id, route.component_id, command.command, confirmation, *command.params)
        self._send(vehicle, message)

    def request_interval(self, vehicle: int, message_id: int, interval_s: float) -> None:
        """SET_MESSAGE_INTERVAL: stream ``message_id`` every ``interval_s`` seconds."""
        self._set_message_interval(vehicle, message_id, float(round(interval_s * 1e6)))

    def stop_stream(self, vehicle: int, message_id: int) -> None:
        """SET_MESSAGE_INTERVAL with interval −1: stop streaming ``message_id``."""
        self._set_message_interval(vehicle, message_id, -1.0)

    def _set_message_interval(self, vehicle: int, message_id: int, interval_us: float) -> None:
        self.send_command(vehicle, CommandLong(MAV_CMD_SET_MESSAGE_INTERVAL,
                                               (float(message_id), interval_us, 0.0, 0.0, 0.0, 0.0, 0.0)))

    def request_data_stream(self, vehicle: int, rate_hz: float) -> None:
        """REQUEST_DATA_STREAM(MAV_DATA_STREAM_ALL, ``rate_hz``, start): the older way to ask
        ArduPilot for telemetry, for firmware that ignores SET_MESSAGE_INTERVAL."""
        route = self._routes[vehicle]
        self._send(vehicle, route.endpoint.codec.request_data_stream_encode(
            route.system_id, route.component_id, 0, max(1, min(int(round(rate_hz)), 65535)), 1))

    def request_parameter(self, vehicle: int, name: str) -> None:
        """PARAM_REQUEST_READ by name; the vehicle answers with PARAM_VALUE."""
        route = self._routes[vehicle]
        self._send(vehicle, route.endpoint.codec.param_request_read_encode(
            route.system_id, route.component_id, name.encode(), -1))

    def set_parameter(self, vehicle: int, name: str, value: float, param_type: int) -> None:
        """PARAM_SET; the vehicle answers with PARAM_VALUE carrying the value it now has."""
        route = self._routes[vehicle]
        self._send(vehicle, route.endpoint.codec.param_set_encode(
            route.system_id, route.component_id, name.encode(), value, param_type))

    def connection_hint(self, vehicle: int) -> str:
        """Why a vehicle on a TCP connection is not heard ("" when connected or not TCP)."""
        endpoint = self._routes[vehicle].endpoint
        return endpoint.last_error if isinstance(endpoint, TcpEndpoint) else ""

    def signing_hint(self, vehicle: int) -> str:
        """Why a vehicle may not be hearing us or we it, as far as MAVLink 2 signing goes
        ("" when signing is not the problem)."""
        route = self._routes[vehicle]
        if route.signing:
            counters = getattr(route.endpoint, "counters", None)
            refused = counters.bad_signature if counters is not None else 0
            if refused:
                return (f"{refused} frames on its connection refused for a missing or wrong MAVLink 2 signature: "
                        "does the vehicle sign, with this config's key?")
            return ""
        if route.signed_unverified:
            return "it signs its frames but the config has no signing key for it, so it refuses our unsigned commands"
        return ""

    def counters(self) -> dict[str, Any]:
        """Per connection what was received, rejected (bad CRC, signature, unknown id,
        malformed) and sent, and the frames from system ids no vehicle has (with where each such
        system id came from, first: ``unrouted_sources``)."""
        return {"unrouted": self.unrouted,
                "unrouted_sources": list(self._unrouted_sources.values()),
                "spoofed": {self._names[i]: r.spoofed for i, r in enumerate(self._routes)},
                "before_heartbeat": {self._names[i]: r.before_heartbeat for i, r in enumerate(self._routes)},
                "signed_unverified": {self._names[i]: r.signed_unverified for i, r in enumerate(self._routes)},
                "addresses": {self._names[i]: None if r.source is None else f"{r.source[0]}:{r.source[1]}"
                              for i, r in enumerate(self._routes)},
                "connections": [endpoint.counters.as_dict() for endpoint in self.endpoints]}

    def close(self) -> None:
        """Close every endpoint."""
        for endpoint in self.endpoints:
            endpoint.close()
