"""``ftf-offboard provision-signing CONFIG``: give each vehicle the config's MAVLink 2 signing key.

For every vehicle with ``signing_key_env`` or ``signing_key_file`` (UDP connections only, as
for flying), grouped by connection (vehicles sharing one share its key):

1. listen, unsigned, for the vehicle's first HEARTBEAT from its autopilot component (its address);
2. send it SETUP_SIGNING (msg 256): target system and component, the 32-byte key, and
   ``initial_timestamp`` = now in 10 µs units since 2015-01-01 (MAVLink's signing epoch), first
   unsigned (a vehicle that does not sign yet takes the first key on trust), then signed with
   the key every :data:`RESEND_INTERVAL_S` (a vehicle that already signs accepts a new key only
   signed with its current one; UDP may lose any one datagram, and SETUP_SIGNING is never
   acknowledged);
3. switch our side to the key (only validly signed frames are delivered from then on) and wait
   for a HEARTBEAT signed with it: the proof that the vehicle now signs with the key.

The key is never printed. Exit 0 when every vehicle proved it signs with the key, 1 otherwise,
with one line per vehicle saying what happened.
"""

from __future__ import annotations

import argparse
import asyncio
from dataclasses import dataclass
from typing import Any

from ftf_offboard.aio import run as run_async
from ftf_offboard.config import FlightConfig, VehicleConfig, load_config
from ftf_offboard.errors import UsageError
from ftf_offboard.mavlink.connection import ConnectionSpec
from ftf_offboard.mavlink.transport import Address, MavlinkEndpoint, signing_timestamp_now
from ftf_offboard.supervisor.links import SUPERVISOR_COMPONENT_ID, SUPERVISOR_SYSTEM_ID

RESEND_INTERVAL_S = 0.5
"""SETUP_SIGNING is sent again this often (s) until a signed heartbeat comes back."""
DEFAULT_TIMEOUT_S = 5.0
"""How long (s) to wait for the first heartbeat, and again for a signed one (PX4 sends 1 Hz)."""
MAX_TIMEOUT_S = 600.0

_MSG_HEARTBEAT = 0
_MAV_TYPE_GCS = 6
_MAV_AUTOPILOT_INVALID = 8
_MAVLINK2_MARKER = 0xFD
_MAVLINK_IFLAG_SIGNED = 0x01

PROVISIONED = "provisioned"
ALREADY = "already signing with this key"
NO_HEARTBEAT = "no heartbeat"
NOT_SIGNING = "does not sign"
OTHER_KEY = "signs with another key"


