"""The real-PX4 formation and the built-in vehicle's prediction of it, side by side.

    PYTHONPATH=. python3 benchmarks/real_px4_formation.py [--out DIR] [--real-flights N]

Flies ``sitl/px4_sitl_3.toml`` with ``ftf-offboard fly`` on the wall clock against three real
PX4 v1.16 SIH instances (``../shared/px4-sitl/px4-sih``, homes 3 m apart, real time; skipped
with a note when absent), then the same config from the same homes on the built-in vehicle in
lockstep (``--inner-loop px4`` with and without ``--estimator-error sih``, and ``--inner-loop
paper``), and prints the formation figures of each (:mod:`ftf_offboard.run_metrics`) and the
ratios against real PX4. The tests (``tests/test_real_px4.py``) fly the same functions.

With ``--real-flights N`` real PX4 is flown N times (a fresh fleet each) and the spread of
its figures is printed too: EKF2's own wander sets the steady error's floor, so one flight's
largest error over 10 s is one draw of it (docs/inner-loop.md, "One flight is one draw of
EKF2's wander").
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ftf_offboard.ports import free_udp_port_block
from ftf_offboard.run_metrics import FormationFigures, formation_figures, formation_series

REPO_ROOT = Path(__file__).resolve().parent.parent
PX4_SIH = REPO_ROOT.parent / "shared" / "px4-sitl" / "px4-sih"
"""The real PX4 v1.16.0 SIH launcher, when present beside the repository."""
CONFIG = REPO_ROOT / "sitl" / "px4_sitl_3.toml"
HOMES_ENU = "0,0,0;3,0,0;6,0,0"
"""The built-in vehicles' start points: PX4 SIH instance i's home is i·3 m East of PX4's home."""
BOOT_TIMEOUT_S = 40.0
"""How long a fleet at real time may take to boot, wall s (longer in proportion at a lower speed)."""


def start_px4_fleet(directory: Path, count: int = 3, spacing_m: float | None = 3.0, speed: float = 1.0,
                    environment: dict[str, str] | None = None) -> Path:
    """Start ``count`` real PX4 SIH instances (0..count−1), ``speed`` times real time, and wait
    for "Ready for takeoff"; returns the run directory to pass to :func:`stop_px4_fleet`.
    Instance i's home is i·``spacing_m`` East of PX4's default home, or with ``spacing_m`` None
    what ``environment`` says (PX4's own PX4_HOME_LAT, PX4_HOME_LON, PX4_HOME_ALT; the launcher
    passes its environment on). Raises RuntimeError on failure (after stopping what was started)."""
    homes = [] if spacing_m is None else ["--spacing", f"{spacing_m:g}"]
    pace = [] if speed == 1.0 else ["--speed", f"{speed:g}"]
    started = subprocess.run([str(PX4_SIH), "start", str(count), *homes, *pace, "--dir", str(directory)],
                             capture_output=True, text=True, timeout=60, check=False,
                             env={**os.environ, **(environment or {})})
    if started.returncode != 0:
        raise RuntimeError(f"px4-sih start: {started.stderr.strip()}")
    fleet = Path(started.stdout.strip().splitlines()[-1])
    timeout_s = BOOT_TIMEOUT_S / speed
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        logs = [(fleet / f"i{k}" / "out.log").read_text(errors="replace") for k in range(count)]
        if all("Ready for takeoff" in log for log in logs):
            return fleet
        time.sleep(0.5)
    stop_px4_fleet(fleet)
    raise RuntimeError(f"PX4 SITL did not report 'Ready for takeoff' within {timeout_s:g} s")


def stop_px4_fleet(fleet: Path) -> None:
    """Stop exactly the instances :func:`start_px4_fleet` started."""
    subprocess.run([str(PX4_SIH), "stop", str(fleet)], capture_output=True, timeout=30, check=False)


def fly(run_dir: Path, config: Path = CONFIG, *extra: str) -> subprocess.Popen[str]:
    """``ftf-offboard fly CONFIG --out RUN_DIR --quiet EXTRA`` in its own process group."""
    return subprocess.Popen([sys.executable, "-m", "ftf_offboard.cli", "fly", str(config), "--out", str(run_dir),
                             "--quiet", *extra], text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)


def on_local_ports(config_text: str, vehicle_ports: int) -> str:
    """A three-vehicle PX4 config's text with vehicle i on udpin 127.0.0.1:``vehicle_ports`` + i
    instead of PX4's fixed 0.0.0.0:14540 + i (for built-in vehicles on a test's free ports)."""
    for i in range(3):
        config_text = config_text.replace(f"udpin://0.0.0.0:{14540 + i}", f"udpin://127.0.0.1:{vehicle_ports + i}")
    return config_text


