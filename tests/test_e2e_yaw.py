"""End to end over real UDP against the lockstep simulator: ``along_track`` yaw with a
``waypoints`` leader, which is at rest at t = 0 and turns 90° at its corner. The takeoff faces
the first segment's heading (no yaw step when the formation starts), ψ_d never turns faster than
``control.yaw.max_rate_deg_s`` (45°/s), and it holds the last heading once the leader stops."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
from e2e_flights import (
    csv_rows,
    finish,
    run_summary,
    start_flight,
    start_simulator,
    write_config,
)

from ftf_offboard.ports import free_udp_port_block

CORNER = "[[0.0, 5.0, 2.0], [6.0, 5.0, 2.0], [6.0, 11.0, 2.0]]"
"""East, then North: ENU yaw 0, then π/2."""
DT_S = 0.02


def _waypoints_config(tmp_path: Path, base: int) -> Path:
    path = write_config(tmp_path, base, duration_s=60.0)
    text = path.read_text()
    text = re.sub(r"\[leader\].*?\n\n", f'[leader]\nkind = "waypoints"\npoints = {CORNER}\nspeed_mps = 1.0\n\n',
                  text, count=1, flags=re.DOTALL)
    text = re.sub(r'policy = "fixed"\nheading_deg = [^\n]*\n', 'policy = "along_track"\n', text, count=1)
    assert 'kind = "waypoints"' in text and 'policy = "along_track"' in text
    path.write_text(text)
    return path


def test_along_track_with_waypoints_turns_at_a_bounded_rate_from_the_takeoff_on(children, tmp_path: Path) -> None:
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3)
    run_dir = tmp_path / "run"
    code, stderr = finish(start_flight(children, _waypoints_config(tmp_path, base), run_dir))
    assert code == 0, stderr[-2000:]
    summary = run_summary(run_dir)
    rows = [r for r in csv_rows(run_dir) if r["vehicle"] == "uav1" and r["phase"] in ("takeoff", "formation")]
    phases = [r["phase"] for r in rows]
    yaw_sp = np.unwrap(np.array([float(r["yaw_sp_rad"]) for r in rows]))
    steps = np.abs(np.diff(yaw_sp))
    assert steps.max() <= math.radians(45.0) * DT_S * 1.001, math.degrees(steps.max() / DT_S)
    start = phases.index("formation")
    assert abs(yaw_sp[start]) < 1e-4  # already facing the first segment (East) when it starts
    yaw = np.array([float(r["yaw_rad"]) for r in rows])
    assert abs(yaw[start]) < 0.05
    assert abs(yaw_sp[-1] - math.pi / 2) < 1e-4  # the last heading (North), held at rest
    errors = [math.sqrt(sum(float(r[k]) ** 2 for k in ("ex_m", "ey_m", "ez_m"))) for r in rows[start:]]
    times = np.array([float(r["time_s"]) for r in rows[start:]]) - float(rows[start]["time_s"])
    around_corner = (times > 9.0) & (times < 16.0)  # the corner is at 11.25 s, converged by then
    assert max(np.array(errors)[around_corner]) < 0.1, max(np.array(errors)[around_corner])
    assert {v["role"] for v in summary["vehicles"].values()} == {"landed"}
