"""End to end over real UDP against the lockstep simulator: four vehicles that start mirrored
north–south of their grid slots. With the slot assignment (the default) each takes the slot
above it and nobody crosses; with the file's order two pairs fly head-on into each other, and
the minimum-separation check lands the formation before they meet."""

from __future__ import annotations

from pathlib import Path

from e2e_flights import (
    MIRRORED_GRID_SPACING_M,
    MIRRORED_GRID_STARTS,
    SPEED_OUTSIDE_LOCKSTEP,
    finish,
    run_summary,
    start_flight,
    write_mirrored_grid_config,
)

from ftf_offboard.ports import free_udp_port_block

MIRRORED_STARTS = ";".join(",".join(f"{c:g}" for c in start) for start in MIRRORED_GRID_STARTS)
SPACING_M = MIRRORED_GRID_SPACING_M


def _config(directory: Path, base_port: int, assign_slots: bool) -> Path:
    return write_mirrored_grid_config(
        directory, base_port, mission="duration_s = 10.0\nsettle_s = 1.0\n",
        formation=f"assign_slots = {str(assign_slots).lower()}\n",
        tables='[control.inner_loop]\npreset = "ideal"\n\n[control.observer]\nenabled = false\n\n')


def _simulator(children, base: int):
    child = children.ftf_offboard(
        "sim", "--count", "4", "--target-base-port", str(base), "--bind-base-port", str(base + 4),
        "--gcs-port", "0", f"--initial-positions={MIRRORED_STARTS}", "--lockstep", "--lockstep-period", "0.02",
        "--speed", str(SPEED_OUTSIDE_LOCKSTEP), "--inner-loop", "paper")
    line = child.stdout.readline()
    assert line.startswith("ready:"), (line, child.stderr.read() if child.poll() is not None else "")
    return child


def test_mirrored_vehicles_take_the_slots_above_them_and_never_come_close(children, tmp_path: Path) -> None:
    base = free_udp_port_block(8)
    _simulator(children, base)
    run_dir = tmp_path / "run"
    code, stderr = finish(start_flight(children, _config(tmp_path, base, True), run_dir))
    assert code == 0, stderr
    summary = run_summary(run_dir)
    assert summary["slot_assignment"]["slots"] == {"v0": "v2", "v1": "v3", "v2": "v0", "v3": "v1"}
    assignment = summary["slot_assignment"]  # 4 x 0.5 m up against 4 x 3 m across (and up)
    assert assignment["squared_travel_m2"] < 2.0 and assignment["configured_squared_travel_m2"] > 30.0
    assert summary["separation"]["closest_approach"]["distance_m"] > 0.8 * SPACING_M
    assert summary["results"]["overall"]["final_error_m"] < 0.1
    assert {v["role"] for v in summary["vehicles"].values()} == {"landed"}
    assert summary["settle"]["max_speed_mps"] < 0.2


def test_in_the_file_order_they_fly_head_on_and_the_separation_check_lands_them(children, tmp_path: Path) -> None:
    base = free_udp_port_block(8)
    _simulator(children, base)
    run_dir = tmp_path / "run"
    code, stderr = finish(start_flight(children, _config(tmp_path, base, False), run_dir))
    assert code == 1, stderr
    summary = run_summary(run_dir)
    assert "apart (safety.min_separation_m = 1)" in summary["failure"], summary["failure"]
    assert summary["separation"]["closest_approach"]["distance_m"] < 1.0
    assert {v["role"] for v in summary["vehicles"].values()} == {"landed"}
