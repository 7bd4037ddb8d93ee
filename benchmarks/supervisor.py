"""Cost of one supervisor control tick for 3, 10, 100 and 1000 vehicles, and capacity at 50 Hz.

A tick is what the supervisor does per control period for n vehicles:

- decode: each vehicle's telemetry of one period — LOCAL_POSITION_NED, ATTITUDE,
  ATTITUDE_QUATERNION and GLOBAL_POSITION_INT in one datagram, as the built-in simulator and PX4
  pack them — through the real receive path (``MavlinkEndpoint.datagram_received`` → routing
  by system id → the state), once read straight from the bytes (``Links`` default,
  ``FleetState.handle_frame``) and once through pymavlink message objects (``raw_receive=False``,
  ``FleetState.handle``: the path before), in the same process;
- law: ``compute_setpoints`` ((10) on the Section 4 path graph extended to n, limits, (23),
  frames) on the whole fleet at once;
- encode + send: one SET_ATTITUDE_TARGET per vehicle packed and sent with ``sendto`` to a real
  loopback socket;
- csv: the tick's rows of ``controller.csv``.

Every frame in and out is also written to its vehicle's ``.tlog``, as in a flight.

The kernel-to-asyncio receive cost is measured separately in the same process (datagrams
blasted at a real endpoint, time until the event loop has delivered them all) and added per
datagram for the capacity estimate: the largest n whose p99 tick, plus receiving its n
datagrams, fits in half of the 20 ms period (the other half left for the event loop, logs and
the operating system).

Every figure is also printed as a ratio to a baseline measured in the same process (one
pymavlink decode of one LOCAL_POSITION_NED frame), so runs on different or loaded machines can
be compared. Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/supervisor.py``.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from ftf_offboard.config import VehicleConfig  # noqa: E402
from ftf_offboard.laws import ActuatorLimits, ConsensusGains, Graph  # noqa: E402
from ftf_offboard.mavlink.connection import parse_connection_url  # noqa: E402
from ftf_offboard.mavlink.transport import MavlinkEndpoint  # noqa: E402
from ftf_offboard.mavlink.px4 import Px4Mode, px4_base_mode  # noqa: E402
from ftf_offboard.supervisor.autopilot import Px4Autopilot  # noqa: E402
from ftf_offboard.supervisor.clock import WallClock  # noqa: E402
from ftf_offboard.supervisor.controller import Formation, Limits, compute_setpoints  # noqa: E402
from ftf_offboard.supervisor.links import Links  # noqa: E402
from ftf_offboard.supervisor.logs import RunLogs  # noqa: E402
from ftf_offboard.supervisor.state import RAW_MESSAGE_IDS, FleetState  # noqa: E402
from ftf_offboard.trajectories import paper_leader  # noqa: E402

SIZES = (3, 10, 100, 400, 1000)
TICKS = 200
RATE_HZ = 50.0
BUDGET_FRACTION = 0.5
"""Share of the control period the tick and its receive cost may use."""


VEHICLES_PER_PORT = 250
"""System ids are one byte: vehicles share a connection by the 250, as PX4 instances beyond 10 do."""


def _system_id(i: int) -> int:
    return i % VEHICLES_PER_PORT + 1


def _vehicle_configs(n: int) -> list[VehicleConfig]:
    """n vehicles, :data:`VEHICLES_PER_PORT` per udpin connection, told apart by system id."""
    specs = [parse_connection_url(f"udpin://127.0.0.1:{_free_port()}")
             for _ in range((n + VEHICLES_PER_PORT - 1) // VEHICLES_PER_PORT)]
    return [VehicleConfig(name=f"v{i}", url=str(specs[i // VEHICLES_PER_PORT]),
                          connection=specs[i // VEHICLES_PER_PORT], system_id=_system_id(i), component_id=1,
                          autopilot="px4", hover_thrust=0.5, min_thrust=0.12, max_thrust=1.0,
                          actuator_limits=ActuatorLimits(), origin_enu_m=(0.0, 0.0, 0.0))
            for i in range(n)]


def _telemetry_frames(n: int, time_ms: int, rng: np.random.Generator) -> list[bytes]:
    """Each vehicle's telemetry of one 20 ms period at ``time_ms``, packed as that vehicle, one
    datagram per vehicle: LOCAL_POSITION_NED, ATTITUDE, ATTITUDE_QUATERNION, GLOBAL_POSITION_INT."""
    datagrams: list[bytes] = []
    for i in range(n):
        codec = mavlink2.MAVLink(None, srcSystem=_system_id(i), srcComponent=1)
        x, y, z, vx, vy, vz = rng.normal(size=6)
        roll, pitch, yaw = rng.normal(scale=0.1, size=3)
        frames = [codec.local_position_ned_encode(time_ms, x, y, z, vx, vy, vz),
                  codec.attitude_encode(time_ms, roll, pitch, yaw, 0.0, 0.0, 0.0),
                  codec.attitude_quaternion_encode(time_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0.0] * 4),
                  codec.global_position_int_encode(time_ms, 473977420, 85455940, 489000, 1000, 0, 0, 0, 0)]
        datagrams.append(b"".join(bytes(frame.pack(codec)) for frame in frames))
    return datagrams


def _heartbeats(n: int) -> list[bytes]:
    base = px4_base_mode(Px4Mode.OFFBOARD, True)
    out = []
    for i in range(n):
        codec = mavlink2.MAVLink(None, srcSystem=_system_id(i), srcComponent=1)
        out.append(bytes(codec.heartbeat_encode(2, 12, base, Px4Mode.OFFBOARD.custom_mode, 4).pack(codec)))
    return out


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def baseline_decode_s(repeats: int = 20000) -> float:
    """Median cost of one pymavlink parse of one LOCAL_POSITION_NED frame, seconds."""
    codec = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = bytes(codec.local_position_ned_encode(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(codec))
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    samples = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeats // 5):
            parser.parse_buffer(frame)
        samples.append((time.perf_counter() - start) / (repeats // 5))
    return float(np.median(samples))


async def tick_costs(n: int, raw_receive: bool = True) -> dict[str, np.ndarray]:
    """Per-tick seconds of decode, law, encode+send and the CSV row over :data:`TICKS` ticks for
    ``n`` vehicles, with every frame also written to its vehicle's .tlog (as in a flight)."""
    rng = np.random.default_rng(n)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    vehicles = _vehicle_configs(n)
    clock = WallClock()
    state = FleetState([Px4Autopilot() for _ in range(n)], clock, None, [v.origin_enu_m for v in vehicles])
    log_dir = Path(tempfile.mkdtemp(prefix="ftf-bench-"))
    logs = RunLogs(log_dir, [v.name for v in vehicles])
    links = await Links.open(vehicles, state, logs.tlogs, raw_receive=raw_receive)
    identities = [(v.name, v.system_id, "commanded") for v in vehicles]
    statuses = [("OFFBOARD", 1, 0.0)] * n
    sink_address = sink.getsockname()
    endpoint_of = [links.endpoints[i // VEHICLES_PER_PORT] for i in range(n)]
    for i, frame in enumerate(_heartbeats(n)):
        endpoint_of[i].datagram_received(frame, sink_address)
    graph = Graph.ring(n) if n >= 3 else Graph.path(n)
    offsets = np.column_stack([np.cos(np.arange(n) * 2 * np.pi / n), np.sin(np.arange(n) * 2 * np.pi / n), np.zeros(n)])
    formation = Formation(graph, offsets, np.zeros(3), ConsensusGains())
    limits = Limits(ActuatorLimits(), np.full(n, 0.5), np.full(n, 0.12), np.ones(n))
    leader = paper_leader()
    autopilot = Px4Autopilot()
    yaw = np.zeros(n)
    costs: dict[str, list[float]] = {"decode": [], "law": [], "encode_send": [], "csv": []}
    for k in range(TICKS):
        # Each tick's own datagrams, stamped 20 ms after the last: a batch replayed with an older
        # time_boot_ms is rejected (time_backwards), which until 2026-12-25 made most samples
        # after the eighth tick take the rejection path, not the one a flight takes.
        frames = _telemetry_frames(n, 20 * (k + 1), rng)
        t0 = time.perf_counter()
        for j, frame in enumerate(frames):
            endpoint_of[j].datagram_received(frame, sink_address)
        t1 = time.perf_counter()
        setpoints = compute_setpoints(state.positions_enu(), state.velocities_enu(), formation,
                                      leader.sample(k / RATE_HZ), yaw, limits)
        t2 = time.perf_counter()
        quaternions, thrusts = setpoints.quaternion_ned.tolist(), setpoints.thrust.tolist()
        for i, (quaternion, thrust_normalized) in enumerate(zip(quaternions, thrusts)):
            mask, thrust = autopilot.attitude_target_thrust(thrust_normalized)
            links.send_attitude_target(i, k / RATE_HZ, mask, quaternion, thrust)
        t3 = time.perf_counter()
        numbers = np.column_stack([state.positions_enu(), state.velocities_enu(), state.euler_enu(), state.rates_flu(),
                                   setpoints.errors, setpoints.error_rates, setpoints.mu, setpoints.mu_limited,
                                   setpoints.euler_enu, setpoints.thrust, np.zeros((n, 3))])
        logs.csv.write_tick(k / RATE_HZ, "formation", identities, numbers, statuses)
        t4 = time.perf_counter()
        costs["decode"].append(t1 - t0)
        costs["law"].append(t2 - t1)
        costs["encode_send"].append(t3 - t2)
        costs["csv"].append(t4 - t3)
        try:
            while True:
                sink.recv(4096)
        except BlockingIOError:
            pass
    links.close()
    logs.close()
    shutil.rmtree(log_dir)
    sink.close()
    result = {name: np.array(values) for name, values in costs.items()}
    result["tick"] = result["decode"] + result["law"] + result["encode_send"] + result["csv"]
    return result


async def receive_cost_s(datagrams: int = 20000) -> float:
    """Wall seconds per datagram (one vehicle's period of telemetry, 4 frames) for asyncio to
    receive it and the endpoint to check and hand over its frames as bytes."""
    endpoint = await MavlinkEndpoint.open(source_system=245, source_component=191, on_message=lambda m, a: None,
                                          local=("127.0.0.1", 0))
    endpoint.take_raw(RAW_MESSAGE_IDS, lambda frame, message_id, address: None)
    counters = endpoint.counters
    frames = _telemetry_frames(2, 20, np.random.default_rng(0))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    address = endpoint.local_address
    start = time.perf_counter()
    sent = 0
    while sent < datagrams:
        for _ in range(50):
            sender.sendto(frames[sent % 2], address)
            sent += 1
        deadline = time.perf_counter() + 1.0
        while counters.datagrams_received < sent and time.perf_counter() < deadline:
            await asyncio.sleep(0)
    elapsed = time.perf_counter() - start
    endpoint.close()
    sender.close()
    return elapsed / max(counters.datagrams_received, 1)


def main() -> None:
    baseline = baseline_decode_s()
    receive = asyncio.run(receive_cost_s())
    period = 1.0 / RATE_HZ
    print(f"baseline: one pymavlink decode of LOCAL_POSITION_NED = {baseline * 1e6:.2f} µs (ratios below are in these units)")
    print(f"asyncio receive + decode + deliver, per datagram (incl. the sender's sendto): {receive * 1e6:.1f} µs "
          f"= {receive / baseline:.1f}× baseline")
    print()
    header = (f"{'n':>5} | {'decode p50/p99 ms':>18} | {'law p50/p99 ms':>16} | {'encode+send p50/p99 ms':>22} | "
              f"{'csv p50/p99 ms':>16} | {'tick p50/p99 ms':>16} | {'tick p99 / n':>12} | {'p99 / baseline':>14}")
    print(header)
    print("-" * len(header))
    ticks: dict[int, np.ndarray] = {}
    decode_ratios: dict[int, float] = {}
    for n in SIZES:
        reference = asyncio.run(tick_costs(n, raw_receive=False))["decode"]
        costs = asyncio.run(tick_costs(n))
        ticks[n] = costs["tick"]
        decode_ratios[n] = float(np.percentile(reference, 50) / np.percentile(costs["decode"], 50))
        p = {name: np.percentile(values, [50, 99]) * 1e3 for name, values in costs.items()}
        tick_p99 = p["tick"][1] / 1e3
        print(f"{n:>5} | {p['decode'][0]:8.3f}/{p['decode'][1]:<9.3f} | {p['law'][0]:7.3f}/{p['law'][1]:<8.3f} | "
              f"{p['encode_send'][0]:10.3f}/{p['encode_send'][1]:<11.3f} | {p['csv'][0]:7.3f}/{p['csv'][1]:<8.3f} | "
              f"{p['tick'][0]:7.3f}/{p['tick'][1]:<8.3f} | "
              f"{tick_p99 / n * 1e6:9.1f} µs | {tick_p99 / baseline:12.0f}×")
    print()
    print("decode from bytes against decode through message objects (p50 ratio): "
          + ", ".join(f"n={n}: {ratio:.2f}×" for n, ratio in decode_ratios.items()))
    print()
    for label, q in (("p50", 50), ("p99", 99)):
        small, large = (float(np.percentile(ticks[k], q)) for k in (SIZES[0], SIZES[-1]))
        slope = (large - small) / (SIZES[-1] - SIZES[0])
        per_vehicle = slope + receive
        capacity = max(0, int((BUDGET_FRACTION * period - small) / per_vehicle))
        print(f"capacity at {RATE_HZ:g} Hz from the {label} tick: {slope * 1e6:.1f} µs per vehicle + 1 datagram × "
              f"{receive * 1e6:.1f} µs received = {per_vehicle * 1e6:.1f} µs ({per_vehicle / baseline:.1f}× baseline); "
              f"{BUDGET_FRACTION:.0%} of {period * 1e3:g} ms holds about {capacity} vehicles in one process")
    print("(system ids cap one connection at 254 vehicles; more share several ports. On a loaded machine the p99 "
          "is set by preemption, not by the code: compare the baseline with DESIGN.md's 7.5 µs.)")


if __name__ == "__main__":
    main()
