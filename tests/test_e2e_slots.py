"""End to end over real UDP against the lockstep simulator: four vehicles that start mirrored
north–south of their grid slots. With the slot assignment (the default) each takes the slot
above it and nobody crosses; with the file's order two pairs fly head-on into each other, and
the minimum-separation check lands the formation before they meet."""

from __future__ import annotations

from pathlib import Path

from e2e_flights import SPEED_OUTSIDE_LOCKSTEP, finish, run_summary, start_flight

from ftf_offboard.ports import free_udp_port_block

SPACING_M = 3.0
MIRRORED_STARTS = "-1.5,-1.5,0;1.5,-1.5,0;-1.5,1.5,0;1.5,1.5,0"
"""Vehicles 0 and 1 start south, 2 and 3 north: the grid's first row (0, 1) is the north one."""


def _config(directory: Path, base_port: int, assign_slots: bool) -> Path:
    vehicles = "".join(f'[[vehicles]]\nname = "v{i}"\nurl = "udpin://127.0.0.1:{base_port + i}"\nsystem_id = {i + 1}\n\n'
                       for i in range(4))
    text = f"""[mission]
takeoff_altitude_m = 1.5
duration_s = 10.0
settle_s = 1.0

[origin]
lat_deg = 47.397742
lon_deg = 8.545594
alt_m = 488.0

{vehicles}[formation]
shape = "grid"
spacing_m = {SPACING_M}
columns = 2
assign_slots = {str(assign_slots).lower()}

[formation.graph]
topology = "ring"
pins = {{ v0 = 1.0, v3 = 1.0 }}

[leader]
kind = "hold"
position = [0.0, 0.0, 2.0]

[control.inner_loop]
preset = "ideal"

[control.observer]
enabled = false

[safety]
min_separation_m = 1.0
"""
    path = directory / "mirrored.toml"
    path.write_text(text)
    return path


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
