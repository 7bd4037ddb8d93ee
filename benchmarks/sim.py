"""Real-time factor and CPU per vehicle of the built-in simulator for 1, 3, 10 and 100 vehicles.

What is measured is the simulator's own cost with no client, for vehicles **flying** (armed,
taken off, holding position: the attitude loop and the position loop at work) and, for
comparison, **idle** on the ground (disarmed: the physics is skipped while every vehicle rests):
physics and the attitude loop at 1 kHz for the whole fleet (one numpy step), the 100 Hz outer
loop (commanders, navigators, position loop) and every vehicle's PX4-default telemetry
(~240 messages/s each, packed and sent with ``sendto``), stepped back to back through
``Swarm.advance`` without waiting. The telemetry goes to sockets bound on the target ports that
never read (a client that is absent or slow: the kernel drops what overflows), not to closed
ports, which answer every datagram with an ICMP port-unreachable that costs the sender 1.7× a
send. The last row is the 1000-vehicle fleet (four target ports of 250, as
``--vehicles-per-target-port``) with only the streams a formation asks for
(``[control] telemetry_streams = "needed"``: ATTITUDE and LOCAL_POSITION_NED at the 50 Hz control
rate, GLOBAL_POSITION_INT at 10 Hz, the others the supervisor stops, stopped), as the supervisor
asks them of every vehicle. Real-time factor = simulated seconds per wall second (> 1:
faster than real time); CPU per vehicle = process CPU seconds per simulated second / n.

Each figure is also printed as a ratio to a baseline measured in the same process (one pymavlink
pack of one ATTITUDE message), so runs on different or loaded machines can be compared; flying
fleets are also run with the physics stepped by the numpy reference instead of the compiled
kernel (:mod:`ftf_offboard.sim.px4_kernel`), in the same process.
Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/sim.py``.
"""

from __future__ import annotations

import asyncio
import os
import socket
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from ftf_offboard.mavlink.px4 import Px4Mode  # noqa: E402
from ftf_offboard.ports import free_udp_port_block  # noqa: E402
from ftf_offboard.sim import Swarm, SwarmOptions  # noqa: E402
from ftf_offboard.supervisor.autopilot import MSG_ATTITUDE, MSG_LOCAL_POSITION_NED, Px4Autopilot  # noqa: E402

FLEET_SIZES = (1, 3, 10, 100)
SIMULATED_SECONDS = {1: 3.0, 3: 3.0, 10: 2.0, 100: 1.0, 1000: 2.0}
LARGE_FLEET = 1000
"""The fleet flown with only the formation's streams."""
VEHICLES_PER_TARGET_PORT = 250
"""How the large fleet shares target ports (system ids 1–250 on each)."""
CONTROL_RATE_HZ = 50.0
"""The supervisor's control rate, at which it asks for ATTITUDE and LOCAL_POSITION_NED."""


def formation_stream_intervals_us() -> dict[int, int]:
    """The SET_MESSAGE_INTERVAL the supervisor sends every PX4 with ``telemetry_streams =
    "needed"``: message id → interval µs (−1 stops the stream)."""
    intervals = {message_id: -1 if rate_hz <= 0.0 else round(1e6 / rate_hz)
                 for message_id, rate_hz in Px4Autopilot.needed_stream_rates_hz.items()}
    for message_id in (MSG_ATTITUDE, MSG_LOCAL_POSITION_NED):
        intervals[message_id] = round(1e6 / CONTROL_RATE_HZ)
    return intervals


def baseline_pack_us(repeats: int = 20000) -> float:
    """Microseconds to pack one ATTITUDE message with pymavlink (the baseline unit)."""
    codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    message = mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    start = time.perf_counter()
    for _ in range(repeats):
        message.pack(codec, force_mavlink1=False)
    return (time.perf_counter() - start) / repeats * 1e6


def bind_sinks(base_port: int, count: int) -> list[socket.socket]:
    """Sockets bound on the ``count`` target ports from ``base_port`` that never read."""
    sinks = []
    for port in range(base_port, base_port + count):
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.bind(("127.0.0.1", port))
        sinks.append(sink)
    return sinks


