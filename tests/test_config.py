"""Config loading: a valid file's dataclasses, and a table of bad files, each with its one-line
error, checked through load_config and through the real CLI (exit code 2, no traceback)."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ftf_offboard.ports import free_udp_port_block
from ftf_offboard.config import load_config, parse_config
from ftf_offboard.errors import UsageError
from ftf_offboard.preflight import check_plan_fits_safety

BASE = """\
[mission]
takeoff_altitude_m = 2.0
duration_s = 30.0

[[vehicles]]
name = "a"
url = "udpin://127.0.0.1:{port}"
system_id = 1

[[vehicles]]
name = "b"
url = "udpin://127.0.0.1:{port}"
system_id = 2
hover_thrust = 0.4

[[vehicles]]
name = "c"
url = "udpout://127.0.0.1:{port2}"
system_id = 3
origin_enu_m = [1.0, -2.0, 0.0]

[formation]
shape = "polygon"
radius_m = 1.0

[formation.graph]
edges = [["a", "b"], ["b", "c", 2.0]]
pins = {{ a = 1.0 }}

[leader]
kind = "circle"
center = [0.0, 0.0, 5.0]
radius_m = 5.0
angular_rate_rad_s = -0.2
phase_deg = 90.0

[control.gains]
kp = 3.5
"""


@pytest.fixture
def ports() -> dict[str, int]:
    base = free_udp_port_block(2)
    return {"port": base, "port2": base + 1}


def write(tmp_path: Path, text: str, name: str = "flight.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def base_text(ports: dict[str, int]) -> str:
    return BASE.format(**ports)


def test_valid_config_loads_into_dataclasses(tmp_path: Path, ports: dict[str, int]) -> None:
    config = load_config(write(tmp_path, base_text(ports)))
    assert config.names == ("a", "b", "c")
    assert [v.system_id for v in config.vehicles] == [1, 2, 3]
    assert config.vehicles[0].connection == config.vehicles[1].connection
    assert config.vehicles[2].connection.scheme == "udpout"
    assert config.vehicles[2].origin_enu_m == (1.0, -2.0, 0.0)
    assert config.vehicles[0].origin_enu_m is None
    np.testing.assert_allclose(config.offsets[0], [0.0, 1.0, 0.0], atol=1e-12)
    assert config.graph.edges_i.tolist() == [0, 1] and config.graph.weights.tolist() == [1.0, 2.0]
    assert config.graph.pins.tolist() == [1.0, 0.0, 0.0]
    np.testing.assert_allclose(config.leader.sample(0.0)[0], [0.0, 5.0, 5.0], atol=1e-12)
    assert config.gains.kp == 3.5 and config.gains.kd == 4.5 and config.gains.alpha1 == 0.75
    assert config.scheme == "fixed_time" and config.control_rate_hz == 50.0
    assert config.duration_s == 30.0 and config.takeoff_altitude_m == 2.0
    assert config.failsafe.telemetry_timeout_s == 0.5 and config.failsafe.on_disconnect == "repin"
    assert (config.failsafe.link_loss_warn_fraction, config.failsafe.link_loss_land_fraction,
            config.failsafe.link_loss_window_s) == (0.1, 0.5, 0.5)
    assert (config.failsafe.link_outage_s, config.failsafe.link_outages_to_land, config.failsafe.link_age_warn_s,
            config.failsafe.link_age_land_s) == (0.25, 3, 0.15, 0.25)  # fractions of the 0.5 s timeout
    assert config.yaw.policy == "fixed" and config.yaw.yaw_rad == 0.0
    assert config.origin is None


def test_thrust_range_tightens_each_vehicles_acceleration_limits(tmp_path: Path, ports: dict[str, int]) -> None:
    config = load_config(write(tmp_path, base_text(ports)))
    a, b = config.vehicles[0].actuator_limits, config.vehicles[1].actuator_limits
    assert a.max_accel_mps2 == pytest.approx(2 * 9.81)
    assert b.max_accel_mps2 == pytest.approx(2 * 9.81)
    assert b.min_vertical_accel_mps2 == pytest.approx(9.81 * 0.12 / 0.4)


def test_heading_is_a_compass_heading(tmp_path: Path, ports: dict[str, int]) -> None:
    text = base_text(ports) + '\n[control.yaw]\npolicy = "fixed"\nheading_deg = 0.0\n'
    assert load_config(write(tmp_path, text)).yaw.yaw_rad == pytest.approx(math.pi / 2)


def test_explicit_offsets_and_topology(tmp_path: Path, ports: dict[str, int]) -> None:
    text = base_text(ports).replace(
        'shape = "polygon"\nradius_m = 1.0\n', "[formation.offsets]\na = [0, 0, 0]\nb = [2, 0, 0]\nc = [0, 2, 1]\n"
    ).replace('edges = [["a", "b"], ["b", "c", 2.0]]', 'topology = "ring"')
    config = load_config(write(tmp_path, text))
    assert config.formation_shape == "offsets"
    np.testing.assert_allclose(config.offsets, [[0, 0, 0], [2, 0, 0], [0, 2, 1]])
    assert config.graph.edges_i.size == 3


def test_a_topology_weight_is_every_edges_a_ij(tmp_path: Path, ports: dict[str, int]) -> None:
    """``weight`` with a topology: each of a ring's edges has a_ij = 0.5, so L + B = 0.5 L_ring + B."""
    text = base_text(ports).replace('edges = [["a", "b"], ["b", "c", 2.0]]', 'topology = "ring"\nweight = 0.5')
    graph = load_config(write(tmp_path, text)).graph
    np.testing.assert_allclose(graph.weights, [0.5, 0.5, 0.5])
    unit = load_config(write(tmp_path, text.replace("weight = 0.5\n", ""), "unit.toml")).graph
    np.testing.assert_allclose(graph.weights, 0.5 * unit.weights)


