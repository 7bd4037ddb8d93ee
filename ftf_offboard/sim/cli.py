"""``ftf-offboard sim``: host N simulated PX4-like or ArduPilot-like quadrotors on MAVLink until stopped.

When every socket is bound it prints one line, ``ready: N vehicles ...``, to stdout (flushed),
so a parent process knows it can connect. SIGINT or SIGTERM stop it cleanly (exit 0).
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys

from ftf_offboard import aio
from ftf_offboard.errors import UsageError
from ftf_offboard.frames import PX4_SITL_HOME, GeodeticOrigin
from ftf_offboard.sim.estimator import ESTIMATOR_ERRORS
from ftf_offboard.ports import GCS_PORT
from ftf_offboard.sim.fleet import INNER_LOOPS
from ftf_offboard.sim.personality import AUTOPILOT_PX4, AUTOPILOTS
from ftf_offboard.sim.swarm import Swarm, SwarmOptions


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the ``sim`` arguments."""
    parser.add_argument("--count", type=int, default=1, help="number of vehicles (default 1)")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind and send to (default 127.0.0.1)")
    parser.add_argument("--target-base-port", type=int, default=14540,
                        help="vehicle i sends to this port + i (default 14540, PX4's API port)")
    parser.add_argument("--single-target-port", action="store_true",
                        help="every vehicle sends to --target-base-port (as PX4 does from instance 10 on)")
    parser.add_argument("--vehicles-per-target-port", type=int, default=None, metavar="K",
                        help="vehicles share target ports by K: vehicle i sends to --target-base-port + i // K "
                             "with system id --sysid-base + i %% K (more than 254 vehicles in one process)")
    parser.add_argument("--bind-base-port", type=int, default=14580,
                        help="vehicle i binds this port + i (default 14580)")
    parser.add_argument("--gcs-port", type=int, default=GCS_PORT, metavar="PORT",
                        help=f"each vehicle also streams its ground-station link to this port, as PX4 SITL "
                             f"does (default {GCS_PORT}, where QGroundControl and MAVProxy listen; 0: off)")
    parser.add_argument("--sysid-base", type=int, default=1, help="system id of vehicle 0 (default 1)")
    parser.add_argument("--initial-positions", default=None, metavar="X,Y,Z;X,Y,Z",
                        help="start points in the world ENU frame, m, one triple per vehicle")
    parser.add_argument("--home", default=None, metavar="LAT,LON,ALT",
                        help="geodetic world origin (default PX4 SITL's 47.397742,8.545594,488)")
    parser.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second (default 1)")
    parser.add_argument("--lockstep", action="store_true",
                        help="advance time only as streamed setpoints arrive (deterministic tests)")
    parser.add_argument("--lockstep-period", type=float, default=0.02, metavar="S",
                        help="lockstep period, s (default 0.02)")
    parser.add_argument("--physics-rate", type=int, default=1000, metavar="HZ",
                        help="physics and attitude-loop rate (default 1000)")
    parser.add_argument("--no-disturbances", action="store_true", help="switch the paper's disturbances off")
    parser.add_argument("--signing-key", default=None, metavar="HEX",
                        help="MAVLink 2 signing key, 64 hex digits, as if provisioned: sign, and reject unsigned "
                             "frames but HEARTBEAT and RADIO_STATUS (without it a vehicle takes its key from "
                             "SETUP_SIGNING: 'ftf-offboard provision-signing')")
    parser.add_argument("--autopilot", choices=AUTOPILOTS, default=AUTOPILOT_PX4,
                        help="px4: behave as PX4 v1.16 (default); ardupilot: as ArduCopter 4.7 (modes, arming, "
                             "GUIDED_NOGPS, parameters, streams; docs/sim.md)")
    parser.add_argument("--tcp-base-port", type=int, default=None,
                        help="vehicle i also listens for MAVLink on TCP this port + STEP·i (ArduPilot SITL: 5760)")
    parser.add_argument("--tcp-port-step", type=int, default=10, metavar="STEP",
                        help="spacing of the TCP ports (default 10, as ArduPilot SITL)")
    parser.add_argument("--inner-loop", choices=INNER_LOOPS, default=None,
                        help="px4: PX4 v1.16's attitude/rate controllers on SIH's airframe, with drag (default "
                             "for --autopilot px4); paper: the paper's observer (24) and attitude law (27) on its "
                             "model (2), (3); ardupilot: ArduCopter SITL's measured attitude response (default "
                             "for --autopilot ardupilot)")
    parser.add_argument("--estimator-error", choices=ESTIMATOR_ERRORS, default="none",
                        help="none: telemetry reports the true state (default); sih: with the position and "
                             "velocity error of PX4's EKF2 on SIH, as measured")
    parser.add_argument("--pack-datagrams", action="store_true",
                        help="send each link's due telemetry as one datagram of several frames, as PX4 does "
                             "(default: one frame per datagram)")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="set a parameter on every vehicle (repeatable)")


