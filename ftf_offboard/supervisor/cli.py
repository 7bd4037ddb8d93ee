"""``ftf-offboard fly CONFIG.toml``: validate the config, fly it, land, report.

The config is validated before anything connects (one-line errors, exit code 2). Each run logs
into its own directory: ``--out DIR``, or a new time-stamped one under the config's
``mission.log_dir``. Exit codes: 0 flown and landed, 1 a failure or a vehicle that left the
formation, 2 bad input, 130 interrupted (after landing).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ftf_offboard import aio
from ftf_offboard.config import FlightConfig, load_config
from ftf_offboard.supervisor.flight import CLOCKS, Flight, FlightResult


def add_run_arguments(parser: argparse.ArgumentParser, clock_help: str) -> None:
    """The options every flying command shares: ``--out``, ``--clock`` and ``--quiet``."""
    parser.add_argument("--out", metavar="DIR", type=Path, default=None,
                        help="run directory for the logs (default: a new one under mission.log_dir)")
    parser.add_argument("--clock", choices=CLOCKS, default="wall", help=clock_help)
    parser.add_argument("--quiet", action="store_true", help="no live status display")


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare ``fly``'s arguments."""
    parser.add_argument("config", metavar="CONFIG.toml", help="flight config (see docs/config.md)")
    add_run_arguments(parser, "wall: real vehicles (default); vehicle: follow the vehicles' own time "
                              "(the built-in simulator in lockstep or faster than real time)")


def new_run_dir(log_dir: Path, prefix: str = "") -> Path:
    """A fresh time-stamped directory name under ``log_dir`` (not created)."""
    stamp = prefix + time.strftime("%Y%m%d-%H%M%S")
    candidate = log_dir / stamp
    suffix = 1
    while candidate.exists():
        suffix += 1
        candidate = log_dir / f"{stamp}-{suffix}"
    return candidate


def fly(config: FlightConfig, run_dir: Path, clock: str, show_status: bool = True) -> FlightResult:
    """Fly ``config`` with logs in ``run_dir``; blocks until every vehicle is down."""
    return aio.run(Flight(config, run_dir, clock, sys.stderr, show_status).run())


def report(result: FlightResult) -> str:
    """The few lines printed at the end of a flight."""
    summary = result.summary
    outcome, failure = str(summary.get("outcome")), summary.get("failure")
    lines = [f"outcome: {outcome}" + (f" (failure: {failure})" if failure and failure not in outcome else "")]
    for name, vehicle in summary["vehicles"].items():
        lines.append(f"  {name}: {vehicle['role']} {vehicle['reason']}".rstrip())
    overall = summary.get("results", {}).get("overall")
    if overall:
        converged = overall.get("convergence_time_s@0.05m")
        lines.append(f"formation error: steady {overall['steady_state_error_m']:.4f} m, "
                     f"below 5 cm after {'never' if converged is None else f'{converged:.2f} s'}")
    lines.append(f"logs: {result.run_dir}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Validate, fly, print the report; return the exit code."""
    config = load_config(args.config)
    run_dir = args.out if args.out is not None else new_run_dir(config.log_dir)
    result = fly(config, run_dir, args.clock, not args.quiet)
    print(report(result))
    return result.exit_code