@pytest.mark.parametrize(("graph", "message"), [
    ('topology = "ring"\nweight = 0.0', "formation.graph.weight"),
    ('topology = "ring"\nweight = "half"', "formation.graph.weight"),
    ('edges = [["a", "b"], ["b", "c"]]\nweight = 0.5', "with edges, give each edge its own"),
])
def test_a_bad_topology_weight_is_named(tmp_path: Path, ports: dict[str, int], graph: str, message: str) -> None:
    text = base_text(ports).replace('edges = [["a", "b"], ["b", "c", 2.0]]', graph)
    with pytest.raises(UsageError, match=message):
        load_config(write(tmp_path, text))


def test_shared_origin_and_waypoints(tmp_path: Path, ports: dict[str, int]) -> None:
    text = base_text(ports).replace(
        'kind = "circle"\ncenter = [0.0, 0.0, 5.0]\nradius_m = 5.0\nangular_rate_rad_s = -0.2\nphase_deg = 90.0\n',
        'kind = "waypoints"\npoints = [[0, 0, 3], [10, 0, 3], [10, 10, 4]]\nspeed_mps = 2.0\n',
    ) + "\n[origin]\nlat_deg = 47.397742\nlon_deg = 8.545594\nalt_m = 488.0\n"
    config = load_config(write(tmp_path, text))
    assert config.origin is not None and config.origin.lat_deg == 47.397742
    assert config.leader.duration_s == pytest.approx(15 / 8 * (10 + math.sqrt(101)) / 2.0)


def test_mqtt_table_names_broker_and_topics(tmp_path: Path, ports: dict[str, int]) -> None:
    assert load_config(write(tmp_path, base_text(ports))).mqtt is None
    text = base_text(ports) + '\n[mqtt]\nbroker = "mqtt://127.0.0.1:1884"\n'
    mqtt = load_config(write(tmp_path, text, "lab.toml")).mqtt
    assert mqtt is not None and (mqtt.broker.host, mqtt.broker.port) == ("127.0.0.1", 1884)
    assert mqtt.topics.root == "ftf/lab"


