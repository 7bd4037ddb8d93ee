"""End to end in lockstep: an n-vehicle grid formation (ring graph, one pin, one port per 200 vehicles)
flown by ``ftf-offboard fly --clock vehicle`` on ``ftf-offboard sim --lockstep``, timed.

Two processes on one machine, as a CI job would run them: the simulator (``--vehicles-per-target-port 200``:
the vehicles send to the supervisor's ``udpin`` ports by 200, as PX4 instances beyond 10 share one) and
the supervisor. Real-time factor = vehicle seconds flown (the last ``time_s`` of
``controller.csv``, from arming to landed) / wall seconds of the ``fly`` process. The baseline,
measured in the same process, is one pymavlink decode of a LOCAL_POSITION_NED frame (as in
``benchmarks/supervisor.py``): the table prints the wall time in those units too.

The leader holds over the grid's centre, so each vehicle climbs to and holds the slot above its start:
the cost of flying the fleet, not of a manoeuvre (slots far from the starts had pairs pass closer
than the 1 m separation limit, which landed the flight early).

``--telemetry-streams all needed`` flies the grid once per setting of ``[control] telemetry_streams``
(PX4's default streams as they are, or only those the formation reads), one after the other, and
prints the ratio of each to the first.

Run: ``PYTHONPATH=. python3 benchmarks/e2e_grid.py [--count 100] [--columns 10] [--duration 20]
[--telemetry-streams all needed]``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from ftf_offboard.ports import free_udp_port_block  # noqa: E402

SPACING_M = 3.0


def baseline_decode_s(repeats: int = 20000) -> float:
    """Cost of one pymavlink parse of one LOCAL_POSITION_NED frame, seconds."""
    codec = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = bytes(codec.local_position_ned_encode(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(codec))
    parser = mavlink2.MAVLink(None)
    start = time.perf_counter()
    for _ in range(repeats):
        parser.parse_buffer(frame)
    return (time.perf_counter() - start) / repeats


SPEED_OUTSIDE_LOCKSTEP = 1.0
"""How much faster than real time the simulator runs while nothing streams (connecting, landing).
At 4, a 100-vehicle fleet's pre-flight telemetry (4 × 263 messages per vehicle and second, more
than ``fly`` reads) overflowed fly's 4 MiB receive buffer (RcvbufErrors) in 2 of 4 flights on
2026-12-23, and the link-quality policy rightly refused to fly vehicles losing 55–71 % of their
frames."""

VEHICLES_PER_PORT = 200
"""Vehicles sharing one supervisor port (system ids are one byte): the simulator's
``--vehicles-per-target-port``."""


def write_config(directory: Path, port: int, count: int, columns: int, duration_s: float, inner_loop: str,
                 vehicles_per_port: int = VEHICLES_PER_PORT, telemetry_streams: str = "all") -> Path:
    """The grid's flight config: vehicle i on ``udpin://127.0.0.1:port + i // vehicles_per_port``,
    told apart by system id ``i % vehicles_per_port + 1``; ``[control] telemetry_streams`` as given."""
    vehicles = "\n".join(f'[[vehicles]]\nname = "v{i + 1}"\nurl = "udpin://127.0.0.1:{port + i // vehicles_per_port}"\n'
                         f'system_id = {i % vehicles_per_port + 1}\n' for i in range(count))
    gains = ('kp = 2.0\nkd = 2.0\n\n[control.inner_loop]\npreset = "px4"\n' if inner_loop == "px4"
             else 'kp = 3.5\nkd = 4.5\n\n[control.inner_loop]\npreset = "ideal"\n')
    extent = SPACING_M * max(columns, math.ceil(count / columns)) + 20.0
    config = directory / "grid.toml"
    config.write_text(f"""[mission]
takeoff_altitude_m = 1.0
duration_s = {duration_s}

[origin]
lat_deg = 47.397742
lon_deg = 8.545594
alt_m = 488.0

{vehicles}
[formation]
shape = "grid"
spacing_m = {SPACING_M}
columns = {columns}

[formation.graph]
topology = "ring"
pins = {{ v1 = 1.0 }}

[leader]
kind = "hold"
position = [{SPACING_M * (columns - 1) / 2}, {SPACING_M * (math.ceil(count / columns) - 1) / 2}, 3.0]

[control]
scheme = "fixed_time"
rate_hz = 50.0
telemetry_streams = "{telemetry_streams}"

[control.gains]
{gains}
[safety]
geofence_min_m = [{-extent}, {-extent}, -1.0]
geofence_max_m = [{extent}, {extent}, 15.0]
min_altitude_m = 0.3
max_tilt_deg = 60.0
max_speed_mps = 12.0

[failsafe]
telemetry_timeout_s = 0.5
on_disconnect = "land"
""")
    return config


def initial_positions(count: int, columns: int) -> str:
    """The vehicles start on the grid's own points (row-major), on the ground."""
    return ";".join(f"{SPACING_M * (i % columns)},{SPACING_M * (i // columns)},0" for i in range(count))


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a running process has used so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@dataclass
class GridFlight:
    """What one grid flight measured."""

    flown_s: float
    """Vehicle seconds flown (``controller.csv``, arming to landed)."""
    wall_s: float
    """Wall seconds of the ``fly`` process."""
    sim_cpu_s: float
    """CPU seconds of the simulator meanwhile."""
    fly_cpu_s: float
    """CPU seconds of ``fly`` (start-up included)."""
    exit_code: int
    tick_cost_ms: dict[str, dict[str, float]]
    """``run.json``'s per-phase tick costs."""
    outcome: str
    """``run.json``'s outcome; when ``fly`` did not exit 0, also its vehicles' final roles and
    its first events other than phases and disarms."""


