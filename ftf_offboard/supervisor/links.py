"""The supervisor's MAVLink links: one endpoint per connection, vehicles told apart by system id.

A connection is a UDP socket (``udpin``/``udpout``) or a serial device (``serial``, read in a
thread: :mod:`ftf_offboard.supervisor.serial_link`). Several vehicles may share one connection (PX4 puts every instance beyond 10 on port 14549):
all of them arrive on one socket and are demultiplexed by the frame's source system id. One
socket per *connection*, not per vehicle, is also what scales: DESIGN.md measured one socket
per vehicle starving a 100 Hz tick beyond ~100 vehicles, and one shared socket not.

Every frame to or from a vehicle is appended to that vehicle's ``.tlog``. Frames from system
ids no vehicle has are counted (``unrouted``) and dropped.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20.common import MAVLINK_MSG_ID_SET_ATTITUDE_TARGET as MSG_SET_ATTITUDE_TARGET

from ftf_offboard.config import VehicleConfig
from ftf_offboard.errors import UsageError
from ftf_offboard.mavlink.connection import ConnectionSpec
from ftf_offboard.mavlink.transport import Address, MavlinkEndpoint
from ftf_offboard.supervisor.autopilot import MAV_CMD_SET_MESSAGE_INTERVAL, CommandLong
from ftf_offboard.supervisor.logs import TlogWriter
from ftf_offboard.supervisor.serial_link import SerialEndpoint
from ftf_offboard.supervisor.state import FleetState

SUPERVISOR_SYSTEM_ID = 245
"""Our MAVLink system id: MAVSDK's ground-station default, never a vehicle's."""
SUPERVISOR_COMPONENT_ID = 191
"""MAV_COMP_ID_ONBOARD_COMPUTER: an offboard computer commanding the autopilot."""

_SECONDS_TO_MS = 1000.0


Endpoint = MavlinkEndpoint | SerialEndpoint


@dataclass
class _Route:
    """Where one vehicle is: its endpoint, ids and (once heard) its address."""

    endpoint: Endpoint
    system_id: int
    component_id: int
    address: Address | None
    tlog: TlogWriter | None


class Links:
    """Open with :meth:`open`; then :meth:`send_*` by vehicle index; :meth:`close` at the end."""

    def __init__(self) -> None:
        self._routes: list[_Route] = []
        self._by_endpoint_sysid: dict[tuple[int, int], int] = {}
        self.endpoints: list[Endpoint] = []
        self.unrouted = 0
        self._state: FleetState | None = None

    @classmethod
    async def open(cls, vehicles: Sequence[VehicleConfig], state: FleetState,
                   tlogs: dict[str, TlogWriter] | None = None) -> Links:
        """Open one endpoint per distinct connection of ``vehicles`` and route into ``state``.

        Raises UsageError naming the vehicle and URL when a socket or device cannot be opened.
        """
        links = cls()
        links._state = state
        by_connection: dict[ConnectionSpec, Endpoint] = {}
        try:
            for index, vehicle in enumerate(vehicles):
                spec = vehicle.connection
                endpoint = by_connection.get(spec)
                if endpoint is None:
                    endpoint = await links._open_endpoint(vehicle, len(links.endpoints))
                    by_connection[spec] = endpoint
                    links.endpoints.append(endpoint)
                address = {"udpout": spec.address, "serial": (spec.device, 0)}.get(spec.scheme)
                tlog = tlogs.get(vehicle.name) if tlogs else None
                links._routes.append(_Route(endpoint, vehicle.system_id, vehicle.component_id, address, tlog))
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

        local = spec.address if spec.scheme == "udpin" else None
        remote = spec.address if spec.scheme == "udpout" else None
        try:
            return await MavlinkEndpoint.open(source_system=SUPERVISOR_SYSTEM_ID,
                                              source_component=SUPERVISOR_COMPONENT_ID,
                                              on_message=on_message, local=local, remote=remote)
        except UsageError as error:
            raise UsageError(f"vehicle {vehicle.name!r}: url {vehicle.url!r}: {error}") from None

    def _deliver(self, endpoint_index: int, message: Any, address: Address) -> None:
        """Route one incoming message by its source system id."""
        vehicle = self._by_endpoint_sysid.get((endpoint_index, message.get_srcSystem()))
        if vehicle is None:
            self.unrouted += 1
            return
        route = self._routes[vehicle]
        route.address = address
        if route.tlog is not None:
            route.tlog.write(bytes(message.get_msgbuf()))
        assert self._state is not None
        self._state.handle(vehicle, message, message.get_srcComponent())

    def is_reachable(self, vehicle: int) -> bool:
        """True once the vehicle's address is known (heard from, or a udpout remote)."""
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
        route = self._routes[vehicle]
        if route.address is None:
            return
        w, x, y, z = quaternion
        # SET_ATTITUDE_TARGET's payload in wire order: time, q[4], body rates (unused: the
        # type mask ignores them), thrust, target system and component, type mask.
        self._send_frame(vehicle, route.endpoint.pack_wire_values(MSG_SET_ATTITUDE_TARGET, (
            int(time_s * _SECONDS_TO_MS) & 0xFFFFFFFF, w, x, y, z, 0.0, 0.0, 0.0, thrust,
            route.system_id, route.component_id, type_mask)))

    def send_command(self, vehicle: int, command: CommandLong, confirmation: int = 0) -> None:
        """COMMAND_LONG to the vehicle's autopilot component."""
        route = self._routes[vehicle]
        message = route.endpoint.codec.command_long_encode(
            route.system_id, route.component_id, command.command, confirmation, *command.params)
        self._send(vehicle, message)

    def request_interval(self, vehicle: int, message_id: int, interval_s: float) -> None:
        """SET_MESSAGE_INTERVAL: stream ``message_id`` every ``interval_s`` seconds."""
        interval_us = float(round(interval_s * 1e6))
        self.send_command(vehicle, CommandLong(MAV_CMD_SET_MESSAGE_INTERVAL,
                                               (float(message_id), interval_us, 0.0, 0.0, 0.0, 0.0, 0.0)))

    def counters(self) -> dict[str, Any]:
        """Per connection what was received, rejected (bad CRC, signature, unknown id,
        malformed) and sent, and the frames from system ids no vehicle has."""
        return {"unrouted": self.unrouted,
                "connections": [endpoint.counters.as_dict() for endpoint in self.endpoints]}

    def close(self) -> None:
        """Close every endpoint."""
        for endpoint in self.endpoints:
            endpoint.close()