def _replace(old: str, new: str):
    def edit(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)

    return edit


def _append(extra: str):
    return lambda text: text + "\n" + extra


# (case id, edit of the base text, the expected error after "FILE: ")
BAD_CONFIGS = [
    ("missing field", _replace('system_id = 2\n', ''), "vehicles[1].system_id: missing field"),
    ("wrong type", _replace("takeoff_altitude_m = 2.0", 'takeoff_altitude_m = "high"'),
     "mission.takeoff_altitude_m: expected a number, got the string 'high'"),
    ("boolean is not a number", _replace("kp = 3.5", "kp = true"), "control.gains.kp: expected a number, got a boolean"),
    ("NaN gain", _replace("kp = 3.5", "kp = nan"), "control.gains.kp: expected a finite number, got nan"),
    ("infinite gain", _replace("kp = 3.5", "kp = inf"), "control.gains.kp: expected a finite number, got inf"),
    ("negative gain", _replace("kp = 3.5", "kp = -1.0"), "control.gains.kp: expected a number in (0, 1000], got -1.0"),
    ("alpha1 out of range", _replace("kp = 3.5", "alpha1 = 1.0"),
     "control.gains.alpha1: expected a number in (0, 1), got 1.0"),
    ("alpha1 prime out of range", _replace("kp = 3.5", "alpha1_prime = 0.9"),
     "control.gains.alpha1_prime: expected a number in (1, 10], got 0.9"),
    ("hover thrust out of range", _replace("hover_thrust = 0.4", "hover_thrust = 1.2"),
     "vehicles[1].hover_thrust: expected a number in (0, 1), got 1.2"),
    ("zero rate", _append("[control]\nrate_hz = 0"), "control.rate_hz: expected a number in (2, 1000], got 0"),
    ("unknown key", _replace("kp = 3.5", "kpp = 3.5"), "control.gains.kpp: unknown key (did you mean 'kp'?)"),
    # Both found by the fuzz test below: a rate whose ω² overflowed inside the leader's sample(),
    # and a quoted key holding a newline that split the error over two lines.
    ("leader rate that overflows", _replace("angular_rate_rad_s = -0.2", "angular_rate_rad_s = 1.34e154"),
     "leader.angular_rate_rad_s: expected a number in [-100, 100], got 1.34e+154"),
    ("key with a newline", _replace("kp = 3.5", '"k\\np" = 3.5'), 'control.gains."k\\np": unknown key'),
    ("misspelt section", _append("[failsafes]\ntelemetry_timeout_s = 1.0"), "failsafes: unknown table (did you mean 'failsafe'?)"),
    ("unknown section", _append("[telemetry]\nrate = 1"), "telemetry: unknown table (expected one of: control, failsafe, formation, leader, mission, mqtt, origin, "
     "safety, vehicles)"),
    ("unknown shape", _replace('shape = "polygon"', 'shape = "hexagon"'),
     "formation.shape: expected one of polygon, line, grid, got 'hexagon'"),
    ("key of another shape", _replace('radius_m = 1.0\n\n[formation.graph]', 'radius_m = 1.0\ncolumns = 2\n\n[formation.graph]'),
     "formation.columns: not used here (only with shape = 'grid')"),
    ("key of another leader kind", _replace("phase_deg = 90.0", "phase_deg = 90.0\nspeed_mps = 1.0"),
     "leader.speed_mps: not used here (only with kind = 'waypoints')"),
    ("heading without a fixed yaw", _append('[control.yaw]\npolicy = "along_track"\nheading_deg = 10.0'),
     "control.yaw.heading_deg: not used here (only with policy = 'fixed')"),
    ("shape without size", _replace("radius_m = 1.0\n\n[formation.graph]", "\n[formation.graph]"),
     "formation.radius_m: missing field: a polygon needs radius_m or spacing_m"),
    ("disconnected graph", _replace('edges = [["a", "b"], ["b", "c", 2.0]]', 'edges = [["a", "b"]]'),
     "formation.graph: follower 'c' has no path to the leader (Assumption 3)"),
    ("no leader pin", _replace("pins = { a = 1.0 }", "pins = { a = 0.0 }"),
     "formation.graph.pins: no follower is pinned to the leader (Assumption 3 needs at least one b_i > 0)"),
    ("unknown vehicle in an edge", _replace('["b", "c", 2.0]', '["b", "d", 2.0]'),
     "formation.graph.edges[1]: unknown vehicle 'd' (expected one of a, b, c)"),
    ("self-loop", _replace('["b", "c", 2.0]', '["b", "b"]'),
     "formation.graph.edges[1]: self-loop on 'b': an edge joins two different vehicles"),
    ("duplicate edge", _replace('["b", "c", 2.0]]', '["b", "c", 2.0], ["c", "b"]]'),
     "formation.graph.edges[2]: duplicate edge 'c'–'b' (edges are undirected)"),
    ("duplicate system id", _replace("system_id = 2", "system_id = 1"),
     "vehicles[1].system_id: duplicate system id 1 on udpin://127.0.0.1:{port} (also vehicle 'a'); "
     "vehicles sharing a connection need distinct system ids"),
    ("duplicate name", _replace('name = "b"', 'name = "a"'),
     "vehicles[1].name: duplicate vehicle name 'a' (also vehicles[0])"),
    ("bad URL scheme", _replace("udpout://", "tcpin://"),
     "vehicles[2].url: connection URL 'tcpin://127.0.0.1:{port2}': unknown scheme 'tcpin'; "
     "expected udpin, udpout, tcp or serial"),
    ("unknown autopilot", _replace("system_id = 3", 'system_id = 3\nautopilot = "inav"'),
     "vehicles[2].autopilot: expected one of px4, ardupilot, got 'inav'"),
    ("unknown leader kind", _replace('kind = "circle"', 'kind = "spiral"'),
     "leader.kind: expected one of hold, line, circle, lemniscate, waypoints, got 'spiral'"),
    ("vector of two", _replace("center = [0.0, 0.0, 5.0]", "center = [0.0, 5.0]"),
     "leader.center: expected an array of 3 numbers [x, y, z], got an array of 2"),
    ("leader outside the geofence", _append("[safety]\ngeofence_max_m = [4.0, 100.0, 50.0]"),
     "leader: the formation leaves safety's geofence at t = "),
    ("old polygon angle from East", _replace("radius_m = 1.0\n", "radius_m = 1.0\nfirst_angle_deg = 30.0\n"),
     "formation.first_angle_deg: angles from East counter-clockwise are gone: use first_vertex_bearing_deg, "
     "a compass bearing from the centre (0 North, 90 East), here first_vertex_bearing_deg = 60"),
    ("old rows angle from East", _replace('shape = "polygon"\nradius_m = 1.0\n', 'shape = "grid"\nspacing_m = 2.0\nheading_deg = 0.0\n'),
     "formation.heading_deg: angles from East counter-clockwise are gone: use rows_heading_deg, "
     "a compass heading of the line or the rows (0 North, 90 East), here rows_heading_deg = 90"),
    ("bad separation action", _append('[safety]\nseparation_action = "ignore"'), "safety.separation_action: "),
    ("negative settle time", _replace("duration_s = 30.0\n", "duration_s = 30.0\nsettle_s = -1.0\n"), "mission.settle_s: "),
    ("ramp on a hold leader", _replace('kind = "circle"\ncenter = [0.0, 0.0, 5.0]\nradius_m = 5.0\nangular_rate_rad_s = -0.2\nphase_deg = 90.0\n',
                                       'kind = "hold"\nposition = [0.0, 0.0, 5.0]\nramp_s = 1.0\n'), "leader.ramp_s: "),
    ("leader too fast", _append("[safety]\nmax_speed_mps = 0.5"),
     "leader: the leader moves at 0.545 m/s at t = 1.0 s, above safety.max_speed_mps = 0.5"),
    ("leader beyond the acceleration limits", _replace("angular_rate_rad_s = -0.2", "angular_rate_rad_s = -1.5"),
     "leader: at t = 1.5 s the leader accelerates at [-3.4, -9.25, 0.0] m/s² (tilt 45.1°, |μ+g| 13.9 m/s²), "
     "beyond the limits of vehicle 'a' (tilt 45.0°, |μ+g| 19.6 m/s², μz+g ≥ 2.35 m/s²)"),
    ("bad scheme", _append('[control]\nscheme = "pid"'),
     "control.scheme: expected one of fixed_time, finite_time, linear, got 'pid'"),
    ("misnamed vehicles table", lambda text: text.replace("[[vehicles]]", "[[drones]]"),
     "drones: unknown table (expected one of: control, failsafe, formation, leader, mission, mqtt, origin, safety, "
     "vehicles)"),
    ("no vehicles", lambda text: text.split("[[vehicles]]")[0] + "[formation]" + text.split("[formation]")[1],
     "vehicles: missing field: expected one or more [[vehicles]] tables"),
    ("takeoff point outside the geofence", _append("[safety]\ngeofence_min_m = [2.0, -100.0, -1.0]"),
     "vehicles[2].origin_enu_m: vehicle 'c' would take off to [1.0, -2.0, 2.0], outside safety's geofence"),
    ("bad broker URL", _append('[mqtt]\nbroker = "tcp://localhost"'),
     "mqtt.broker: broker URL 'tcp://localhost': expected mqtt://HOST[:PORT]"),
    ("bad fleet name", _append('[mqtt]\nbroker = "mqtt://localhost"\nfleet = "a/b"'),
     "mqtt.fleet: MQTT fleet name 'a/b': must be non-empty without '/', '+', '#'"),
    # Values that once switched a safety off while "valid" (issue 8).
    ("timeout that disables the watchdog", _append("[failsafe]\ntelemetry_timeout_s = 1e300"),
     "failsafe.telemetry_timeout_s: expected a number in [0.04, 5], got 1e+300"),
    ("timeout shorter than two ticks", _append("[failsafe]\ntelemetry_timeout_s = 0.01"),
     "failsafe.telemetry_timeout_s: expected a number in [0.04, 5], got 0.01"),
    ("link loss warning that can never fire", _append("[failsafe]\nlink_loss_warn_fraction = 1.5"),
     "failsafe.link_loss_warn_fraction: expected a number in (0, 1], got 1.5"),
    ("link loss landing switched off by zero", _append("[failsafe]\nlink_loss_land_fraction = 0"),
     "failsafe.link_loss_land_fraction: expected a number in (0, 1], got 0"),
    ("landing before warning", _append("[failsafe]\nlink_loss_warn_fraction = 0.6\nlink_loss_land_fraction = 0.3"),
     "failsafe.link_loss_land_fraction: 0.3 is below link_loss_warn_fraction 0.6"),
    ("link window that never fills", _append("[failsafe]\nlink_loss_window_s = 1e9"),
     "failsafe.link_loss_window_s: expected a number in [0.2, 10], got 1000000000.0"),
    ("outage longer than the watchdog", _append("[failsafe]\nlink_outage_s = 1.0"),
     "failsafe.link_outage_s: expected a number in [0.04, 0.5], got 1"),
    ("outage landing switched off", _append("[failsafe]\nlink_outages_to_land = 0"),
     "failsafe.link_outages_to_land: expected an integer in [1, 20], got 0"),
    ("age landing beyond the watchdog", _append("[failsafe]\nlink_age_land_s = 1e300"),
     "failsafe.link_age_land_s: expected a number in (0, 0.5], got 1e+300"),
    ("age landing before warning", _append("[failsafe]\nlink_age_warn_s = 0.3\nlink_age_land_s = 0.2"),
     "failsafe.link_age_land_s: 0.2 is below link_age_warn_s 0.3: a link would be landed before it is reported"),
    ("minimum altitude that disables the floor", _append("[safety]\nmin_altitude_m = -1e300"),
     "safety.min_altitude_m: expected a number in [-1, 50), got -1e+300"),
    ("gain that overflows", _replace("kp = 3.5", "kp = 1e308"),
     "control.gains.kp: expected a number in (0, 1000], got 1e+308"),
    ("kd that overflows", _replace("kp = 3.5", "kp = 3.5\nkd = 1e308"),
     "control.gains.kd: expected a number in (0, 1000], got 1e+308"),
    ("alpha1 prime that overflows", _replace("kp = 3.5", "alpha1_prime = 1e308"),
     "control.gains.alpha1_prime: expected a number in (1, 10], got 1e+308"),
    ("geofence that is no fence", _append("[safety]\ngeofence_min_m = [-1e308, -1e308, -1e308]"),
     "safety.geofence_min_m: expected a number in [-10000, 10000], got -1e+308"),
    ("geofence ceiling that is no fence", _append("[safety]\ngeofence_max_m = [1e308, 1e308, 1e308]"),
     "safety.geofence_max_m: expected a number in [-10000, 10000], got 1e+308"),
    ("speed limit that is no limit", _append("[safety]\nmax_speed_mps = 1e300"),
     "safety.max_speed_mps: expected a number in (0, 100], got 1e+300"),
    ("acceleration limit that overflows", _append("[control.limits]\nmax_accel_mps2 = 1e300"),
     "control.limits.max_accel_mps2: expected a number in (0, 100], got 1e+300"),
    ("offset beyond any magnitude", _replace('shape = "polygon"\nradius_m = 1.0',
     '[formation.offsets]\na = [1e300, 0, 0]\nb = [0, 0, 0]\nc = [0, 0, 0]'),
     "formation.offsets.a: expected a number in [-1e+09, 1e+09], got 1e+300"),
    ("phase beyond a turn", _replace("phase_deg = 90.0", "phase_deg = 1e20"),
     "leader.phase_deg: expected a number in [-360, 360], got 1e+20"),
    ("origin altitude beyond the atmosphere", _append("[origin]\nlat_deg = 1.0\nlon_deg = 1.0\nalt_m = 1e9"),
     "origin.alt_m: expected a number in [-1000, 10000], got 1000000000"),
    ("TOML syntax error", _replace("kp = 3.5", "kp = = 3.5"), "TOML syntax error: Invalid value (at line 38, column 6)"),
]