def _positions(text: str | None) -> list[list[float]] | None:
    if text is None:
        return None
    try:
        return [[float(v) for v in triple.split(",")] for triple in text.split(";") if triple.strip()]
    except ValueError as error:
        raise UsageError(f"--initial-positions: expected 'x,y,z;x,y,z', got {text!r}") from error


def _home(text: str | None) -> GeodeticOrigin:
    if text is None:
        return PX4_SITL_HOME
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
        if not (abs(lat) <= 90.0 and abs(lon) <= 180.0 and -1000.0 <= alt <= 10000.0):  # NaN fails too
            raise ValueError(text)
        return GeodeticOrigin(lat, lon, alt)
    except ValueError as error:
        raise UsageError(f"--home: expected 'lat,lon,alt' with |lat| <= 90, |lon| <= 180, alt in "
                         f"[-1000, 10000] m, got {text!r}") from error


def _signing_key(text: str | None) -> bytes | None:
    if text is None:
        return None
    try:
        key = bytes.fromhex(text)
    except ValueError as error:
        raise UsageError("--signing-key: expected 64 hexadecimal digits") from error
    if len(key) != 32:
        raise UsageError(f"--signing-key: expected 64 hexadecimal digits (32 bytes), got {len(key)} bytes")
    return key


def _params(items: list[str]) -> dict[str, float]:
    params: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            params[name.strip()] = float(value)
        except ValueError as error:
            raise UsageError(f"--param: expected NAME=VALUE, got {item!r}") from error
    return params


def options_from_args(args: argparse.Namespace) -> SwarmOptions:
    """The :class:`SwarmOptions` the command line asks for (validated; UsageError if bad)."""
    options = SwarmOptions(
        count=args.count, host=args.host, target_base_port=args.target_base_port,
        single_target_port=args.single_target_port, vehicles_per_target_port=args.vehicles_per_target_port,
        bind_base_port=args.bind_base_port, gcs_port=args.gcs_port or None,
        system_id_base=args.sysid_base, initial_positions_enu=_positions(args.initial_positions),
        home=_home(args.home),
        speed=args.speed, lockstep=args.lockstep, lockstep_period_s=args.lockstep_period,
        physics_rate_hz=args.physics_rate, disturbances=not args.no_disturbances,
        signing_key=_signing_key(args.signing_key), params=_params(args.param), inner_loop=args.inner_loop,
        estimator_error=args.estimator_error, autopilot=args.autopilot, tcp_base_port=args.tcp_base_port,
        tcp_port_step=args.tcp_port_step, pack_datagrams=args.pack_datagrams,
    )
    options.validated()
    return options


async def _serve(options: SwarmOptions) -> int:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    async with Swarm(options) as swarm:
        ports = swarm.bound_ports
        last_port = options.target_port(options.count - 1)
        targets = options.target_base_port if last_port == options.target_base_port else (
            f"{options.target_base_port}-{last_port}")
        last_system_id = max(options.system_id(i) for i in range(min(options.count, 255)))
        print(
            f"ready: {options.count} vehicles, sysid {options.system_id_base}-"
            f"{last_system_id}, bound {options.host}:{ports[0]}-{ports[-1]}, "
            f"sending to {options.host}:{targets}"
            + (f", GCS {options.gcs_port}" if options.gcs_port is not None else "")
            + (f", TCP {', '.join(str(p) for p in swarm.tcp_ports)}" if options.tcp_base_port is not None else "")
            + (", lockstep" if options.lockstep else f", speed {options.speed:g}")
            + f", inner loop {options.resolved_inner_loop}"
            + (f", autopilot {options.autopilot}" if options.autopilot != AUTOPILOT_PX4 else ""),
            flush=True,
        )
        stopped = asyncio.ensure_future(stop.wait())
        failed = asyncio.ensure_future(swarm.wait_failed())
        await asyncio.wait({stopped, failed}, return_when=asyncio.FIRST_COMPLETED)
        stopped.cancel()
        if failed.done():
            print(f"ftf-offboard: error: simulator stopped: {failed.result()!r}", file=sys.stderr)
            return 1
        failed.cancel()
        return 0


def run(args: argparse.Namespace) -> int:
    """Run the swarm until SIGINT/SIGTERM; 0 on a clean stop, 1 if the simulator itself failed."""
    return aio.run(_serve(options_from_args(args)))