@dataclass
class _Vehicle:
    """What was heard from one vehicle on a connection being provisioned."""

    config: VehicleConfig
    address: Address | None = None
    signed_before: bool = False
    """Its first heartbeat carried a signature (checked with nothing: it signed already)."""
    verified: bool = False
    """A heartbeat signed with the config's key came back after the switch."""
    sent: int = 0
    """SETUP_SIGNING messages sent to it."""


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the arguments of ``provision-signing``."""
    parser.description = (
        "Send each vehicle of CONFIG that has a signing key (signing_key_env, signing_key_file) "
        "SETUP_SIGNING with that key, then check that it signs: a heartbeat signed with the key "
        "comes back. The vehicles must be running and reachable as for 'fly'; the key is never printed.")
    parser.add_argument("config", help="flight config (TOML)")
    parser.add_argument("--vehicle", action="append", default=[], metavar="NAME",
                        help="provision only this vehicle (repeatable; default: every vehicle with a key)")
    parser.add_argument("--timeout-s", type=float, default=DEFAULT_TIMEOUT_S, metavar="S",
                        help=f"wait this long for the first heartbeat and again for a signed one "
                             f"(default {DEFAULT_TIMEOUT_S:g} s)")


def chosen_vehicles(config: FlightConfig, names: list[str]) -> list[VehicleConfig]:
    """The vehicles to provision: ``names`` (each must exist and have a key), or every vehicle
    with a key. Raises UsageError (one line) when there is none."""
    by_name = {v.name: v for v in config.vehicles}
    for name in names:
        if name not in by_name:
            raise UsageError(f"--vehicle {name!r}: no such vehicle in the config ({', '.join(by_name)})")
        if by_name[name].signing_key is None:
            raise UsageError(f"--vehicle {name!r}: it has no signing key in the config "
                             "(signing_key_env or signing_key_file)")
    chosen = [by_name[n] for n in dict.fromkeys(names)] if names else [
        v for v in config.vehicles if v.signing_key is not None]
    if not chosen:
        raise UsageError("no vehicle in the config has a signing key (signing_key_env or signing_key_file)")
    return chosen


def _carries_signature(message: Any) -> bool:
    frame = message.get_msgbuf()
    return len(frame) > 2 and frame[0] == _MAVLINK2_MARKER and bool(frame[2] & _MAVLINK_IFLAG_SIGNED)


async def _provision_connection(spec: ConnectionSpec, vehicles: list[VehicleConfig],
                                timeout_s: float) -> list[_Vehicle]:
    """Provision the vehicles of one UDP connection (one socket, one key)."""
    heard = {v.system_id: _Vehicle(v) for v in vehicles}
    key = vehicles[0].signing_key
    assert key is not None
    switched = False

    def on_message(message: Any, address: Address) -> None:
        vehicle = heard.get(message.get_srcSystem())
        if (vehicle is None or message.get_msgId() != _MSG_HEARTBEAT
                or message.get_srcComponent() != vehicle.config.component_id):
            return
        if vehicle.address is None:
            vehicle.address = address
            vehicle.signed_before = _carries_signature(message)
        elif address == vehicle.address and switched:
            vehicle.verified = True  # delivered by a signing endpoint: its signature checked out

    endpoint = await MavlinkEndpoint.open(
        source_system=SUPERVISOR_SYSTEM_ID, source_component=SUPERVISOR_COMPONENT_ID, on_message=on_message,
        local=spec.address if spec.scheme == "udpin" else None,
        remote=spec.address if spec.scheme == "udpout" else None)
    loop = asyncio.get_running_loop()
    try:
        deadline = loop.time() + timeout_s
        next_hello = loop.time()
        while loop.time() < deadline and any(v.address is None for v in heard.values()):
            if spec.scheme == "udpout" and loop.time() >= next_hello:
                # A udpout vehicle answers whoever talks to it: say hello until it has.
                endpoint.send(endpoint.codec.heartbeat_encode(_MAV_TYPE_GCS, _MAV_AUTOPILOT_INVALID, 0, 0, 0))
                next_hello += RESEND_INTERVAL_S
            await asyncio.sleep(0.05)

        def send_setup() -> None:
            for vehicle in heard.values():
                if vehicle.address is not None and not vehicle.verified:
                    endpoint.send(endpoint.codec.setup_signing_encode(
                        vehicle.config.system_id, vehicle.config.component_id, list(key),
                        signing_timestamp_now()), vehicle.address)
                    vehicle.sent += 1

        send_setup()  # unsigned: a vehicle that does not sign yet takes its first key on trust
        endpoint.set_signing(key)
        switched = True
        deadline = loop.time() + timeout_s
        next_send = loop.time() + RESEND_INTERVAL_S
        while loop.time() < deadline and not all(v.verified for v in heard.values() if v.address is not None):
            await asyncio.sleep(0.05)
            if loop.time() >= next_send:
                send_setup()
                next_send += RESEND_INTERVAL_S
    finally:
        endpoint.close()
    return list(heard.values())


def outcome(vehicle: _Vehicle) -> str:
    """One of :data:`PROVISIONED`, :data:`ALREADY`, :data:`NO_HEARTBEAT`, :data:`NOT_SIGNING`,
    :data:`OTHER_KEY`."""
    if vehicle.address is None:
        return NO_HEARTBEAT
    if vehicle.verified:
        return ALREADY if vehicle.signed_before else PROVISIONED
    return OTHER_KEY if vehicle.signed_before else NOT_SIGNING


def describe(vehicle: _Vehicle, timeout_s: float) -> str:
    """The one line printed for ``vehicle``."""
    config = vehicle.config
    where = f"{config.name} (system {config.system_id}, {config.url})"
    result = outcome(vehicle)
    if result == NO_HEARTBEAT:
        return f"{where}: no heartbeat from component {config.component_id} within {timeout_s:g} s: is it running?"
    if result == PROVISIONED:
        return f"{where}: provisioned: it now signs its heartbeats with the config's key"
    if result == ALREADY:
        return f"{where}: already signing with the config's key"
    if result == OTHER_KEY:
        return (f"{where}: it signs with another key: a new key is only accepted signed with the current one "
                "(clear it on the vehicle, or put its current key in the config)")
    return (f"{where}: sent SETUP_SIGNING {vehicle.sent} times, but no heartbeat signed with the key came back "
            f"within {timeout_s:g} s: the vehicle does not take SETUP_SIGNING (PX4 v1.16 has no MAVLink "
            "signing; docs/supervisor.md)")


async def provision(vehicles: list[VehicleConfig], timeout_s: float) -> list[_Vehicle]:
    """Provision ``vehicles`` (UDP, each with a key), every connection at once."""
    by_connection: dict[ConnectionSpec, list[VehicleConfig]] = {}
    for vehicle in vehicles:
        if vehicle.connection.scheme not in ("udpin", "udpout"):
            raise UsageError(f"vehicle {vehicle.name!r}: url {vehicle.url!r}: signing is provisioned over UDP only")
        by_connection.setdefault(vehicle.connection, []).append(vehicle)
    results = await asyncio.gather(*(_provision_connection(spec, group, timeout_s)
                                     for spec, group in by_connection.items()))
    order = {v.name: k for k, v in enumerate(vehicles)}
    return sorted((v for group in results for v in group), key=lambda v: order[v.config.name])


def run(args: argparse.Namespace) -> int:
    """Provision the chosen vehicles, print one line each; 0 when every one signs with the key."""
    if not 0 < args.timeout_s <= MAX_TIMEOUT_S:
        raise UsageError(f"--timeout-s must be in (0, {MAX_TIMEOUT_S:g}] s, got {args.timeout_s}")
    config = load_config(args.config)
    vehicles = chosen_vehicles(config, args.vehicle)
    results = run_async(provision(vehicles, args.timeout_s))
    for vehicle in results:
        print(describe(vehicle, args.timeout_s), flush=True)
    return 0 if all(outcome(v) in (PROVISIONED, ALREADY) for v in results) else 1