@pytest.mark.parametrize(("edit", "expected"), [c[1:] for c in BAD_CONFIGS], ids=[c[0] for c in BAD_CONFIGS])
def test_bad_config_gives_its_one_line_error(tmp_path: Path, ports: dict[str, int], edit, expected: str) -> None:
    path = write(tmp_path, edit(base_text(ports)))
    with pytest.raises(UsageError) as raised:
        load_config(path)
    message = str(raised.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {expected.format(**ports)}"), message


def test_port_in_use_names_the_vehicle_and_url(tmp_path: Path, ports: dict[str, int]) -> None:
    path = write(tmp_path, base_text(ports))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", ports["port"]))
        with pytest.raises(UsageError) as raised:
            load_config(path)
        assert str(raised.value) == (
            f"{path}: vehicles[0].url: port in use: vehicle 'a' cannot listen on udpin://127.0.0.1:{ports['port']}"
        )
        load_config(path, probe_ports=False)


def test_missing_file_is_a_usage_error(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=r"nowhere\.toml: cannot read the config: No such file or directory"):
        load_config(tmp_path / "nowhere.toml")


def test_directory_and_binary_files_are_usage_errors(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="cannot read the config: Is a directory"):
        load_config(tmp_path)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"kp = 1\n\xff\xfe")
    with pytest.raises(UsageError, match=r"cannot read the config: not UTF-8 text \(byte 7\)"):
        load_config(binary)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "ftf_offboard.cli", *args], capture_output=True, text=True, timeout=60, check=False
    )


