"""``ftf-offboard demo``: the paper's Section 4 flown over real MAVLink, beside the pure simulation.

1. Starts the built-in simulator as a child process (``python -m ftf_offboard.cli sim``) with
   3 vehicles at the paper's initial positions (39), on free UDP ports of 127.0.0.1, in lockstep
   with the control period (``--realtime``: real time instead), flying the paper's inner loop
   (``--inner-loop paper``: observer (24) + law (27), the inner loop the pure simulation
   assumes; the simulator's default ``px4`` would compare PX4's inner loop with the paper's).
   It is stopped at the end, whatever happens.
2. Flies the embedded config ``ftf_offboard/data/section4.toml`` (path graph, triangle (37),
   circular leader (38), the paper's gains, the simulator's disturbances) with the supervisor:
   connect, OFFBOARD, arm, take off, formation, land, disarmed.
3. Runs :func:`~ftf_offboard.paper.closed_loop.simulate_closed_loop` from the state the
   vehicles were in when the formation phase began (positions, velocities, ψ_d), with the same
   control period, gains, limits, yaw, physics step and formation duration, so both columns of
   the summary answer the same question.
4. Prints the summary (convergence time and steady-state formation error, per vehicle and
   overall, both runs) and draws the figures into the run directory.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.resources
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from ftf_offboard.config import FlightConfig, load_config, with_duration
from ftf_offboard.errors import UsageError
from ftf_offboard.frames import PX4_SITL_HOME, GeodeticOrigin
from ftf_offboard.mavlink.connection import parse_connection_url
from ftf_offboard.metrics import convergence_time
from ftf_offboard.ports import GCS_PORT, LOOPBACK, free_udp_port_block

HOST = LOOPBACK
PHYSICS_RATE_HZ = 1000
"""The simulator's physics and attitude-loop rate; the pure simulation uses the same step."""
SPEED_OUTSIDE_LOCKSTEP = 4.0
"""In lockstep, while no vehicle streams (connecting, landing) the simulator runs this many times
faster than real time; the supervisor's vehicle clock follows it, so nothing changes but the wait."""
SIM_READY_TIMEOUT_S = 30.0
SIM_STOP_TIMEOUT_S = 5.0
THRESHOLDS_M = (5e-2, 1e-2)
"""Formation-error thresholds of the summary's convergence times, metres."""
STEADY_STATE_WINDOW_S = 5.0
DEMO_DURATION_S = 25.0
"""Formation flight time of the demo, s: the formation settles below 1 cm in about 8 s, the
steady state is measured over the last 5 s, and a shorter flight keeps the demo to ~2 minutes
on a small machine (the embedded config itself flies 40 s under ``fly``)."""


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare ``demo``'s arguments."""
    parser.add_argument("--out", metavar="DIR", type=Path, default=None,
                        help="run directory (default: runs/demo-<time>)")
    parser.add_argument("--realtime", action="store_true",
                        help="fly in real time on the wall clock instead of the simulator's lockstep")
    parser.add_argument("--port-base", type=int, default=None, metavar="PORT",
                        help="use UDP ports PORT..PORT+5 on 127.0.0.1 (default: free ones found at start)")
    parser.add_argument("--gcs-port", type=int, default=GCS_PORT, metavar="PORT",
                        help=f"the simulator streams each vehicle's ground-station link to this port, as PX4 "
                             f"SITL does (default {GCS_PORT}: QGroundControl shows the demo; 0: off)")
    parser.add_argument("--duration", type=float, default=DEMO_DURATION_S, metavar="S",
                        help=f"formation flight time, s (default {DEMO_DURATION_S:g})")


def embedded_config() -> FlightConfig:
    """The Section 4 config shipped in the package (``ftf_offboard/data/section4.toml``)."""
    resource = importlib.resources.files("ftf_offboard") / "data" / "section4.toml"
    with importlib.resources.as_file(resource) as path:
        return load_config(path, probe_ports=False)


def config_for_ports(config: FlightConfig, target_base_port: int, origin: GeodeticOrigin,
                     duration_s: float) -> FlightConfig:
    """``config`` with vehicle i on ``udpin://127.0.0.1:target_base_port+i``, ``origin``, and a
    formation flight of ``duration_s`` (the leader at rest from then on)."""
    vehicles = tuple(
        dataclasses.replace(v, url=f"udpin://{HOST}:{target_base_port + i}",
                            connection=parse_connection_url(f"udpin://{HOST}:{target_base_port + i}"))
        for i, v in enumerate(config.vehicles))
    return dataclasses.replace(with_duration(config, duration_s), vehicles=vehicles, origin=origin)


_PR_SET_PDEATHSIG = 1
"""Linux prctl option: signal to receive when the parent process dies."""