async def measure(count: int, seconds: float, flying: bool, compiled: bool = True,
                  formation_streams: bool = False) -> tuple[float, float, int]:
    """(real-time factor, CPU s per simulated s, messages sent) for ``count`` vehicles;
    ``compiled=False`` steps the physics with the numpy reference instead of the kernel;
    ``formation_streams``: only the streams a formation asks for, set before the measurement."""
    shared = count > VEHICLES_PER_TARGET_PORT
    target_ports = -(-count // VEHICLES_PER_TARGET_PORT) if shared else count
    base = free_udp_port_block(target_ports + count)
    options = SwarmOptions(count=count, target_base_port=base, bind_base_port=base + target_ports,
                           params={"MIS_TAKEOFF_ALT": 1.0}, pack_datagrams=True,
                           vehicles_per_target_port=VEHICLES_PER_TARGET_PORT if shared else None)
    swarm = Swarm(options)
    swarm.fleet.compiled = compiled and swarm.fleet.compiled
    sinks = bind_sinks(base, target_ports)
    await swarm.start(run_clock=False)
    try:
        if formation_streams:
            intervals_us = formation_stream_intervals_us()
            for vehicle in swarm.vehicles:
                for link in vehicle.links:
                    for message_id, interval_us in intervals_us.items():
                        link.schedule.set_interval(message_id, interval_us, swarm.clock.now_us)
        if flying:
            for commander in swarm.fleet.commanders:
                commander.arm(swarm.sim_time_s, offboard_signal=False, landed=True)
                commander.command_mode(Px4Mode.AUTO_TAKEOFF)
            swarm.advance(1.5)
            assert (swarm.true_positions_enu()[:, 2] > 0.5).all(), "the fleet did not take off"
        swarm.advance(0.2)
        sent_before = sum(swarm.counters(i)["messages_sent"] for i in range(count))
        wall, cpu = time.perf_counter(), time.process_time()
        swarm.advance(seconds)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        sent = sum(swarm.counters(i)["messages_sent"] for i in range(count)) - sent_before
    finally:
        await swarm.stop()
        for sink in sinks:
            sink.close()
    return seconds / wall, cpu / seconds, sent


async def main() -> None:
    baseline = baseline_pack_us()
    print(f"baseline: pymavlink pack of one ATTITUDE = {baseline:.2f} µs; load average {os.getloadavg()[0]:.2f}")
    print(f"{'state':>6} {'vehicles':>8} {'real-time factor':>17} {'CPU/vehicle (ms per sim s)':>27} "
          f"{'msgs/sim s':>11} {'CPU per sim s (× baseline)':>27} {'numpy physics: real-time factor':>32}")
    for flying in (True, False):
        for count in FLEET_SIZES:
            seconds = SIMULATED_SECONDS[count]
            factor, cpu_per_s, sent = await measure(count, seconds, flying)
            per_vehicle_ms = cpu_per_s / count * 1000.0
            ratio = cpu_per_s * 1e6 / baseline
            reference = f"{(await measure(count, seconds, flying, compiled=False))[0]:.2f}" if flying else "-"
            print(f"{'flying' if flying else 'idle':>6} {count:>8} {factor:>17.2f} {per_vehicle_ms:>27.1f} "
                  f"{sent / seconds:>11.0f} {ratio:>27.0f} {reference:>32}")
    seconds = SIMULATED_SECONDS[LARGE_FLEET]
    factor, cpu_per_s, sent = await measure(LARGE_FLEET, seconds, flying=True, formation_streams=True)
    print(f"{'flying':>6} {LARGE_FLEET:>8} {factor:>17.2f} {cpu_per_s / LARGE_FLEET * 1000.0:>27.2f} "
          f"{sent / seconds:>11.0f} {cpu_per_s * 1e6 / baseline:>27.0f} {'-':>32}   "
          "(the formation's streams only)")


if __name__ == "__main__":
    asyncio.run(main())