def fly_builtin(run_dir: Path, work_dir: Path, inner_loop: str = "px4", estimator_error: str = "sih",
                config: Path = CONFIG) -> int:
    """``config`` on three built-in vehicles at :data:`HOMES_ENU`, lockstep on free ports;
    returns fly's exit code (the simulator is always stopped)."""
    vehicle_ports = free_udp_port_block(3)
    bind_ports = free_udp_port_block(3, avoid=range(vehicle_ports, vehicle_ports + 3))
    local_config = work_dir / f"builtin-{inner_loop}-{estimator_error}.toml"
    local_config.write_text(on_local_ports(config.read_text(), vehicle_ports))
    sim = subprocess.Popen([sys.executable, "-m", "ftf_offboard.cli", "sim", "--count", "3", "--target-base-port",
                            str(vehicle_ports), "--bind-base-port", str(bind_ports), "--gcs-port", "0", "--initial-positions", HOMES_ENU,
                            "--lockstep", "--speed", "4", "--inner-loop", inner_loop,
                            "--estimator-error", estimator_error],
                           text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        assert sim.stdout is not None
        if not sim.stdout.readline().startswith("ready:"):
            raise RuntimeError(f"the built-in simulator did not start: {sim.stderr.read() if sim.stderr else ''}")
        flight = subprocess.run([sys.executable, "-m", "ftf_offboard.cli", "fly", str(local_config), "--clock",
                                 "vehicle", "--out", str(run_dir), "--quiet"],
                                capture_output=True, text=True, timeout=300, check=False)
        return flight.returncode
    finally:
        os.killpg(sim.pid, signal.SIGTERM)
        sim.wait(timeout=10)


def fly_real(run_dir: Path) -> FormationFigures:
    """:data:`CONFIG` flown once on a fresh real PX4 fleet (started and stopped here); its figures."""
    fleet = start_px4_fleet(run_dir / "px4")
    try:
        child = fly(run_dir / "real")
        try:
            child.communicate(timeout=300)
        finally:
            if child.poll() is None:
                os.killpg(child.pid, signal.SIGKILL)
                child.wait()
    finally:
        stop_px4_fleet(fleet)
    return formation_figures(formation_series(run_dir / "real"))


def spread(flights: list[FormationFigures], issue_bound_m: float = 0.10) -> str:
    """One line: the range of the residual and of the last 10 s maximum over ``flights``, and how
    many of them held max‖e_i‖ below ``issue_bound_m`` (issue 11's 0.10 m) over their last 10 s."""
    residuals = [f.residual_m for f in flights]
    maxima = [f.last10_max_m for f in flights]
    below = sum(m < issue_bound_m for m in maxima)
    return (f"real PX4, {len(flights)} flights: residual {min(residuals):.3f}–{max(residuals):.3f} m, "
            f"max last 10 s {min(maxima):.3f}–{max(maxima):.3f} m (mean {sum(maxima) / len(maxima):.3f} m), "
            f"below {issue_bound_m:g} m in {below} of {len(flights)}")


def _row(name: str, figures: FormationFigures, real: FormationFigures | None) -> str:
    def ratio(value: float | None, reference: float | None) -> str:
        return "" if value is None or reference in (None, 0.0) else f" ({value / reference:.2f}×)"
    first = "never" if figures.first_below_s is None else f"{figures.first_below_s:.2f} s"
    return (f"{name:<28} {first + ratio(figures.first_below_s, real and real.first_below_s):>18} "
            f"{figures.residual_m:.3f} m{ratio(figures.residual_m, real and real.residual_m):<9} "
            f"{figures.last10_max_m:.3f} m{ratio(figures.last10_max_m, real and real.last10_max_m):<9} "
            f"{figures.steady_tilt_deg:5.1f}°")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="keep the run directories here")
    parser.add_argument("--real-flights", type=int, default=1, metavar="N",
                        help="fly real PX4 N times and print the spread (default 1)")
    args = parser.parse_args()
    if args.real_flights < 1:
        parser.error("--real-flights: must be at least 1")
    work = args.out or Path(tempfile.mkdtemp(prefix="ftf-formation-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    results: dict[str, FormationFigures] = {}
    real_flights: list[FormationFigures] = []
    if PX4_SIH.exists():
        real_flights = [fly_real(work / f"real-{k}") for k in range(args.real_flights)]
        results["real PX4 v1.16 SIH"] = real_flights[0]
    else:
        print(f"real PX4 not present ({PX4_SIH}): built-in vehicle only")
    for inner_loop, estimator_error in (("px4", "sih"), ("px4", "none"), ("paper", "none")):
        run = work / f"builtin-{inner_loop}-{estimator_error}"
        fly_builtin(run, work, inner_loop, estimator_error)
        results[f"built-in {inner_loop}, error {estimator_error}"] = formation_figures(formation_series(run))
    real = results.get("real PX4 v1.16 SIH")
    print(f"{'sitl/px4_sitl_3.toml':<28} {'first < 0.5 m':>18} {'residual (30 s)':<17} {'max last 10 s':<17} tilt")
    for name, figures in results.items():
        print(_row(name, figures, real))
    if len(real_flights) > 1:
        print(spread(real_flights))
    print(f"runs in {work}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
