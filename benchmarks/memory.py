"""Memory per vehicle of the simulator and the supervisor, and no growth over a 10-minute flight.

- **Simulator per vehicle**: Python heap (``tracemalloc``) held by a started ``Swarm`` of n
  vehicles (sockets bound, telemetry running), (heap(n_large) − heap(n_small)) / (n_large − n_small).
- **Supervisor per vehicle**: the same for the supervisor's per-vehicle state: ``FleetState``,
  ``Links`` (one shared UDP port), ``RunLogs`` (a ``.tlog`` per vehicle and the CSV), fed one
  second of PX4-rate telemetry per vehicle.
- **Growth**: 10 vehicles fly (armed, taken off, holding) for 10 minutes of simulated time in
  lockstep periods back to back (``Swarm.advance``: every telemetry message of the flight is
  built and sent); the heap is sampled every simulated minute, after a full garbage
  collection, which also empties CPython's free lists of small objects (a free list of
  up to 2 000 tuples per size is memory kept for reuse, not growth: without the collection the
  simulator's heap read 445 KiB after the first minute and 908 KiB from the sixth on, and 32 KiB
  with it). A leak shows as a heap that climbs minute after minute; a steady heap is flat after
  the first minute.

The baseline, measured in the same process, is the heap of one pymavlink ATTITUDE message
object (bytes), so the per-vehicle figures are also printed in those units.
Run: ``PYTHONPATH=. python3 benchmarks/memory.py``.
"""

from __future__ import annotations

import asyncio
import gc
import os
import shutil
import socket
import tempfile
import tracemalloc
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from ftf_offboard.config import VehicleConfig  # noqa: E402
from ftf_offboard.laws import ActuatorLimits  # noqa: E402
from ftf_offboard.mavlink.codec import FramePacker  # noqa: E402
from ftf_offboard.mavlink.connection import parse_connection_url  # noqa: E402
from ftf_offboard.mavlink.px4 import Px4Mode, px4_base_mode  # noqa: E402
from ftf_offboard.ports import free_udp_port_block  # noqa: E402
from ftf_offboard.sim import Swarm, SwarmOptions  # noqa: E402
from ftf_offboard.supervisor.autopilot import Px4Autopilot  # noqa: E402
from ftf_offboard.supervisor.clock import WallClock  # noqa: E402
from ftf_offboard.supervisor.links import Links  # noqa: E402
from ftf_offboard.supervisor.logs import RunLogs  # noqa: E402
from ftf_offboard.supervisor.state import FleetState  # noqa: E402

SIM_SIZES = (10, 110)
SUPERVISOR_SIZES = (10, 210)
GROWTH_VEHICLES = 10
GROWTH_MINUTES = 10


def baseline_bytes() -> float:
    """Heap bytes of one pymavlink ATTITUDE message object (the baseline unit)."""
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    messages = [mavlink2.MAVLink_attitude_message(k, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0) for k in range(1000)]
    size = (tracemalloc.get_traced_memory()[0] - before) / len(messages)
    tracemalloc.stop()
    return size


async def _swarm(count: int, fly: bool) -> Swarm:
    base = free_udp_port_block(2 * count)
    swarm = Swarm(SwarmOptions(count=count, target_base_port=base, bind_base_port=base + count,
                               params={"MIS_TAKEOFF_ALT": 1.0}, pack_datagrams=True))
    await swarm.start(run_clock=False)
    if fly:
        for commander in swarm.fleet.commanders:
            commander.arm(swarm.sim_time_s, offboard_signal=False, landed=True)
            commander.command_mode(Px4Mode.AUTO_TAKEOFF)
    swarm.advance(1.0)
    return swarm


async def sim_heap(count: int) -> int:
    """Heap bytes held by a started, flying swarm of ``count`` vehicles."""
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    swarm = await _swarm(count, fly=True)
    gc.collect()
    held = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    await swarm.stop()
    return held


async def supervisor_heap(count: int) -> int:
    """Heap bytes held by the supervisor's state, links and logs for ``count`` vehicles after
    one second of their telemetry."""
    directory = Path(tempfile.mkdtemp(prefix="ftf-memory-"))
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    port = free_udp_port_block(1)
    spec = parse_connection_url(f"udpin://127.0.0.1:{port}")
    vehicles = [VehicleConfig(name=f"v{i}", url=str(spec), connection=spec, system_id=i + 1, component_id=1,
                              autopilot="px4", hover_thrust=0.5, min_thrust=0.12, max_thrust=1.0,
                              actuator_limits=ActuatorLimits(), origin_enu_m=(0.0, 0.0, 0.0)) for i in range(count)]
    state = FleetState([Px4Autopilot() for _ in vehicles], WallClock(), None, [v.origin_enu_m for v in vehicles])
    logs = RunLogs(directory, [v.name for v in vehicles])
    links = await Links.open(vehicles, state, logs.tlogs)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    base = px4_base_mode(Px4Mode.OFFBOARD, True)
    codecs = [mavlink2.MAVLink(None, srcSystem=i + 1, srcComponent=1) for i in range(count)]
    for codec in codecs:
        sender.sendto(bytes(codec.heartbeat_encode(2, 12, base, Px4Mode.OFFBOARD.custom_mode, 4).pack(codec)),
                      ("127.0.0.1", port))
    for k in range(50):
        for codec in codecs:
            frames = [codec.local_position_ned_encode(20 * k, 0.1, 0.2, -1.0, 0, 0, 0),
                      codec.attitude_encode(20 * k, 0.01, 0.02, 0.3, 0, 0, 0),
                      codec.global_position_int_encode(20 * k, 473977420, 85455940, 489000, 1000, 0, 0, 0, 0)]
            sender.sendto(b"".join(bytes(f.pack(codec)) for f in frames), ("127.0.0.1", port))
        await asyncio.sleep(0.01)
    await asyncio.sleep(0.1)
    gc.collect()
    held = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    links.close()
    logs.close()
    sender.close()
    shutil.rmtree(directory)
    return held