CLI_CASES = ["missing field", "NaN gain", "disconnected graph", "unknown key", "TOML syntax error", "duplicate system id"]


def test_bad_configs_through_the_cli_exit_2_with_one_line(tmp_path: Path, ports: dict[str, int]) -> None:
    cases = {c[0]: c for c in BAD_CONFIGS}
    for name in CLI_CASES:
        _, edit, expected = cases[name]
        path = write(tmp_path, edit(base_text(ports)), name.replace(" ", "_") + ".toml")
        result = _cli("check", str(path))
        assert result.returncode == 2, (name, result.stderr)
        assert "Traceback" not in result.stderr
        assert result.stderr.count("\n") == 1, result.stderr
        assert result.stderr.startswith(f"ftf-offboard: error: {path}: {expected.format(**ports)}"), result.stderr
        assert result.stdout == ""


def test_port_in_use_through_the_cli(tmp_path: Path, ports: dict[str, int]) -> None:
    path = write(tmp_path, base_text(ports))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", ports["port"]))
        result = _cli("check", str(path))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip().endswith(f"port in use: vehicle 'a' cannot listen on udpin://127.0.0.1:{ports['port']}")


def test_serial_device_must_exist_unless_offline(tmp_path: Path, ports: dict[str, int]) -> None:
    text = base_text(ports).replace(f"udpout://127.0.0.1:{ports['port2']}", "serial:///dev/ftf-no-such-tty:921600")
    path = write(tmp_path, text)
    with pytest.raises(UsageError) as raised:
        load_config(path)
    assert str(raised.value) == f"{path}: vehicles[2].url: serial device /dev/ftf-no-such-tty does not exist (vehicle 'c')"
    spec = load_config(path, probe_ports=False).vehicles[2].connection
    assert (spec.scheme, spec.device, spec.baud) == ("serial", "/dev/ftf-no-such-tty", 921600)


