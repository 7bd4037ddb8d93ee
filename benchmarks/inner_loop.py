"""Inner-loop figures of real PX4 SIH (when present) and of both built-in personalities, side by side.

    PYTHONPATH=. python3 benchmarks/inner_loop.py [--speed K] [--px4-instance I]

Each vehicle is flown by the same client, :mod:`benchmarks.step_response` (roll step, pitch step,
thrust step, in OFFBOARD with SET_ATTITUDE_TARGET at 50 Hz). Real PX4 is
``../shared/px4-sitl/px4-sih`` beside the repository, one instance (default 5: it sends to
127.0.0.1:14545), stopped afterwards; the built-in vehicle runs ``ftf-offboard sim --lockstep``
on free ports with ``--inner-loop px4`` and ``--inner-loop paper``.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.step_response import STEP_DEG, YAW_STEP_DEG, InnerLoopFigures, measure
from ftf_offboard.ports import free_udp_port_block

REPO_ROOT = Path(__file__).resolve().parent.parent
PX4_SIH = REPO_ROOT.parent / "shared/px4-sitl/px4-sih"
"""The real PX4 v1.16.0 SIH launcher the benchmark and the differential test use when present."""
PX4_API_BASE_PORT = 14540
"""Real PX4 instance i sends its API link to this port + i."""
DEFAULT_PX4_INSTANCE = 5
"""The PX4 instance number used (5..7 are this project's; 0..4 may be someone else's)."""


def measure_real_px4(instance: int = DEFAULT_PX4_INSTANCE, speed: float = 1.0) -> InnerLoopFigures:
    """Boot one real PX4 SIH instance, fly the step sequence, stop exactly that instance."""
    started = subprocess.run(
        [str(PX4_SIH), "start", "1", "--first", str(instance), "--speed", f"{speed:g}"],
        check=True, capture_output=True, text=True,
    )
    directory = started.stdout.strip().splitlines()[-1]
    try:
        return measure(PX4_API_BASE_PORT + instance)
    finally:
        subprocess.run([str(PX4_SIH), "stop", directory], check=False, capture_output=True)


@contextmanager
def running_simulator(*options: str) -> Iterator[None]:
    """``ftf-offboard sim --lockstep --gcs-port 0 OPTIONS`` until the block ends (then stopped);
    entered once it prints ``ready:``."""
    argv = [sys.executable, "-m", "ftf_offboard.cli", "sim", "--gcs-port", "0", "--lockstep", *options]
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    child = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                             start_new_session=True)
    try:
        line = child.stdout.readline() if child.stdout else ""
        if not line.startswith("ready:"):
            raise RuntimeError(f"ftf-offboard sim did not start: {line!r}")
        yield
    finally:
        os.killpg(child.pid, signal.SIGTERM)
        child.wait(10)


def measure_builtin(inner_loop: str) -> InnerLoopFigures:
    """Start ``ftf-offboard sim --lockstep --inner-loop INNER_LOOP`` on free ports, fly, stop it."""
    base = free_udp_port_block(2)
    with running_simulator("--target-base-port", str(base), "--bind-base-port", str(base + 1),
                           "--inner-loop", inner_loop):
        return measure(base)


def table(columns: dict[str, InnerLoopFigures]) -> str:
    """The figures, one column per vehicle."""
    rows: list[tuple[str, list[str]]] = []
    for axis, size in (("roll", STEP_DEG), ("pitch", STEP_DEG), ("yaw", YAW_STEP_DEG)):
        for label, field, scale, unit in (("10 %", "t10_s", 1.0, "s"), ("63 %", "t63_s", 1.0, "s"),
                                          ("90 %", "t90_s", 1.0, "s"), ("overshoot", "overshoot", 100.0, "%"),
                                          ("steady state", "steady_state", 100.0, "%")):
            cells = [f"{getattr(getattr(f, axis), field) * scale:.3f} {unit}" if unit == "s"
                     else f"{getattr(getattr(f, axis), field) * scale:.1f} {unit}" for f in columns.values()]
            rows.append((f"{axis} {size:g}° step: {label}", cells))
    rows.append(("climb, 2 s at thrust 0.7 from hover", [f"{f.climb_m:.2f} m" for f in columns.values()]))
    rows.append(("hover thrust (altitude PID's integrator)", [f"{f.hover_thrust:.3f}" for f in columns.values()]))
    width = max(len(name) for name, _ in rows)
    header = f"{'':<{width}} | " + " | ".join(f"{name:>14}" for name in columns)
    lines = [header, "-" * len(header)]
    lines += [f"{name:<{width}} | " + " | ".join(f"{cell:>14}" for cell in cells) for name, cells in rows]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description="inner-loop figures: real PX4 SIH and the built-in personalities")
    parser.add_argument("--speed", type=float, default=1.0, help="real PX4's PX4_SIM_SPEED_FACTOR (default 1)")
    parser.add_argument("--px4-instance", type=int, default=DEFAULT_PX4_INSTANCE,
                        help=f"real PX4 instance number (default {DEFAULT_PX4_INSTANCE})")
    args = parser.parse_args()
    columns: dict[str, InnerLoopFigures] = {}
    if PX4_SIH.exists():
        columns["real PX4 SIH"] = measure_real_px4(args.px4_instance, args.speed)
    else:
        print(f"real PX4: {PX4_SIH} not found, column left out", flush=True)
    columns["sim px4"] = measure_builtin("px4")
    columns["sim paper"] = measure_builtin("paper")
    print(table(columns))
    return 0


if __name__ == "__main__":
    sys.exit(main())
