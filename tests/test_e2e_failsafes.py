"""End to end over real UDP against the lockstep simulator: SIGINT mid-flight, link loss of one
vehicle, and a vehicle whose mode another client changes. Outcomes only, no wall-clock checks.
"""

from __future__ import annotations

import csv
import random
import signal
import socket
import time
from pathlib import Path

from e2e_flights import (
    SUPERVISOR_SYSTEM_ID,
    LinkCutter,
    finish,
    formation_converged,
    in_formation,
    run_summary,
    start_flight,
    start_simulator,
    tlog_messages,
    wait_for_rows,
    write_config,
)
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from ftf_offboard.ports import free_udp_port_block
from ftf_offboard.mavlink.px4 import Px4Mode


def send_garbage(address: tuple[str, int]) -> None:
    """Random datagrams, bad-CRC frames and a frame from a system id no vehicle has."""
    rng = random.Random(7)
    stranger = mavlink2.MAVLink(None, srcSystem=77, srcComponent=1)
    good = bytes(stranger.heartbeat_encode(2, 12, 29, 0, 3).pack(stranger))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for _ in range(100):
            sock.sendto(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))), address)
        for _ in range(20):
            sock.sendto(good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]]), address)
        sock.sendto(good, address)


def _formation_errors_after(rows: list[dict[str, str]], vehicle: str, after_s: float) -> list[float]:
    return [sum(float(r[k]) ** 2 for k in ("ex_m", "ey_m", "ez_m")) ** 0.5 for r in rows
            if r["vehicle"] == vehicle and r["phase"] == "formation" and r["role"] == "commanded"
            and float(r["time_s"]) >= after_s and r["ex_m"] != "nan"]