def test_vehicles_may_share_a_url_when_system_ids_differ(tmp_path: Path, ports: dict[str, int]) -> None:
    config = load_config(write(tmp_path, base_text(ports)))
    a, b = config.vehicles[:2]
    assert a.url == b.url and a.system_id != b.system_id


def test_same_system_id_on_different_connections_is_fine(tmp_path: Path, ports: dict[str, int]) -> None:
    text = base_text(ports).replace("system_id = 3", "system_id = 1")
    assert [v.system_id for v in load_config(write(tmp_path, text)).vehicles] == [1, 2, 1]


def _leaves(node: object, path: tuple = ()) -> list[tuple]:
    """Paths to every leaf and every table of a parsed TOML document."""
    found = [path] if path else []
    if isinstance(node, dict):
        for key, value in node.items():
            found += _leaves(value, (*path, key))
    elif isinstance(node, list):
        for k, value in enumerate(node):
            found += _leaves(value, (*path, k))
    return found


_TOML_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**63), 2**63 - 1), st.floats(), st.text(max_size=8),
    st.lists(st.one_of(st.integers(-3, 3), st.floats(-5, 5), st.text(max_size=3)), max_size=4),
    st.dictionaries(st.text(max_size=5), st.integers(-3, 3), max_size=3),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_single_corruption_is_a_usage_error_or_valid(ports: dict[str, int], data: st.DataObject) -> None:
    document = tomllib.loads(base_text(ports))
    path = data.draw(st.sampled_from(_leaves(document)))
    value = data.draw(_TOML_VALUES)
    parent = document
    for key in path[:-1]:
        parent = parent[key]
    if value is None:
        del parent[path[-1]]
    else:
        parent[path[-1]] = value
    try:
        check_plan_fits_safety(parse_config(document, "fuzz.toml"))
    except UsageError as error:
        assert "\n" not in str(error) and str(error).startswith("fuzz.toml: ")


