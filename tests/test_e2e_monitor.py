"""End to end over real UDP against the lockstep simulator: the convergence monitor lands a
formation that cycles at the tilt limit, as issue 11's first real-PX4 flights did.

The paper's Section 4 config (kp 3.5, kd 4.5, the ``ideal`` preset: no prediction) flown on the
built-in vehicle with PX4's inner loop (``sim --inner-loop px4``, its measured lag) swings from
the tilt limit to the tilt limit about once a second. The monitor must say so as it happens and
land every vehicle within seconds, not fly the 40 s of bang-bang the mission asks for."""

from __future__ import annotations

from pathlib import Path

from e2e_flights import (
    csv_rows,
    finish,
    run_summary,
    start_flight,
    start_simulator,
    write_config,
)

from ftf_offboard.ports import free_udp_port_block


def test_the_papers_gains_on_px4s_inner_loop_are_landed_by_the_monitor_within_seconds(children, tmp_path: Path) -> None:
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3, inner_loop="px4")
    run_dir = tmp_path / "run"
    code, stderr = finish(start_flight(children, write_config(tmp_path, base, duration_s=40.0), run_dir))
    summary = run_summary(run_dir)
    assert code == 1, (code, summary["outcome"], stderr[-2000:])
    assert "convergence monitor" in summary["outcome"] and "swinging across" in summary["outcome"], summary["outcome"]
    assert any("swinging across" in finding for finding in summary["convergence_monitor"]["findings"]), summary
    formation_s = [float(r["time_s"]) for r in csv_rows(run_dir) if r["phase"] == "formation"]
    assert max(formation_s) - min(formation_s) < 5.0, "landed within seconds of the cycle, not after the mission"
    assert all(vehicle["role"] == "landed" and vehicle["reason"] == "disarmed"
               for vehicle in summary["vehicles"].values()), summary["vehicles"]