def test_sigint_mid_flight_lands_every_vehicle_and_leaves_complete_readable_logs_despite_garbage(children, tmp_path: Path) -> None:
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3)
    run_dir = tmp_path / "run"
    flight = start_flight(children, write_config(tmp_path, base, duration_s=60.0, leader_altitude_m=2.0), run_dir)
    wait_for_rows(run_dir, in_formation, flight)
    send_garbage(("127.0.0.1", base + 1))
    flight.send_signal(signal.SIGINT)
    code, stderr = finish(flight)
    assert code == 130, stderr[-2000:]

    summary = run_summary(run_dir)
    assert summary["outcome"] == "SIGINT"
    garbage = summary["links"]["connections"][1]
    assert garbage["bad_crc"] >= 20 and garbage["malformed"] + garbage["unknown_message_id"] >= 1
    assert summary["links"]["unrouted"] >= 1
    stranger = [s for s in summary["links"]["unrouted_sources"] if s["system_id"] == 77]
    assert [(s["connection"], s["component_id"], s["first_message_id"], s["first_from"].startswith("127.0.0.1:"))
            for s in stranger] == [(1, 1, 0, True)], summary["links"]["unrouted_sources"]
    for name, vehicle in summary["vehicles"].items():
        assert vehicle["role"] == "landed" and vehicle["reason"] == "disarmed", (name, vehicle)
    with (run_dir / "controller.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert rows[-1]["phase"] in ("land", "done")
    costs = summary["tick_cost_ms"]
    formation_ticks = len({r["time_s"] for r in rows if r["phase"] == "formation"})
    assert abs(costs["formation"]["ticks"] - formation_ticks) <= 1, (costs, formation_ticks)
    assert costs["all"]["ticks"] == sum(c["ticks"] for phase, c in costs.items() if phase != "all")
    assert 0 < costs["all"]["p50"] <= costs["all"]["p99"] <= costs["all"]["max"]
    assert 0 < costs["all"]["cpu_p50"] <= costs["all"]["cpu_p99"] <= costs["all"]["cpu_max"]
    for name in summary["vehicles"]:
        messages = tlog_messages(run_dir / f"{name}.tlog")
        heartbeats = [m for m in messages if m.get_type() == "HEARTBEAT" and m.get_srcSystem() != SUPERVISOR_SYSTEM_ID]
        assert heartbeats and not heartbeats[-1].base_mode & 128, name
        sent = {m.get_type() for m in messages if m.get_srcSystem() == SUPERVISOR_SYSTEM_ID}
        assert {"SET_ATTITUDE_TARGET", "COMMAND_LONG"} <= sent


def test_link_loss_of_the_pinned_vehicle_leaves_the_others_in_formation_on_the_leader(children, tmp_path: Path) -> None:
    base = free_udp_port_block(7)
    supervisor_port_uav1 = base + 6
    relay = LinkCutter(vehicle_side_port=base, supervisor_port=supervisor_port_uav1)
    try:
        start_simulator(children, base, base + 3)
        run_dir = tmp_path / "run"
        config = write_config(tmp_path, base, duration_s=18.0, leader_altitude_m=2.0,
                              vehicle_ports=[supervisor_port_uav1, base + 1, base + 2])
        flight = start_flight(children, config, run_dir)
        rows = wait_for_rows(run_dir, formation_converged, flight)
        cut_at = float(rows[-1]["time_s"])
        relay.cut()
        code, stderr = finish(flight)
    finally:
        relay.close()
    assert code == 1, stderr[-2000:]   # a vehicle left the formation: not a clean flight

    summary = run_summary(run_dir)
    assert summary["vehicles"]["uav1"]["role"] == "lost"
    assert any("uav2 pinned to the leader" in event for event in summary["events"])
    for name in ("uav2", "uav3"):
        assert summary["vehicles"][name]["role"] == "landed" and summary["vehicles"][name]["reason"] == "disarmed"
    with (run_dir / "controller.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    lost_at = max(float(r["time_s"]) for r in rows if r["vehicle"] == "uav1" and r["role"] == "commanded")
    assert lost_at >= cut_at
    for name in ("uav2", "uav3"):
        errors = _formation_errors_after(rows, name, lost_at + 3.0)
        assert errors and max(errors) < 5e-2, (name, max(errors) if errors else None)


def test_a_vehicle_whose_mode_another_client_changes_is_never_commanded_again(children, tmp_path: Path) -> None:
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3)
    run_dir = tmp_path / "run"
    flight = start_flight(children, write_config(tmp_path, base, duration_s=10.0, leader_altitude_m=2.0), run_dir)
    wait_for_rows(run_dir, in_formation, flight)
    hold = Px4Mode.AUTO_LOITER
    pilot3 = mavutil.mavlink_connection(f"udpout:127.0.0.1:{base + 3 + 2}", source_system=200)
    pilot2 = mavutil.mavlink_connection(f"udpout:127.0.0.1:{base + 3 + 1}", source_system=201)
    try:
        pilot3.mav.set_mode_send(3, 1, hold.custom_mode)                                   # SET_MODE (#11)
        pilot2.mav.command_long_send(2, 1, 176, 0, 1, hold.main_mode, hold.sub_mode, 0, 0, 0, 0)  # DO_SET_MODE
        code, stderr = finish(flight)
    finally:
        pilot3.close()
        pilot2.close()
    assert code == 1, stderr[-2000:]

    summary = run_summary(run_dir)
    assert summary["vehicles"]["uav1"]["role"] == "landed"
    for name in ("uav2", "uav3"):
        assert summary["vehicles"][name]["role"] == "pilot", summary["vehicles"][name]
        messages = tlog_messages(run_dir / f"{name}.tlog")
        changed = next(k for k, m in enumerate(messages)
                       if m.get_type() == "HEARTBEAT" and m.get_srcSystem() != SUPERVISOR_SYSTEM_ID
                       and m.custom_mode == hold.custom_mode and m.base_mode & 128)   # armed: not the boot mode
        ours_after = [m.get_type() for m in messages[changed:] if m.get_srcSystem() == SUPERVISOR_SYSTEM_ID]
        commands_after = [kind for kind in ours_after if kind != "HEARTBEAT"]   # our heartbeat goes on
        assert commands_after == [], (name, commands_after[:5])
        assert any(m.get_srcSystem() == SUPERVISOR_SYSTEM_ID and m.get_type() == "SET_ATTITUDE_TARGET"
                   for m in messages[:changed])


def test_crossing_a_safety_limit_lands_the_formation(children, tmp_path: Path) -> None:
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3)
    run_dir = tmp_path / "run"
    config = write_config(tmp_path, base, duration_s=30.0, leader_altitude_m=2.0)
    config.write_text(config.read_text().replace("max_speed_mps = 12.0", "max_speed_mps = 1.5"))
    code, stderr = finish(start_flight(children, config, run_dir))
    assert code == 1, stderr[-2000:]
    summary = run_summary(run_dir)
    assert summary["failure"].startswith("safety: ") and "faster than 1.5 m/s" in summary["failure"]
    assert [phase for phase, _ in summary["phases"]][-3:] == ["formation", "land", "done"]
    for name, vehicle in summary["vehicles"].items():
        assert vehicle["role"] == "landed" and vehicle["reason"] == "disarmed", (name, vehicle)


