"""End to end in lockstep: the grid formation of ``benchmarks/e2e_grid.py`` flown by one ``fly``
process, then by 2, 4 … ``ftf-offboard agent`` shards over a real mosquitto, timed.

Each run is the simulator (``--lockstep --pack-datagrams``, the vehicles of process k sending to
port base + k: ``--vehicles-per-target-port`` = vehicles per process), mosquitto (shards only),
and the flying processes: ``fly`` on all vehicles (without slot assignment, as the agents: each
vehicle starts under its configured slot), or each shard ``agent --vehicle …`` on a
contiguous block of them (on the ring graph two shards meet on two edges, four on four). The
real-time factor = vehicle seconds flown (the longest ``controller.csv`` span, arming to landed)
/ wall seconds from the first flying process's start to the last one's exit.

Run: ``PYTHONPATH=. python3 benchmarks/e2e_shards.py [--count 100] [--columns 10] [--shards 1 2 4]``
(1 means ``fly``); mosquitto must be installed (``apt-get install mosquitto``).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import resource
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from e2e_grid import SPACING_M, _cpu_s, write_config  # noqa: E402

from ftf_offboard.ports import free_tcp_port, free_udp_port_block  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def initial_positions(count: int, columns: int) -> str:
    """Each vehicle starts on the ground under its configured slot: the grid's rows run along −y
    (:func:`ftf_offboard.formation.grid_offsets`). ``e2e_grid.py`` starts them mirrored and lets
    ``fly`` assign the slots; agents fly the configured slots (they do not assign them), so here
    neither does ``fly``."""
    rows = math.ceil(count / columns)
    return ";".join(f"{SPACING_M * (i % columns)},{SPACING_M * (rows - 1 - i // columns)},0" for i in range(count))


@dataclass
class ShardedFlight:
    """What one flight of the grid measured."""

    processes: int
    flown_s: float
    wall_s: float
    sim_cpu_s: float
    flying_cpu_s: float
    """CPU seconds of the flying processes together (start-up included)."""
    exit_codes: list[int]


def _start_mosquitto(directory: Path) -> tuple[subprocess.Popen[bytes], int]:
    binary = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
    port = free_tcp_port()
    config = directory / "mosquitto.conf"
    config.write_text(("user root\n" if os.geteuid() == 0 else "")
                      + f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\nset_tcp_nodelay true\n")
    broker = subprocess.Popen([binary, "-c", str(config)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return broker, port
        except OSError:
            time.sleep(0.05)
    broker.terminate()
    raise RuntimeError("mosquitto did not listen")


def fly(count: int, columns: int, duration_s: float, processes: int, broker_port: int, directory: Path) -> ShardedFlight:
    """Fly the grid once with ``processes`` flying processes (1: ``fly``; more: agent shards)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    per_process = math.ceil(count / processes)
    ports = math.ceil(count / per_process)
    port = free_udp_port_block(ports)
    bind = free_udp_port_block(count, avoid=list(range(port, port + ports)))
    run_root = directory / f"{processes}"
    run_root.mkdir()
    config = write_config(run_root, port, count, columns, duration_s, "px4", vehicles_per_port=per_process)
    config.write_text(config.read_text().replace('shape = "grid"\n', 'shape = "grid"\nassign_slots = false\n', 1))
    if processes > 1:
        config.write_text(config.read_text() + f'\n[mqtt]\nbroker = "mqtt://127.0.0.1:{broker_port}"\n'
                                               f'fleet = "grid-{processes}"\n')
    cli = [sys.executable, "-m", "ftf_offboard.cli"]
    sim = subprocess.Popen(
        [*cli, "sim", "--count", str(count), "--target-base-port", str(port), "--vehicles-per-target-port",
         str(per_process), "--gcs-port", "0", "--bind-base-port", str(bind), "--lockstep", "--speed", "4",
         "--pack-datagrams", f"--initial-positions={initial_positions(count, columns)}", "--inner-loop", "px4"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    flying: list[subprocess.Popen[str]] = []
    try:
        ready = sim.stdout.readline()  # type: ignore[union-attr]
        if not ready.startswith("ready:"):
            raise RuntimeError(f"simulator did not start: {ready} {sim.stderr.read()}")  # type: ignore[union-attr]
        sim_cpu = _cpu_s(sim.pid)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        common = [str(config), "--clock", "vehicle", "--quiet"]
        if processes == 1:
            flying.append(subprocess.Popen([*cli, "fly", *common, "--out", str(run_root / "run0")], env=env,
                                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        else:
            for k in range(processes):
                names = [f"v{i + 1}" for i in range(k * per_process, min(count, (k + 1) * per_process))]
                vehicles = [argument for name in names for argument in ("--vehicle", name)]
                flying.append(subprocess.Popen([*cli, "agent", *common, *vehicles, "--out", str(run_root / f"run{k}")],
                                               env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        errors = [child.communicate(timeout=1800)[1] for child in flying]
        wall_s = time.perf_counter() - start
        sim_cpu = _cpu_s(sim.pid) - sim_cpu
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    finally:
        for child in flying:
            if child.poll() is None:
                child.terminate()
                child.wait(30)
        sim.terminate()
        sim.wait(30)
    codes = [child.returncode for child in flying]
    for code, error in zip(codes, errors):
        if code != 0:
            print(error[-2000:], file=sys.stderr)
    spans = []
    for k in range(len(flying)):
        with (run_root / f"run{k}" / "controller.csv").open() as handle:
            times = [float(row["time_s"]) for row in csv.DictReader(handle)]
        spans.append(max(times) - min(times) if times else 0.0)
    flying_cpu_s = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return ShardedFlight(len(flying), max(spans), wall_s, sim_cpu, flying_cpu_s, codes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=100)
    parser.add_argument("--columns", type=int, default=10)
    parser.add_argument("--duration", type=float, default=20.0, help="mission duration_s (formation phase)")
    parser.add_argument("--shards", type=int, nargs="+", default=[1, 2, 4], help="flying processes per run (1: fly)")
    args = parser.parse_args()
    print(f"{'processes':>9} {'vehicles':>8} {'vehicle s':>10} {'wall s':>8} {'real-time factor':>17} "
          f"{'sim CPU s':>10} {'flying CPU s':>13} {'load before':>12} {'exit codes':>12}")
    with tempfile.TemporaryDirectory(prefix="ftf-e2e-shards-") as tmp:
        directory = Path(tmp)
        broker, broker_port = _start_mosquitto(directory)
        try:
            for processes in args.shards:
                load = os.getloadavg()[0]
                result = fly(args.count, args.columns, args.duration, processes, broker_port, directory)
                print(f"{result.processes:>9} {args.count:>8} {result.flown_s:>10.1f} {result.wall_s:>8.1f} "
                      f"{result.flown_s / result.wall_s:>17.2f} {result.sim_cpu_s:>10.1f} {result.flying_cpu_s:>13.1f} "
                      f"{load:>12.2f} {','.join(map(str, result.exit_codes)):>12}", flush=True)
        finally:
            broker.terminate()
            broker.wait(10)
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
