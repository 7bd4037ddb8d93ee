"""Real-time factor and CPU per vehicle of the built-in simulator for 1, 3, 10 and 100 vehicles.

What is measured is the simulator's own cost with no client, for vehicles **flying** (armed,
taken off, holding position: the attitude loop and the position loop at work) and, for
comparison, **idle** on the ground (disarmed: the physics is skipped while every vehicle rests):
physics and the attitude loop at 1 kHz for the whole fleet (one numpy step), the 100 Hz outer
loop (commanders, navigators, position loop) and every vehicle's PX4-default telemetry
(~240 messages/s each, packed and sent with ``sendto`` to a closed loopback port), stepped back
to back through ``Swarm.advance`` without waiting. Real-time factor = simulated seconds per wall second (> 1:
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
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from ftf_offboard.mavlink.px4 import Px4Mode  # noqa: E402
from ftf_offboard.ports import free_udp_port_block  # noqa: E402
from ftf_offboard.sim import Swarm, SwarmOptions  # noqa: E402

FLEET_SIZES = (1, 3, 10, 100)
SIMULATED_SECONDS = {1: 3.0, 3: 3.0, 10: 2.0, 100: 1.0}


def baseline_pack_us(repeats: int = 20000) -> float:
    """Microseconds to pack one ATTITUDE message with pymavlink (the baseline unit)."""
    codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    message = mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    start = time.perf_counter()
    for _ in range(repeats):
        message.pack(codec, force_mavlink1=False)
    return (time.perf_counter() - start) / repeats * 1e6


async def measure(count: int, seconds: float, flying: bool, compiled: bool = True) -> tuple[float, float, int]:
    """(real-time factor, CPU s per simulated s, messages sent) for ``count`` vehicles;
    ``compiled=False`` steps the physics with the numpy reference instead of the kernel."""
    base = free_udp_port_block(2 * count)
    options = SwarmOptions(count=count, target_base_port=base, bind_base_port=base + count,
                           params={"MIS_TAKEOFF_ALT": 1.0}, pack_datagrams=True)
    swarm = Swarm(options)
    swarm.fleet.compiled = compiled and swarm.fleet.compiled
    await swarm.start(run_clock=False)
    try:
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
    return seconds / wall, cpu / seconds, sent


async def main() -> None:
    baseline = baseline_pack_us()
    print(f"baseline: pymavlink pack of one ATTITUDE = {baseline:.2f} µs")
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


if __name__ == "__main__":
    asyncio.run(main())