def _numeric_leaves(document: dict) -> list[tuple]:
    def number_at(path: tuple) -> bool:
        node: object = document
        for key in path:
            node = node[key]  # type: ignore[index]
        return isinstance(node, (int, float)) and not isinstance(node, bool)

    return [path for path in _leaves(document) if number_at(path)]


@pytest.mark.parametrize("huge", [1e300, -1e300, 1e6, -1e6])
def test_no_number_is_silently_accepted_at_an_absurd_magnitude(ports: dict[str, int], huge: float) -> None:
    """Every number of the config, set to an absurd magnitude, is refused naming its field
    (a silently accepted 1e300 once switched the telemetry watchdog off)."""
    base = tomllib.loads(base_text(ports) + "\n[safety]\nmin_altitude_m = 0.5\nmax_speed_mps = 12.0\n"
                                          "geofence_min_m = [-100.0, -100.0, -1.0]\n"
                                          "[failsafe]\ntelemetry_timeout_s = 0.5\n[origin]\nlat_deg = 1.0\n"
                                          "lon_deg = 1.0\nalt_m = 10.0\n")
    leaves = _numeric_leaves(base)
    assert len(leaves) > 20
    for path in leaves:
        document = json.loads(json.dumps(base))
        parent = document
        for key in path[:-1]:
            parent = parent[key]
        parent[path[-1]] = huge
        with pytest.raises(UsageError) as raised:
            check_plan_fits_safety(parse_config(document, "huge.toml"))
        message = str(raised.value)
        assert message.startswith("huge.toml: ") and "\n" not in message, (path, message)


