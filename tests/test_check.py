"""``ftf-offboard check``: every shipped config passes, and the report says what it should."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ftf_offboard.check import initial_positions, measured_convergence_time, report_lines
from ftf_offboard.config import load_config

REPO = Path(__file__).resolve().parents[1]
SHIPPED_CONFIGS = sorted(
    [*REPO.joinpath("sitl").glob("*.toml"), *REPO.joinpath("ftf_offboard", "data").glob("*.toml"),
     *REPO.joinpath("docker").glob("*.toml")]
)
SECTION4 = REPO / "ftf_offboard" / "data" / "section4.toml"


def _check(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "ftf_offboard.cli", "check", *args],
        capture_output=True, text=True, timeout=120, check=False, env=env,
    )


@pytest.mark.parametrize("path", SHIPPED_CONFIGS, ids=[p.name for p in SHIPPED_CONFIGS])
def test_every_shipped_config_passes_check(path: Path) -> None:
    # --offline: the shipped configs use PX4's ports 14540+, which tests never bind.
    # docker/formation.toml takes the broker password from FTF_MQTT_PASSWORD (compose.yaml sets it).
    result = _check("--offline", "--horizon", "8", str(path), env={**os.environ, "FTF_MQTT_PASSWORD": "not-shown"})
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"{path}: valid") and "not-shown" not in result.stdout


def test_builtin_sitl_config_is_the_demos_scenario() -> None:
    demo = load_config(SECTION4, probe_ports=False)
    sitl = load_config(REPO / "sitl" / "builtin_section4.toml", probe_ports=False)
    assert demo.vehicles == sitl.vehicles and demo.leader == sitl.leader
    assert (demo.offsets == sitl.offsets).all() and demo.gains == sitl.gains


def test_report_describes_graph_offsets_gains_and_settling() -> None:
    report = "\n".join(report_lines(load_config(SECTION4, probe_ports=False), horizon_s=20.0))
    assert "graph: 3 followers, 2 edges; connected: yes" in report
    assert "sees the leader (b_i > 0): uav1 (b=1)" in report
    assert "edges: uav1–uav2 (a=1), uav2–uav3 (a=1)" in report
    assert "uav2: (-0.866, -0.500, +0.000)" in report
    assert "kp 3.5, kd 4.5, α1 0.75, α2 0.8571, α1' 1.25, α2' 1.111" in report
    assert "the paper gives no closed-form T* for (10)" in report
    assert "MEASURED, not a bound" in report
    assert "T_f ≤" in report and "bound (25)" in report


def test_measured_convergence_is_finite_and_the_finite_time_scheme_is_slower_far_away() -> None:
    config = load_config(SECTION4, probe_ports=False)
    start, _ = initial_positions(config)
    fixed = measured_convergence_time(config, start + 40.0, 0.05, 40.0, saturate=False)
    finite_time = dataclasses.replace(config, scheme="finite_time")
    finite = measured_convergence_time(finite_time, start + 40.0, 0.05, 40.0, saturate=False)
    assert fixed is not None and fixed < 15.0
    assert finite is not None and finite > 1.5 * fixed


def test_check_prints_to_stdout_and_exits_0() -> None:
    result = _check("--offline", "--horizon", "15", str(SECTION4))
    assert result.returncode == 0 and result.stderr == ""
    assert "formation: polygon" in result.stdout


def test_report_of_pinned_components_says_not_connected(tmp_path: Path) -> None:
    text = SECTION4.read_text().replace(
        'edges = [["uav1", "uav2"], ["uav2", "uav3"]]', 'edges = [["uav1", "uav2"]]'
    ).replace("pins = { uav1 = 1.0 }", "pins = { uav1 = 1.0, uav3 = 0.5 }")
    path = tmp_path / "split.toml"
    path.write_text(text)
    report = "\n".join(report_lines(load_config(path, probe_ports=False), horizon_s=10.0))
    assert "connected: no (2 components, each with a pinned follower)" in report
    assert "sees the leader (b_i > 0): uav1 (b=1), uav3 (b=0.5)" in report
    assert "uav3: neighbours none" in report


def test_check_accepts_origins_and_starts_from_the_takeoff_points(tmp_path: Path) -> None:
    text = SECTION4.read_text()
    for k, origin in enumerate(("[-5.0, 2.0, 0.0]", "[2.0, -4.0, 0.0]", "[1.0, 3.0, 0.0]")):
        text = text.replace(f"system_id = {k + 1}\n", f"system_id = {k + 1}\norigin_enu_m = {origin}\n")
    path = tmp_path / "origins.toml"
    path.write_text(text)
    config = load_config(path, probe_ports=False)
    start, how = initial_positions(config)
    assert how == "at rest at each vehicle's takeoff point"
    assert start.tolist() == [[-5.0, 2.0, 1.0], [2.0, -4.0, 1.0], [1.0, 3.0, 1.0]]


@pytest.mark.parametrize(
    ("option", "value", "expected"),
    [("--threshold", "0", "expected a number > 0, got 0"), ("--horizon", "nan", "expected a number in (0, 3600], got nan"),
     ("--horizon", "1e9", "expected a number in (0, 3600], got 1e+09")],
)
def test_check_rejects_bad_measurement_options(option: str, value: str, expected: str) -> None:
    result = _check("--offline", option, value, str(SECTION4))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr == f"ftf-offboard: error: {option}: {expected}\n"


def test_check_says_whether_connections_were_probed(tmp_path: Path) -> None:
    offline = _check("--offline", "--horizon", "5", str(SECTION4))
    assert "connections: not checked (--offline)" in offline.stdout


def test_report_names_the_origin_and_the_bus(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FTF_MQTT_PASSWORD", "not-shown")  # docker/formation.toml's password_env
    config = load_config(REPO / "docker" / "formation.toml", probe_ports=False)
    report = "\n".join(report_lines(config, horizon_s=5.0))
    assert "origin: lat 47.397742°, lon 8.545594°, 488 m AMSL" in report
    assert "mqtt: mqtt://supervisor@127.0.0.1:1883, topics under ftf/sitl/" in report
    assert "not-shown" not in report


def _ring_config(tmp_path: Path, count: int) -> Path:
    """A config of ``count`` vehicles on a ring graph with one pinned follower, 10 m polygon."""
    vehicles = "".join(f'[[vehicles]]\nname = "uav{k + 1}"\nurl = "udpin://127.0.0.1:{20000 + k}"\n'
                       f"system_id = {k + 1}\n" for k in range(count))
    text = SECTION4.read_text()
    start, end = text.index("[[vehicles]]"), text.index("[formation]")
    text = text[:start] + vehicles + text[end:]
    text = text.replace("radius_m = 1.0", "radius_m = 10.0").replace(
        'edges = [["uav1", "uav2"], ["uav2", "uav3"]]', 'topology = "ring"')
    path = tmp_path / f"ring{count}.toml"
    path.write_text(text)
    return path


def test_check_says_the_slow_mode_of_a_long_ring_sets_the_formation_time(tmp_path: Path) -> None:
    def formation_time(count: int) -> tuple[float, float, str]:
        config = load_config(_ring_config(tmp_path, count), probe_ports=False)
        report = "\n".join(report_lines(config, horizon_s=5.0))
        line = next(line for line in report.splitlines() if "formation time, set by the graph" in line)
        eigenvalue = float(line.split("λ_min(L + B) = ")[1].split()[0])
        estimate = float(line.split("takes ≈ ")[1].split()[0])
        return eigenvalue, estimate, report

    triangle_eigenvalue, triangle_time, triangle = formation_time(3)
    ring_eigenvalue, ring_time, ring = formation_time(50)
    # a ring of 3 is the complete graph: L + B has 3 (on (0, 1, −1)) and 2 ± √3
    assert triangle_eigenvalue == pytest.approx(2.0 - 3.0 ** 0.5, rel=1e-3)
    assert "SLOW" not in triangle
    assert ring_eigenvalue < 0.01 < triangle_eigenvalue
    assert ring_time > 30 * triangle_time
    assert "SLOW: the slow mode of L + B sets the time" in ring
    assert "1 of 50 pinned" in ring


def test_check_prints_the_slot_each_vehicle_takes_from_its_configured_home(tmp_path: Path) -> None:
    """Homes swapped north–south of the paper's triangle: uav1 starts below uav2's slot and back."""
    text = SECTION4.read_text().replace("assign_slots = false", "assign_slots = true")
    homes = ("[-0.866, 4.5, 0.0]", "[0.0, 6.0, 0.0]", "[0.866, 4.5, 0.0]")  # p_d(0) = (0, 5, 5) + Δ
    for k, origin in enumerate(homes):
        text = text.replace(f"system_id = {k + 1}\n", f"system_id = {k + 1}\norigin_enu_m = {origin}\n")
    path = tmp_path / "swapped.toml"
    path.write_text(text)
    report = "\n".join(report_lines(load_config(path, probe_ports=False), horizon_s=1.0))
    assert "slots from the configured homes" in report
    assert "uav1 → uav2's, uav2 → uav1's, uav3 → uav3's" in report
    listed = "\n".join(report_lines(load_config(SECTION4, probe_ports=False), horizon_s=1.0))
    assert "slots: as configured (formation.assign_slots = false)" in listed
