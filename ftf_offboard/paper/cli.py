"""``ftf-offboard paper --out DIR``: reproduce Section 4 of the paper, figures and results.

Writes fig2_trajectories.png … fig7_convergence.png, fig8_formation_error.png, fig9_observer.png,
results.json and results.md into DIR; progress goes to stderr, a summary to stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from ftf_offboard.errors import UsageError
from ftf_offboard.laws import SCHEMES
from ftf_offboard.paper.scenario import PaperSetup, run_paper

_DEFAULTS = PaperSetup()


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the arguments of ``ftf-offboard paper``."""
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="directory for figures, results.json and results.md (created)")
    parser.add_argument("--dt", type=float, default=_DEFAULTS.dt_s, metavar="SECONDS",
                        help=f"fixed integration step of the closed loop (default {_DEFAULTS.dt_s:g})")
    parser.add_argument("--duration", type=float, default=_DEFAULTS.duration_s,
                        metavar="SECONDS",
                        help=f"simulated time of the closed loop (default {_DEFAULTS.duration_s:g})")
    parser.add_argument("--scheme", default=_DEFAULTS.scheme,
                        help=f"position law of the closed loop: {', '.join(SCHEMES)} "
                             f"(default {_DEFAULTS.scheme})")
    parser.add_argument("--sweep-points", type=int, default=len(_DEFAULTS.sweep_initial_sums_m),
                        metavar="N", help="values of X(0), log-spaced 1..1e4 m, for Figure 7 "
                                          f"(default {len(_DEFAULTS.sweep_initial_sums_m)})")
    parser.add_argument("--sweep-dt", type=float, default=_DEFAULTS.sweep_dt_s,
                        metavar="SECONDS",
                        help=f"step of the Figure 7 double integrators (default {_DEFAULTS.sweep_dt_s:g})")
    parser.add_argument("--sweep-duration", type=float, default=_DEFAULTS.sweep_duration_s,
                        metavar="SECONDS",
                        help="longest simulated time of each Figure 7 run "
                             f"(default {_DEFAULTS.sweep_duration_s:g})")
    parser.add_argument("--step-study", action="store_true",
                        help="also fly the closed loop at twice --dt and report both error floors")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _positive(name: str, value: float) -> float:
    """``value`` if finite and > 0, else a UsageError naming the argument."""
    if not (math.isfinite(value) and value > 0.0):
        raise UsageError(f"{name} must be a number > 0, got {value:g}")
    return value


def setup_from_args(args: argparse.Namespace) -> PaperSetup:
    """The :class:`PaperSetup` the arguments describe; UsageError naming a bad argument."""
    dt = _positive("--dt", args.dt)
    duration = _positive("--duration", args.duration)
    sweep_dt = _positive("--sweep-dt", args.sweep_dt)
    sweep_duration = _positive("--sweep-duration", args.sweep_duration)
    if args.scheme not in SCHEMES:
        raise UsageError(f"--scheme {args.scheme!r} is unknown; valid: {', '.join(SCHEMES)}")
    if duration < 10 * dt:
        raise UsageError(f"--duration ({duration:g} s) must be at least 10 steps of --dt "
                         f"({dt:g} s)")
    if args.sweep_points < 2:
        raise UsageError(f"--sweep-points must be >= 2, got {args.sweep_points}")
    return dataclasses.replace(
        _DEFAULTS, dt_s=dt, duration_s=duration, scheme=args.scheme, sweep_dt_s=sweep_dt,
        sweep_duration_s=sweep_duration, step_study=args.step_study,
        sweep_initial_sums_m=tuple(float(v) for v in np.geomspace(1.0, 1e4, args.sweep_points)))


def prepare_output(out_dir: Path) -> Path:
    """Create ``out_dir`` and check that a file can be written in it (UsageError if not)."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / ".ftf-offboard-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as error:
        raise UsageError(f"--out {out_dir}: cannot write there ({error.strerror or error})") from None
    return out_dir


def run(args: argparse.Namespace) -> int:
    """Run Section 4, write every output file into ``--out``, print where they are."""
    setup = setup_from_args(args)
    out_dir = prepare_output(args.out)
    from ftf_offboard.paper.figures import write_figures
    from ftf_offboard.paper.report import results_dict, write_results

    def progress(message: str) -> None:
        if not args.quiet:
            print(f"paper: {message}", file=sys.stderr, flush=True)

    paper_run = run_paper(setup, progress)
    progress("writing figures and results")
    written = write_results(paper_run, out_dir) + write_figures(paper_run, out_dir)
    results = results_dict(paper_run)
    converged = results["closed_loop_with_observer"]["convergence_time_s"]
    print(f"max_i |e_i| < 1e-2 m from t = {converged['0.01']} s, < 1e-3 m from t = "
          f"{converged['0.001']} s; steady state "
          f"{results['closed_loop_with_observer']['steady_state_max_error_m']:.3g} m "
          f"(without observer {results['closed_loop_without_observer']['steady_state_max_error_m']:.3g} m)")
    for path in written:
        print(path)
    return 0