def test_compass_shape_angles_give_the_old_offsets(tmp_path: Path, ports: dict[str, int]) -> None:
    """first_vertex_bearing_deg 0 is the paper's triangle (37), first vehicle due North; rows
    heading North put a line's vehicles from South to North."""
    config = load_config(write(tmp_path, base_text(ports).replace("radius_m = 1.0\n", "radius_m = 1.0\nfirst_vertex_bearing_deg = 0.0\n", 1)))
    np.testing.assert_allclose(config.offsets, [[0.0, 1.0, 0.0], [-math.sqrt(3) / 2, -0.5, 0.0], [math.sqrt(3) / 2, -0.5, 0.0]], atol=1e-12)
    east = load_config(write(tmp_path, base_text(ports).replace("radius_m = 1.0\n", "first_vertex_bearing_deg = 90.0\nradius_m = 1.0\n", 1)))
    np.testing.assert_allclose(east.offsets[0], [1.0, 0.0, 0.0], atol=1e-12)
    line = load_config(write(tmp_path, base_text(ports).replace('shape = "polygon"\nradius_m = 1.0\n', 'shape = "line"\nspacing_m = 2.0\nrows_heading_deg = 0.0\n', 1)))
    np.testing.assert_allclose(line.offsets[:, :2], [[0.0, -2.0], [0.0, 0.0], [0.0, 2.0]], atol=1e-12)


def test_the_safety_start_and_end_keys_and_their_defaults(tmp_path: Path, ports: dict[str, int]) -> None:
    config = load_config(write(tmp_path, base_text(ports)))
    assert config.assign_slots is True and config.settle_s == 2.0 and config.rest_speed_mps == 0.2
    assert config.safety.min_separation_m == 1.0 and config.safety.separation_action == "land"
    assert config.yaw.max_rate_rad_s == pytest.approx(math.radians(45.0))
    np.testing.assert_allclose(config.leader.sample(0.0)[1], 0.0)  # the circle starts at rest
    np.testing.assert_allclose(config.leader.sample(30.0)[1], 0.0)  # and is at rest at the mission's end
    raw = load_config(write(tmp_path, base_text(ports).replace("phase_deg = 90.0\n", "phase_deg = 90.0\nramp_s = 0.0\n", 1)))
    np.testing.assert_allclose(np.linalg.norm(raw.leader.sample(0.0)[1]), 1.0)  # the paper's (38): full speed