async def supervisor_growth() -> list[int]:
    """Heap bytes after each minute of 10 vehicles' 50 Hz telemetry (one datagram of
    LOCAL_POSITION_NED, ATTITUDE, GLOBAL_POSITION_INT per vehicle per tick, handed to the
    endpoint's receive path directly, in vehicle time) with the tick's CSV rows written."""
    directory = Path(tempfile.mkdtemp(prefix="ftf-memory-"))
    port = free_udp_port_block(1)
    spec = parse_connection_url(f"udpin://127.0.0.1:{port}")
    count = GROWTH_VEHICLES
    vehicles = [VehicleConfig(name=f"v{i}", url=str(spec), connection=spec, system_id=i + 1, component_id=1,
                              autopilot="px4", hover_thrust=0.5, min_thrust=0.12, max_thrust=1.0,
                              actuator_limits=ActuatorLimits(), origin_enu_m=(0.0, 0.0, 0.0)) for i in range(count)]
    state = FleetState([Px4Autopilot() for _ in vehicles], WallClock(), None, [v.origin_enu_m for v in vehicles])
    logs = RunLogs(directory, [v.name for v in vehicles])
    links = await Links.open(vehicles, state, logs.tlogs)
    endpoint = links.endpoints[0]
    source = ("127.0.0.1", 9)
    base = px4_base_mode(Px4Mode.OFFBOARD, True)
    codecs = [mavlink2.MAVLink(None, srcSystem=i + 1, srcComponent=1) for i in range(count)]
    for codec in codecs:
        endpoint.datagram_received(bytes(codec.heartbeat_encode(2, 12, base, Px4Mode.OFFBOARD.custom_mode, 4)
                                         .pack(codec)), source)
    packers = [FramePacker(m) for m in (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink2.MAVLINK_MSG_ID_ATTITUDE,
                                        mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)]
    identities = [(v.name, v.system_id, "commanded") for v in vehicles]
    statuses = [("OFFBOARD", 1, 0.0)] * count
    tracemalloc.start()
    samples = []
    tick = 0
    for _ in range(GROWTH_MINUTES):
        for _ in range(60 * 50):
            tick += 1
            time_ms = 20 * tick
            for i in range(count):
                sequence = (3 * tick) % 256
                endpoint.datagram_received(
                    packers[0].pack((time_ms, 0.1, 0.2, -1.0, 0.0, 0.0, 0.0), sequence, i + 1, 1)
                    + packers[1].pack((time_ms, 0.01, 0.02, 0.3, 0.0, 0.0, 0.0), (sequence + 1) % 256, i + 1, 1)
                    + packers[2].pack((time_ms, 473977420, 85455940, 489000, 1000, 0, 0, 0, 0), (sequence + 2) % 256,
                                      i + 1, 1), source)
            logs.csv.write_tick(tick / 50, "formation", identities, np.zeros((count, 31)), statuses)
        gc.collect()
        samples.append(tracemalloc.get_traced_memory()[0])
    tracemalloc.stop()
    links.close()
    logs.close()
    shutil.rmtree(directory)
    return samples


async def growth() -> list[int]:
    """Heap bytes after each simulated minute of a 10-vehicle hover."""
    swarm = await _swarm(GROWTH_VEHICLES, fly=True)
    tracemalloc.start()
    samples = []
    for _ in range(GROWTH_MINUTES):
        swarm.advance(60.0)
        gc.collect()
        samples.append(tracemalloc.get_traced_memory()[0])
    tracemalloc.stop()
    assert (swarm.true_positions_enu()[:, 2] > 0.5).all(), "the fleet kept flying"
    await swarm.stop()
    return samples


def main() -> None:
    baseline = baseline_bytes()
    print(f"baseline: one pymavlink ATTITUDE message object = {baseline:.0f} B of heap", flush=True)
    asyncio.run(sim_heap(SIM_SIZES[0]))  # first use: the compiled kernel, module caches
    small, large = (asyncio.run(sim_heap(n)) for n in SIM_SIZES)
    sim_per_vehicle = (large - small) / (SIM_SIZES[1] - SIM_SIZES[0])
    asyncio.run(supervisor_heap(SUPERVISOR_SIZES[0]))
    small, large = (asyncio.run(supervisor_heap(n)) for n in SUPERVISOR_SIZES)
    supervisor_per_vehicle = (large - small) / (SUPERVISOR_SIZES[1] - SUPERVISOR_SIZES[0])
    print(f"{'process':>10} {'heap per vehicle':>17} {'× baseline':>11}")
    print(f"{'sim':>10} {sim_per_vehicle / 1024:>14.1f} KiB {sim_per_vehicle / baseline:>11.0f}")
    print(f"{'supervisor':>10} {supervisor_per_vehicle / 1024:>14.1f} KiB {supervisor_per_vehicle / baseline:>11.0f}")
    for label, run in (("sim", growth), ("supervisor", supervisor_growth)):
        samples = asyncio.run(run())
        print(f"\n{label}: {GROWTH_VEHICLES} vehicles, {GROWTH_MINUTES} minutes of vehicle time, heap after each "
              "minute (KiB):")
        print(" ".join(f"{s / 1024:.0f}" for s in samples))
        tail = np.array(samples[1:], dtype=float)
        slope = np.polyfit(np.arange(len(tail)), tail, 1)[0]
        print(f"minutes 2–{GROWTH_MINUTES}: {slope / 1024:+.2f} KiB per minute ({slope / baseline:+.1f} × baseline)")


if __name__ == "__main__":
    main()