def test_a_stalled_loop_stops_streaming_so_the_vehicles_own_failsafe_acts(children, tmp_path: Path) -> None:
    """SIGSTOP the supervisor mid-flight: no setpoint is repeated, each vehicle's offboard-loss
    failsafe takes it (PX4: POSCTL), and on resuming the supervisor commands none of them (it
    still sends them its HEARTBEAT)."""
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3)
    run_dir = tmp_path / "run"
    flight = start_flight(children, write_config(tmp_path, base, duration_s=60.0, leader_altitude_m=2.0), run_dir)
    wait_for_rows(run_dir, in_formation, flight)
    flight.send_signal(signal.SIGSTOP)
    try:
        time.sleep(3.0)   # the stall: longer than PX4's COM_OF_LOSS_T (1 s) plus one heartbeat
    finally:
        flight.send_signal(signal.SIGCONT)
    code, stderr = finish(flight)
    assert code == 1, stderr[-2000:]

    summary = run_summary(run_dir)
    for name, vehicle in summary["vehicles"].items():
        assert vehicle["role"] == "pilot" and "POSCTL" in vehicle["reason"], (name, vehicle)
        messages = tlog_messages(run_dir / f"{name}.tlog")
        failsafe = next(k for k, m in enumerate(messages)
                        if m.get_type() == "HEARTBEAT" and m.get_srcSystem() != SUPERVISOR_SYSTEM_ID
                        and m.custom_mode == Px4Mode.POSCTL.custom_mode)
        ours_after = [m.get_type() for m in messages[failsafe:] if m.get_srcSystem() == SUPERVISOR_SYSTEM_ID]
        assert [kind for kind in ours_after if kind != "HEARTBEAT"] == [], (name, ours_after[:5])


def test_vehicles_sharing_one_connection_are_told_apart_by_system_id(children, tmp_path: Path) -> None:
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3, one_port=True)
    run_dir = tmp_path / "run"
    config = write_config(tmp_path, base, duration_s=8.0, leader_altitude_m=2.0, vehicle_ports=[base, base, base])
    code, stderr = finish(start_flight(children, config, run_dir))
    assert code == 0, stderr[-2000:]
    summary = run_summary(run_dir)
    assert len(summary["links"]["connections"]) == 1
    for name, vehicle in summary["vehicles"].items():
        assert vehicle["role"] == "landed" and vehicle["reason"] == "disarmed", (name, vehicle)
        system_ids = {m.get_srcSystem() for m in tlog_messages(run_dir / f"{name}.tlog")} - {SUPERVISOR_SYSTEM_ID}
        assert system_ids == {vehicle["system_id"]}, (name, system_ids)
    assert summary["results"]["overall"]["final_error_m"] < 5e-2


def test_with_the_land_policy_a_follower_cut_off_from_the_leader_is_landed(children, tmp_path: Path) -> None:
    """Path uav1–uav2–uav3 pinned at uav1: losing uav2 cuts uav3 off; ``on_disconnect = "land"``."""
    base = free_udp_port_block(7)
    supervisor_port_uav2 = base + 6
    relay = LinkCutter(vehicle_side_port=base + 1, supervisor_port=supervisor_port_uav2)
    try:
        start_simulator(children, base, base + 3)
        run_dir = tmp_path / "run"
        config = write_config(tmp_path, base, duration_s=14.0, leader_altitude_m=2.0,
                              vehicle_ports=[base, supervisor_port_uav2, base + 2])
        config.write_text(config.read_text().replace('on_disconnect = "repin"', 'on_disconnect = "land"'))
        flight = start_flight(children, config, run_dir)
        wait_for_rows(run_dir, formation_converged, flight)
        relay.cut()
        code, stderr = finish(flight)
    finally:
        relay.close()
    assert code == 1, stderr[-2000:]
    summary = run_summary(run_dir)
    assert summary["vehicles"]["uav2"]["role"] == "lost"
    assert any("uav3 landing: cut off from the leader" in event for event in summary["events"])
    for name in ("uav1", "uav3"):
        assert summary["vehicles"][name]["role"] == "landed" and summary["vehicles"][name]["reason"] == "disarmed"
    with (run_dir / "controller.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    cut_off_at = min(float(r["time_s"]) for r in rows if r["vehicle"] == "uav3" and r["role"] == "landing")
    assert [r for r in rows if r["vehicle"] == "uav1" and r["role"] == "commanded"
            and r["phase"] == "formation" and float(r["time_s"]) > cut_off_at + 1.0]
