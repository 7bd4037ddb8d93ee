"""End to end: ``ftf-offboard demo`` — the paper's Section 4 over real UDP, lockstep simulator.

The formation error falls below 5 cm and the centroid tracks the leader; the convergence time
agrees with the pure simulation's (same formation-start state, period, gains, limits) within
20 %; every vehicle lands and disarms; the figures are written; the sample table in the README
is the one this demo prints (the run is in lockstep, so its numbers repeat).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from e2e_flights import WAIT_LIMIT_S, run_summary

from ftf_offboard.ports import free_udp_port_block


def test_demo_flies_section4_like_the_pure_simulation_and_lands(children, tmp_path: Path) -> None:
    run_dir = tmp_path / "demo"
    demo = children.ftf_offboard("demo", "--out", str(run_dir), "--gcs-port", "0",
                                 "--port-base", str(free_udp_port_block(6)))
    stdout, stderr = demo.communicate(timeout=WAIT_LIMIT_S)
    assert demo.returncode == 0, stderr[-2000:]
    assert "pure sim" in stdout and "overall" in stdout

    summary = run_summary(run_dir)
    overall = summary["results"]["overall"]
    assert overall["steady_state_error_m"] < 5e-2
    assert overall["final_error_m"] < 5e-2
    assert overall["centroid_error_steady_m"] < 5e-2

    comparison = json.loads((run_dir / "demo.json").read_text())
    flown = comparison["flight"]["overall"]["convergence_time_s@0.05m"]
    reference = comparison["pure_simulation"]["overall"]["convergence_time_s@0.05m"]
    assert flown is not None and reference is not None
    assert abs(flown - reference) <= 0.2 * reference, (flown, reference)

    for name, vehicle in summary["vehicles"].items():
        assert vehicle["role"] == "landed" and vehicle["reason"] == "disarmed", (name, vehicle)
        assert vehicle["armed"] is False
        assert vehicle["parameters"] == {"MPC_THR_HOVER": 0.5}, (name, vehicle["parameters"])
    for figure in ("fig2_trajectories.png", "fig3_positions.png", "formation_error.png"):
        assert (run_dir / figure).stat().st_size > 0

    printed = _overall_row(stdout)
    # Not to the digit: the simulator's time before the supervisor streams runs on the wall
    # clock. Five demos on a quiet machine printed the same row; of two run side by side under a
    # load average of 4.5, one started its formation a tick later and read 1.50e-03 m for
    # 1.48e-03 m. (Earlier, 1 run in 3 here started 0.24 s later with 3 cm of steady error; not
    # seen in those 7 runs, and it would fail these bounds.) They catch a sample table gone
    # stale, which ±2 s / ×100 did not (6.27e-04 m shown, 1.48e-03 m printed).
    for documented in (_overall_row(README.read_text(encoding="utf-8")), _overall_row_of_docs_table()):
        assert len(printed) == len(documented) == 6, (printed, documented)
        for got, shown in zip(printed[:4], documented[:4]):  # convergence times, s
            assert abs(got - shown) <= CONVERGENCE_SLACK_S, (printed, documented, "update the sample tables")
        for got, shown in zip(printed[4:], documented[4:]):  # steady-state errors, m
            assert shown / STEADY_FACTOR <= got <= STEADY_FACTOR * shown, (printed, documented, "update the sample tables")


CONVERGENCE_SLACK_S = 0.5
"""How far a printed convergence time may be from the documented one, s (25 ticks)."""
STEADY_FACTOR = 2.0
"""How many times larger or smaller a printed steady-state error may be than the documented one."""

README = Path(__file__).resolve().parents[1] / "README.md"


def _overall_row(text: str) -> list[float]:
    """The numbers of the first ``overall | ...`` row of a demo table in ``text``."""
    row = next(line for line in text.splitlines() if line.startswith("overall "))
    return [float(number) for number in re.findall(r"(\d+\.\d+(?:e[-+]\d+)?) (?:s|m)", row)]


def _overall_row_of_docs_table() -> list[float]:
    """The numbers of the ``| overall | ...`` row of the demo's table in docs/supervisor.md."""
    text = (README.parent / "docs" / "supervisor.md").read_text(encoding="utf-8")
    row = next(line for line in text.splitlines() if line.startswith("| overall |"))
    return [float(number) for number in re.findall(r"(\d+\.\d+(?:e[-+]\d+)?) (?:s|m)", row)]
