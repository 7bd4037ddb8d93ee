"""A flight must not depend on the machine being idle (issue 11): the two-terminal run of the
docs (``sim`` in real time with PX4's inner loop, ``fly`` on the wall clock, the config of
``sitl/px4_sitl_3.toml``) with ``fly`` SIGSTOPped 20–60 ms of every 80 ms from the formation
start to the end, as a machine whose other work takes half the CPU deschedules it. The same
flight on real PX4 is ``tests/test_real_px4.py::test_a_starved_supervisor_still_flies_the_formation_on_real_px4``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from e2e_flights import fly_starved, starved_flight_landed, wait_for_rows

from benchmarks.real_px4_formation import CONFIG, HOMES_ENU, on_local_ports
from ftf_offboard.ports import free_udp_port_block

FORMATION_S = 25.0
STARVED_STEADY_ERROR_BOUND_M = 0.2
"""max‖e_i‖ over the last 10 s of the starved formation, m (measured 0.084–0.140 m in four flights
at 34 Hz ticks with gaps to 80 ms; not starved 0.032–0.040 m at 50 Hz; starved without the
translational observer 0.257 m)."""


def _config(directory: Path, vehicle_ports: int) -> Path:
    path = directory / "starved.toml"
    path.write_text(on_local_ports(CONFIG.read_text(), vehicle_ports).replace("duration_s = 60.0",
                                                                            f"duration_s = {FORMATION_S}"))
    return path


def test_a_starved_supervisor_still_flies_the_formation_on_the_wall_clock(children: Any, tmp_path: Path) -> None:
    vehicle_ports = free_udp_port_block(3)
    bind_ports = free_udp_port_block(3, avoid=range(vehicle_ports, vehicle_ports + 3))
    sim = children.ftf_offboard("sim", "--count", "3", "--target-base-port", str(vehicle_ports), "--bind-base-port",
                                str(bind_ports), "--gcs-port", "0", f"--initial-positions={HOMES_ENU}",
                                "--inner-loop", "px4")
    assert sim.stdout.readline().startswith("ready:"), sim.stderr.read() if sim.poll() is not None else ""
    run_dir = tmp_path / "run"
    flight = children.ftf_offboard("fly", str(_config(tmp_path, vehicle_ports)), "--clock", "wall",
                                   "--out", str(run_dir), "--quiet")
    wait_for_rows(run_dir, lambda rows: any(r["phase"] == "formation" for r in rows), flight)
    code, stderr = fly_starved(flight)
    assert code == 0, stderr
    series = starved_flight_landed(run_dir)
    tau, worst = series.tau_s, series.worst_error_m
    assert worst[tau >= tau[-1] - 10.0].max() < STARVED_STEADY_ERROR_BOUND_M, worst[tau >= tau[-1] - 10.0].max()