def _stop_with_parent() -> None:
    """In the child, before exec: on Linux ask for SIGTERM when the demo dies, even by SIGKILL,
    so the simulator never outlives it. Elsewhere the context manager alone stops it."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


class SimulatorProcess:
    """The built-in simulator as a child process, stopped on exit whatever happens.

    It runs in its own session, so a Ctrl-C at the terminal reaches only the supervisor, which
    then lands the vehicles before the simulator is stopped; on Linux it also receives SIGTERM
    if the demo itself dies.
    """

    def __init__(self, argv: list[str]) -> None:
        self.argv = argv
        self.process: subprocess.Popen[str] | None = None
        self._stderr_tail: list[str] = []

    def __enter__(self) -> SimulatorProcess:
        self.process = subprocess.Popen(  # noqa: S603 - our own interpreter and module
            self.argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
            preexec_fn=_stop_with_parent)
        threading.Thread(target=self._drain_stderr, daemon=True).start()
        ready = self._wait_ready()
        if ready is None:
            self.stop()
            detail = self._stderr_tail[-1] if self._stderr_tail else "no output"
            raise UsageError(f"the built-in simulator did not start within {SIM_READY_TIMEOUT_S:g} s: {detail}")
        print(f"simulator {ready}", flush=True)
        return self

    def _drain_stderr(self) -> None:
        assert self.process is not None and self.process.stderr is not None
        for line in self.process.stderr:
            self._stderr_tail = (self._stderr_tail + [line.strip()])[-20:]

    def _wait_ready(self) -> str | None:
        assert self.process is not None and self.process.stdout is not None
        result: list[str] = []

        def read() -> None:
            assert self.process is not None and self.process.stdout is not None
            for line in self.process.stdout:
                if line.startswith("ready:"):
                    result.append(line.strip())
                    return

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        reader.join(SIM_READY_TIMEOUT_S)
        return result[0] if result else None

    def stop(self) -> None:
        """SIGTERM the simulator's process group; SIGKILL if it is still there after 5 s."""
        process = self.process
        if process is None or process.poll() is not None:
            return
        try:
            os.killpg(process.pid, signal.SIGTERM)
            process.wait(SIM_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
        except ProcessLookupError:
            pass

    def __exit__(self, *exc: object) -> None:
        self.stop()


def simulator_argv(count: int, target_base_port: int, bind_base_port: int, positions: np.ndarray,
                   home: GeodeticOrigin, lockstep_period_s: float | None, gcs_port: int = GCS_PORT) -> list[str]:
    """The command line of the built-in simulator for this demo: the paper's inner loop (24) + (27),
    since the demo compares the MAVLink flight with the pure simulation of the paper's model."""
    triples = ";".join(",".join(f"{v:g}" for v in p) for p in positions)
    argv = [sys.executable, "-m", "ftf_offboard.cli", "sim", "--count", str(count), "--host", HOST,
            "--target-base-port", str(target_base_port), "--bind-base-port", str(bind_base_port),
            f"--initial-positions={triples}", f"--home={home.lat_deg},{home.lon_deg},{home.alt_m}",
            "--physics-rate", str(PHYSICS_RATE_HZ), "--inner-loop", "paper", "--gcs-port", str(gcs_port)]
    if lockstep_period_s is not None:
        argv += ["--lockstep", "--lockstep-period", f"{lockstep_period_s:g}", "--speed", f"{SPEED_OUTSIDE_LOCKSTEP:g}"]
    return argv


def pure_simulation(config: FlightConfig, summary: dict[str, Any], limits: Any,
                    yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The pure simulation from the flight's formation-start state, each vehicle on the slot it
    was assigned: (times, (K, n) ‖e_i‖)."""
    from ftf_offboard.paper.closed_loop import simulate_closed_loop

    start = summary.get("formation_start_state")
    results = summary.get("results") or {}
    if not start or "formation_time_s" not in results:
        return None
    duration = float(results["formation_time_s"])
    period = 1.0 / config.control_rate_hz
    marks: list[int] = []

    def progress(fraction: float) -> None:
        percent = int(round(fraction * 100))
        if percent not in marks:
            marks.append(percent)
            print(f"pure simulation: {percent} %", flush=True)

    assigned = (summary.get("slot_assignment") or {}).get("offsets_enu_m")
    offsets = np.array([assigned[name] for name in config.names]) if assigned else config.offsets
    result = simulate_closed_loop(
        np.array(start["positions_enu_m"]), config.graph, offsets, config.leader, config.gains, limits,
        duration_s=duration, dt_s=1.0 / PHYSICS_RATE_HZ, control_period_s=period, yaw=yaw,
        scheme=config.scheme, initial_velocities=np.array(start["velocities_enu_mps"]),
        record_every=int(round(period * PHYSICS_RATE_HZ)), progress=progress)
    return result.times, result.error_norms


def _metrics(times: np.ndarray, norms: np.ndarray) -> dict[str, Any]:
    """Convergence times and steady-state error of one vehicle's (or the max) ‖e‖ series."""
    window = times >= times[-1] - STEADY_STATE_WINDOW_S
    out: dict[str, Any] = {f"convergence_time_s@{t:g}m": convergence_time(times, norms, t) for t in THRESHOLDS_M}
    out["steady_state_error_m"] = float(np.mean(norms[window]))
    return out


def _seconds(value: float | None) -> str:
    return "never" if value is None else f"{value:.2f} s"


def summary_table(names: list[str], flight: dict[str, Any], reference: dict[str, Any]) -> str:
    """The demo's table: one row per vehicle and one overall, MAVLink flight beside pure simulation."""
    header = (f"{'':<9} | {'converged < 5 cm':^25} | {'converged < 1 cm':^25} | {'steady-state ‖e‖ (last 5 s)':^31}\n"
              f"{'vehicle':<9} | {'MAVLink':>11} {'pure sim':>11}  | {'MAVLink':>11} {'pure sim':>11}  | "
              f"{'MAVLink':>14} {'pure sim':>14}")
    lines = [header, "-" * len(header.splitlines()[1])]
    for key in [*names, "overall"]:
        f, r = flight.get(key, {}), reference.get(key, {})
        lines.append(
            f"{key:<9} | {_seconds(f.get('convergence_time_s@0.05m')):>11} {_seconds(r.get('convergence_time_s@0.05m')):>11}  | "
            f"{_seconds(f.get('convergence_time_s@0.01m')):>11} {_seconds(r.get('convergence_time_s@0.01m')):>11}  | "
            f"{f.get('steady_state_error_m', float('nan')):>12.2e} m {r.get('steady_state_error_m', float('nan')):>12.2e} m")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Start the simulator, fly, compare, plot; return the flight's exit code."""
    from ftf_offboard.paper import PAPER_INITIAL_POSITIONS_M
    from ftf_offboard.plot import plot_run
    from ftf_offboard.supervisor.cli import fly, new_run_dir, report
    from ftf_offboard.supervisor.flight import fleet_limits

    if not 0 <= args.gcs_port <= 65535:
        raise UsageError(f"--gcs-port: expected a UDP port 1-65535, or 0 for none, got {args.gcs_port}")
    if not args.duration > 0:
        raise UsageError(f"--duration: expected seconds > 0, got {args.duration:g}")
    base_config = embedded_config()
    count = len(base_config.vehicles)
    if args.port_base is not None:
        if not 1024 <= args.port_base <= 65535 - 2 * count:
            raise UsageError(f"--port-base: expected a port from 1024 to {65535 - 2 * count}, got {args.port_base}")
        target_port, bind_port = args.port_base, args.port_base + count
    else:
        target_port = free_udp_port_block(count)
        bind_port = free_udp_port_block(count, avoid=range(target_port, target_port + count))
    home = PX4_SITL_HOME
    config = config_for_ports(base_config, target_port, home, args.duration)
    run_dir = args.out if args.out is not None else new_run_dir(Path("runs"), prefix="demo-")
    period = 1.0 / config.control_rate_hz
    argv = simulator_argv(count, target_port, bind_port, PAPER_INITIAL_POSITIONS_M, home,
                          None if args.realtime else period, args.gcs_port)
    print(f"demo: the paper's Section 4, {count} vehicles over MAVLink on {HOST}:{target_port}-"
          f"{target_port + count - 1}, {'real time' if args.realtime else 'lockstep'}; logs in {run_dir}", flush=True)
    started = time.monotonic()
    with SimulatorProcess(argv):
        result = fly(config, run_dir, "wall" if args.realtime else "vehicle")
    print(report(result), flush=True)
    print(f"flight: {time.monotonic() - started:.0f} s wall", flush=True)
    names = list(config.names)
    results = result.summary.get("results") or {}
    flown = {**results.get("vehicles", {}), "overall": results.get("overall", {})}
    limits = fleet_limits(config)
    yaw = np.array(result.summary.get("formation_yaw_rad", [config.yaw.yaw_rad] * count))
    reference_series = pure_simulation(config, result.summary, limits, yaw)
    reference: dict[str, Any] = {}
    if reference_series is not None:
        times, norms = reference_series
        reference = {name: _metrics(times, norms[:, i]) for i, name in enumerate(names)}
        reference["overall"] = _metrics(times, norms.max(axis=1))
        np.savetxt(run_dir / "reference.csv", np.column_stack([times, norms.max(axis=1)]), delimiter=",",
                   header="time_since_formation_start_s,max_formation_error_m", comments="", fmt="%.6g")
    print()
    print("formation phase: MAVLink flight (built-in simulator) vs pure simulation from the same start")
    print(summary_table(names, flown, reference))
    (run_dir / "demo.json").write_text(json.dumps({"flight": flown, "pure_simulation": reference}, indent=2) + "\n")
    try:
        figures = plot_run(run_dir)
    except UsageError as error:  # a flight that never reached the formation: its exit code says why
        print(f"demo: no figures: {error}", file=sys.stderr)
        figures = []
    for path in figures:
        print(f"figure: {path}")
    return result.exit_code
