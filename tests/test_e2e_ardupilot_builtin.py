"""The supervisor flies the built-in vehicle's ArduPilot personality end to end, in lockstep.

``sitl/ardupilot_sitl_3.toml`` (three ArduPilot vehicles over TCP, homes 3 m apart along East)
moved to free TCP ports served by ``ftf-offboard sim --autopilot ardupilot``: the supervisor
sets GUID_OPTIONS bit 3 and reads it back, GUIDED_NOGPS, arms, takes off, flies the paper's
circle, lands with LAND and waits for the vehicles' own disarm, exit 0. A mixed fleet puts one
built-in PX4 vehicle (UDP) into the same formation; a refused arm is reported per vehicle with
the personality's ArduPilot STATUSTEXT. The flights run on the vehicles' clock (``--clock
vehicle``), so the results do not depend on the machine's load; the mixed fleet, from two
simulators with two clocks, runs in real time on the wall clock.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import pytest
from e2e_flights import tlog_messages, wait_for_rows
from pymavlink import mavutil

from ftf_offboard.ports import free_udp_port_block
from ftf_offboard.run_metrics import formation_series

REPO_ROOT = Path(__file__).resolve().parent.parent
CONFIG = REPO_ROOT / "sitl" / "ardupilot_sitl_3.toml"
DURATION_S = 25.0
"""The formation phase, s (the real-SITL config's 60 s shortened; the circle is the same)."""
STEADY_ERROR_BOUND_M = 0.10
"""max‖e_i‖ over the last 10 s, m: issue 7's bound for real ArduPilot, held by the personality too
(measured 0.054 m in lockstep)."""
MIXED_ERROR_BOUND_M = 0.30
"""The same for the mixed fleet, which runs in real time on a shared machine, m: its control
periods jitter with the load (measured 0.18 m on a 2-core machine at load 5; the real-ArduPilot
mixed flight of tests/test_real_ardupilot.py, less loaded, 0.048 m)."""

pytestmark = pytest.mark.timeout(600)


def _free_tcp_block(count: int) -> int:
    """The first of ``count`` consecutive free TCP ports."""
    for _ in range(50):
        base = free_udp_port_block(count)
        ports = [base + k for k in range(count)]
        if all(_tcp_free(p) for p in ports):
            return base
    raise RuntimeError("no free block of TCP ports")


def _tcp_free(port: int) -> bool:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _config(directory: Path, tcp_base: int, *, px4_port: int | None = None) -> Path:
    """The ArduPilot SITL config on ``tcp_base + k``; with ``px4_port`` the third vehicle is a
    built-in PX4 vehicle on udpin that port instead."""
    text = CONFIG.read_text()
    for k in range(3):
        text = text.replace(f"tcp://127.0.0.1:{5760 + 10 * k}", f"tcp://127.0.0.1:{tcp_base + k}")
    text = text.replace("duration_s = 60.0", f"duration_s = {DURATION_S}")
    if px4_port is not None:
        third = text.index('[[vehicles]]\nname = "ap_2"')
        end = text.index("[formation]")
        text = text[:third] + (f'[[vehicles]]\nname = "px4_2"\nurl = "udpin://127.0.0.1:{px4_port}"\n'
                               f'system_id = 3\nautopilot = "px4"\nhover_thrust = 0.5\n\n') + text[end:]
    path = directory / "ardupilot.toml"
    path.write_text(text)
    return path


LOCKSTEP = ("--lockstep", "--speed", "4")
"""Lockstep at 50 Hz, 4× real time while nothing streams."""


def _start_ardupilot_sim(children: Any, tcp_base: int, count: int = 3, timing: tuple[str, ...] = LOCKSTEP) -> Any:
    udp = free_udp_port_block(2 * count)
    positions = ";".join(f"{3 * k},0,0" for k in range(count))
    child = children.ftf_offboard("sim", "--autopilot", "ardupilot", "--count", str(count), "--tcp-base-port",
                                  str(tcp_base), "--tcp-port-step", "1", "--target-base-port", str(udp),
                                  "--bind-base-port", str(udp + count), f"--initial-positions={positions}", *timing)
    line = child.stdout.readline()
    assert line.startswith("ready:") and "autopilot ardupilot" in line, (line, child.stderr.read())
    return child


def _fly(children: Any, config: Path, run_dir: Path, clock: str = "vehicle") -> tuple[int, str]:
    child = children.ftf_offboard("fly", str(config), "--clock", clock, "--out", str(run_dir), "--quiet")
    _, err = child.communicate(timeout=500)
    return child.returncode, err


def _summary(run_dir: Path) -> dict[str, Any]:
    return json.loads((run_dir / "run.json").read_text())


def _last_10_s_worst_error(run_dir: Path) -> float:
    series = formation_series(run_dir)
    last = series.tau_s >= series.tau_s[-1] - 10.0
    return float(series.worst_error_m[last].max())


def test_the_ardupilot_config_flies_the_builtin_ardupilot_personality(children: Any, tmp_path: Path) -> None:
    tcp_base = _free_tcp_block(3)
    _start_ardupilot_sim(children, tcp_base)
    run_dir = tmp_path / "run"
    code, err = _fly(children, _config(tmp_path, tcp_base), run_dir)
    assert code == 0, err
    summary = _summary(run_dir)
    vehicles = summary["vehicles"]
    assert {v["role"] for v in vehicles.values()} == {"landed"}, vehicles
    assert all(v["armed"] is False and v["last_mode"] == "LAND" for v in vehicles.values()), vehicles
    assert any("GUID_OPTIONS set to 8 and read back" in e for e in summary["events"]), summary["events"]
    assert all(v["parameters"]["GUID_OPTIONS"] == 8 for v in vehicles.values()), vehicles
    assert _last_10_s_worst_error(run_dir) < STEADY_ERROR_BOUND_M


def test_a_mixed_fleet_of_builtin_ardupilot_and_px4_personalities(children: Any, tmp_path: Path) -> None:
    """ap_0 and ap_1 are ArduPilot personalities over TCP, px4_2 the PX4 personality over UDP,
    each in its own simulator: one formation, both adapters, all landed, exit 0. Two simulators
    have two clocks, so both run in real time and the supervisor on the wall clock (as with real
    vehicles); lockstep would let each clock run on its own once the setpoints stop."""
    tcp_base = _free_tcp_block(2)
    _start_ardupilot_sim(children, tcp_base, count=2, timing=())
    px4_port = free_udp_port_block(2)
    px4 = children.ftf_offboard("sim", "--target-base-port", str(px4_port), "--bind-base-port", str(px4_port + 1),
                                "--sysid-base", "3", "--initial-positions=6,0,0")
    assert px4.stdout.readline().startswith("ready:")
    run_dir = tmp_path / "run"
    code, err = _fly(children, _config(tmp_path, tcp_base, px4_port=px4_port), run_dir, clock="wall")
    assert code == 0, err
    vehicles = _summary(run_dir)["vehicles"]
    assert {v["role"] for v in vehicles.values()} == {"landed"}, vehicles
    assert all(v["armed"] is False for v in vehicles.values()), vehicles
    assert vehicles["ap_0"]["last_mode"] == "LAND" and vehicles["ap_1"]["last_mode"] == "LAND", vehicles
    assert _last_10_s_worst_error(run_dir) < MIXED_ERROR_BOUND_M


def _set_parameter(port: int, system_id: int, name: str, value: float) -> None:
    """PARAM_SET from a second TCP client (a ground station), read back."""
    link = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=250, source_component=190)
    try:
        for _ in range(10):
            link.mav.param_set_send(system_id, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            answer = link.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if answer is not None and answer.param_id == name and abs(answer.param_value - value) < 1e-3:
                return
            time.sleep(0.1)
        pytest.fail(f"{name} did not read back as {value:g}")
    finally:
        link.close()


def test_a_refused_arm_is_reported_per_vehicle_with_ardupilots_statustext(children: Any, tmp_path: Path) -> None:
    """ap_2's battery is below its BATT_ARM_VOLT: the flight fails in the arm phase naming ap_2,
    its "Battery 1 below minimum arming voltage" is an event under its name, the vehicles that
    armed are landed and disarmed, exit 1."""
    tcp_base = _free_tcp_block(3)
    _start_ardupilot_sim(children, tcp_base)
    _set_parameter(tcp_base + 2, 3, "BATT_ARM_VOLT", 50.0)
    run_dir = tmp_path / "run"
    code, err = _fly(children, _config(tmp_path, tcp_base), run_dir)
    assert code == 1, err
    summary = _summary(run_dir)
    assert summary["failure"].startswith("not every vehicle armed within 5 s, last answer: ap_2 "), summary["failure"]
    said = [e for e in summary["events"] if " ap_2 says: " in e]
    assert any("Arm: Battery 1 below minimum arming voltage" in e for e in said), said
    assert not any(" ap_0 says: " in e and "Battery" in e for e in summary["events"])
    roles = {name: v["role"] for name, v in summary["vehicles"].items()}
    assert roles == {"ap_0": "landed", "ap_1": "landed", "ap_2": "idle"}, roles
    assert all(v["armed"] is False for v in summary["vehicles"].values())


def test_a_killed_supervisors_builtin_ardupilot_vehicles_return_on_the_gcs_failsafe(children: Any, tmp_path: Path) -> None:
    """The personality with MAV_GCS_SYSID 245 and FS_GCS_ENABLE 1, as docs/ardupilot.md advises:
    ``fly`` SIGKILLed mid-formation, its HEARTBEAT stops, and each vehicle says "GCS Failsafe",
    returns (RTL) to where it armed and disarms there by itself (tests/test_real_ardupilot.py
    does the same on the real SITL)."""
    tcp_base = _free_tcp_block(3)
    sim = _start_ardupilot_sim(children, tcp_base, timing=(*LOCKSTEP, "--param", "FS_GCS_ENABLE=1", "--param",
                                                           "MAV_GCS_SYSID=245", "--param", "RTL_ALT=300"))
    run_dir = tmp_path / "run"
    flight = children.ftf_offboard("fly", str(_config(tmp_path, tcp_base)), "--clock", "vehicle", "--out",
                                   str(run_dir), "--quiet")
    wait_for_rows(run_dir, _three_seconds_of_formation, flight)
    flight.kill()
    flight.wait()
    ground = [mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp_base + k}", source_system=250) for k in range(3)]
    said: dict[int, list[str]] = {k: [] for k in range(3)}
    modes: dict[int, set[int]] = {k: set() for k in range(3)}
    disarmed: set[int] = set()
    try:
        deadline = time.monotonic() + 120.0
        while len(disarmed) < 3 and time.monotonic() < deadline:
            for k, link in enumerate(ground):
                message = link.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=0.1)
                if message is None or message.get_srcSystem() != k + 1:
                    continue
                if message.get_type() == "STATUSTEXT":
                    said[k].append(message.text)
                else:
                    modes[k].add(message.custom_mode)
                    if 6 in modes[k] and not message.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                        disarmed.add(k)
        assert disarmed == {0, 1, 2}, (modes, said)
        assert all("GCS Failsafe" in said[k] for k in range(3)), said
        for k, link in enumerate(ground):
            before = next(m for m in tlog_messages(run_dir / f"ap_{k}.tlog") if m.get_type() == "LOCAL_POSITION_NED")
            now = _local_position(link, k)
            assert math.hypot(now.x - before.x, now.y - before.y) < 0.5, (k, (before.x, before.y), (now.x, now.y))
    finally:
        for link in ground:
            link.close()
    assert sim.poll() is None


def _three_seconds_of_formation(rows: list[dict[str, str]]) -> bool:
    times = [float(row["time_s"]) for row in rows if row["phase"] == "formation"]
    return bool(times) and times[-1] - times[0] >= 3.0


def _local_position(link: Any, k: int) -> Any:
    """Vehicle k's LOCAL_POSITION_NED, asked for with SET_MESSAGE_INTERVAL (its own frame, as in
    the flight's .tlog)."""
    link.mav.command_long_send(k + 1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                               mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000, 0, 0, 0, 0, 0)
    message = link.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=10.0)
    assert message is not None, f"no LOCAL_POSITION_NED from vehicle {k}"
    return message
