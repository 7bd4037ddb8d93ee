"""Formation convergence and steady error against link loss and delay: the Section 4 flight on
the built-in simulator (``--inner-loop paper``) through ``ftf-offboard impair``.

For each loss fraction and one-way delay the three links are impaired in both directions
(independent loss, seeded; the delay applies to each direction, so the round trip is twice
it), and ``ftf-offboard fly`` flies the Section 4 config (``duration_s`` 40). Delay is
wall-clock time, so the table is flown with the simulator **in real time, not in lockstep**, and
the supervisor on the wall clock (``--clock wall``, as with real vehicles): in lockstep the
simulation waits for every setpoint, so a delayed datagram would cost wall time and no
simulated time and the law would never see the latency; and the vehicle clock waits for each
lost sample (up to 0.25 s) before it ticks, which in real time stalls the setpoint stream. The
loss-only rows are flown a second time in lockstep with ``--clock vehicle`` (what the tests
do: a lost setpoint holds the vehicle's previous one for that period, as a real link would,
and costs wall time, not simulated time). The link-quality policy is told not to
land (``link_loss_land_fraction = 1``, ``link_outages_to_land = 20``, ``link_age_land_s`` the
0.5 s timeout) and the convergence monitor only to warn, so every flight
lasts its 40 s and the table shows the law under loss, not the policies.

Printed per cell: the formation's convergence times to 5 cm and 1 cm (max_i ‖e_i‖ first and for
good below it, formation time), its steady error (mean of max_i ‖e_i‖ over the last 5 s), the
loss the supervisor measured on the downlink, and the flight's exit code. Runs on a loaded
machine vary by a few percent; the ordering does not.

Run: ``python benchmarks/impairment.py [--loss 0,5,20,40] [--delay-ms 0,50,200] [--seed 1]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from ftf_offboard.ports import free_udp_port_block  # noqa: E402

SECTION4 = Path(__file__).resolve().parents[1] / "ftf_offboard" / "data" / "section4.toml"
INITIAL_POSITIONS = "-5,2,1;2,-4,0;1,3,0"
COUNT = 3
FLIGHT_LIMIT_S = 400.0


def _config(directory: Path, supervisor_base: int) -> Path:
    text = SECTION4.read_text()
    for i in range(COUNT):
        text = text.replace(f"udpin://127.0.0.1:{14540 + i}", f"udpin://127.0.0.1:{supervisor_base + i}")
    assert "[failsafe]" in text
    # The link-quality policy only reports: no landing by loss, outages or age (their loosest values).
    text = text.replace("[failsafe]", "[failsafe]\nlink_loss_land_fraction = 1.0\nlink_outages_to_land = 20\n"
                        "link_age_land_s = 0.5", 1)
    text += '\n[safety.convergence]\naction = "warn"\n'  # fly the whole 40 s: the table is about the law
    path = directory / "flight.toml"
    path.write_text(text)
    return path


def _start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "ftf_offboard.cli", *args], text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def _stop(child: subprocess.Popen[str]) -> None:
    if child.poll() is None:
        child.terminate()
        try:
            child.wait(10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def fly_once(loss: float, delay_ms: float, seed: int, lockstep: bool = False,
             realtime_clock: str = "wall") -> dict[str, object]:
    """One impaired flight; its figures from run.json."""
    base = free_udp_port_block(3 * COUNT)
    supervisor, proxy_in, vehicles = base, base + COUNT, base + 2 * COUNT
    children: list[subprocess.Popen[str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        try:
            proxy = _start("impair", "--count", str(COUNT), "--listen-base-port", str(proxy_in),
                           "--forward-base-port", str(supervisor), "--loss", str(loss), "--delay-ms", str(delay_ms),
                           "--seed", str(seed))
            children.append(proxy)
            assert proxy.stdout is not None and proxy.stdout.readline().startswith("ready:")
            sim = _start("sim", "--count", str(COUNT), "--target-base-port", str(proxy_in), "--bind-base-port",
                         str(vehicles), "--gcs-port", "0", f"--initial-positions={INITIAL_POSITIONS}", "--inner-loop", "paper",
                         *(["--lockstep", "--lockstep-period", "0.02", "--speed", "4"] if lockstep else ["--speed", "1"]))
            children.append(sim)
            assert sim.stdout is not None and sim.stdout.readline().startswith("ready:")
            run_dir = directory / "run"
            flight = _start("fly", str(_config(directory, supervisor)), "--clock", "vehicle" if lockstep else realtime_clock,
                            "--out", str(run_dir), "--quiet")
            children.append(flight)
            _, stderr = flight.communicate(timeout=FLIGHT_LIMIT_S)
            if not (run_dir / "run.json").exists():
                raise SystemExit(f"the flight left no run.json: {stderr.strip()}")
            summary = json.loads((run_dir / "run.json").read_text())
        finally:
            for child in reversed(children):
                _stop(child)
    overall = summary.get("results", {}).get("overall", {})
    measured = [v["loss_fraction"] for v in summary.get("link_quality", {}).get("vehicles", {}).values()]
    return {
        "loss": loss, "delay_ms": delay_ms, "exit": flight.returncode,
        "t5": overall.get("convergence_time_s@0.05m"), "t1": overall.get("convergence_time_s@0.01m"),
        "steady": overall.get("steady_state_error_m"),
        "measured_loss": max(measured) if measured else None,
        "warnings": sum(1 for e in summary.get("events", []) if "link degraded" in e),
        "stderr": stderr.strip().splitlines()[-1:] if flight.returncode else [],
    }


def _seconds(value: object) -> str:
    return "never" if value is None else f"{float(value):.1f} s"  # type: ignore[arg-type]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loss", default="0,5,20,40", help="loss percentages, comma-separated")
    parser.add_argument("--delay-ms", default="0,50,200", help="one-way delays, ms, comma-separated")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--modes", default="realtime,lockstep",
                        help="realtime (every delay) and/or lockstep (loss only: delay would cost no simulated time)")
    parser.add_argument("--realtime-clock", choices=("wall", "vehicle"), default="wall",
                        help="the supervisor's clock for the real-time rows (default wall, as with real vehicles)")
    args = parser.parse_args()
    losses = [float(x) / 100.0 for x in args.loss.split(",")]
    delays = [float(x) for x in args.delay_ms.split(",")]
    cells = []
    modes = args.modes.split(",")
    if "realtime" in modes:
        cells += [(f"real time, {args.realtime_clock} clock", delay, loss) for delay in delays for loss in losses]
    if "lockstep" in modes:
        cells += [("lockstep", 0.0, loss) for loss in losses]
    print("| simulator | loss | one-way delay | to 5 cm | to 1 cm | steady error | loss measured | warnings | exit |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for mode, delay, loss in cells:
        r = fly_once(loss, delay, args.seed, lockstep=mode == "lockstep", realtime_clock=args.realtime_clock)
        steady = "-" if r["steady"] is None else f"{float(r['steady']) * 1000:.1f} mm"  # type: ignore[arg-type]
        measured = "-" if r["measured_loss"] is None else f"{float(r['measured_loss']):.1%}"  # type: ignore[arg-type]
        print(f"| {mode} | {loss:.0%} | {delay:g} ms | {_seconds(r['t5'])} | {_seconds(r['t1'])} | {steady} | {measured} "
              f"| {r['warnings']} | {r['exit']}{' ' + str(r['stderr']) if r['stderr'] else ''} |", flush=True)


if __name__ == "__main__":
    main()