def fly(count: int, columns: int, duration_s: float, inner_loop: str, telemetry_streams: str = "all") -> GridFlight:
    """Fly the grid once: the simulator in lockstep, ``fly --clock vehicle`` against it."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    with tempfile.TemporaryDirectory(prefix="ftf-e2e-grid-") as tmp:
        directory = Path(tmp)
        ports = math.ceil(count / VEHICLES_PER_PORT)
        port = free_udp_port_block(ports)
        bind = free_udp_port_block(count, avoid=list(range(port, port + ports)))
        config = write_config(directory, port, count, columns, duration_s, inner_loop,
                              telemetry_streams=telemetry_streams)
        sim = subprocess.Popen(
            [sys.executable, "-m", "ftf_offboard.cli", "sim", "--count", str(count), "--target-base-port", str(port),
             "--vehicles-per-target-port", str(VEHICLES_PER_PORT), "--gcs-port", "0", "--bind-base-port", str(bind),
             "--lockstep", "--speed", f"{SPEED_OUTSIDE_LOCKSTEP:g}", "--pack-datagrams",
             f"--initial-positions={initial_positions(count, columns)}", "--inner-loop", inner_loop],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        try:
            ready = sim.stdout.readline()  # type: ignore[union-attr]
            if not ready.startswith("ready:"):
                raise RuntimeError(f"simulator did not start: {ready} {sim.stderr.read()}")  # type: ignore[union-attr]
            run_dir = directory / "run"
            sim_cpu = _cpu_s(sim.pid)
            fly_cpu = resource.getrusage(resource.RUSAGE_CHILDREN)
            start = time.perf_counter()
            flight = subprocess.run([sys.executable, "-m", "ftf_offboard.cli", "fly", str(config), "--clock", "vehicle",
                                     "--out", str(run_dir), "--quiet"], env=env, capture_output=True, text=True, check=False,
                                    timeout=1800)
            wall_s = time.perf_counter() - start
            sim_cpu = _cpu_s(sim.pid) - sim_cpu
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            fly_cpu_s = after.ru_utime + after.ru_stime - fly_cpu.ru_utime - fly_cpu.ru_stime
        finally:
            sim.terminate()
            sim.wait(30)
        if flight.returncode != 0:
            print(flight.stderr[-2000:], file=sys.stderr)
        with (run_dir / "controller.csv").open() as handle:
            times = [float(row["time_s"]) for row in csv.DictReader(handle)]
        flown_s = max(times) - min(times) if times else 0.0
        summary = json.loads((run_dir / "run.json").read_text())
        outcome = str(summary.get("outcome"))
        if flight.returncode != 0:
            roles = Counter(f"{v.get('role')} ({v.get('reason')})" for v in summary.get("vehicles", {}).values())
            unusual = [e for e in summary.get("events", []) if " phase " not in e and "disarmed" not in e]
            outcome += f"; final roles {dict(roles)}; first events: {' | '.join(unusual[:3])}"
    return GridFlight(flown_s, wall_s, sim_cpu, fly_cpu_s, flight.returncode, summary.get("tick_cost_ms", {}), outcome)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=100)
    parser.add_argument("--columns", type=int, default=10)
    parser.add_argument("--duration", type=float, default=20.0, help="mission duration_s (formation phase)")
    parser.add_argument("--inner-loop", choices=("px4", "paper"), default="px4")
    parser.add_argument("--telemetry-streams", nargs="+", choices=("all", "needed"), default=["all"],
                        help="fly once per [control] telemetry_streams value; ratios against the first")
    args = parser.parse_args()
    baseline = baseline_decode_s()
    print(f"baseline: one pymavlink decode of LOCAL_POSITION_NED = {baseline * 1e6:.2f} µs; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'vehicles':>8} {'inner loop':>10} {'streams':>8} {'vehicle s (csv)':>16} {'wall s':>8} "
          f"{'real-time factor':>17} {'sim CPU s':>10} {'fly CPU s':>10} {'wall per vehicle s (× baseline)':>32} "
          f"{'fly exit':>8} {'factor ÷ first':>15}")
    first_factor = None
    for streams in args.telemetry_streams:
        result = fly(args.count, args.columns, args.duration, args.inner_loop, streams)
        factor = result.flown_s / result.wall_s
        first_factor = first_factor or factor
        print(f"{args.count:>8} {args.inner_loop:>10} {streams:>8} {result.flown_s:>16.1f} {result.wall_s:>8.1f} "
              f"{factor:>17.2f} {result.sim_cpu_s:>10.1f} {result.fly_cpu_s:>10.1f} "
              f"{result.wall_s / result.flown_s / baseline:>32.0f} {result.exit_code:>8} {factor / first_factor:>15.2f}")
        print(f"outcome: {result.outcome}; load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
