"""docs/config.md stays true: its TOML examples parse, the minimal one loads, and every key the
loader reads in a table is documented."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from ftf_offboard.config import parse_config

DOC = Path(__file__).resolve().parents[1] / "docs" / "config.md"
BLOCKS = re.findall(r"```toml\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)


@pytest.mark.parametrize("block", BLOCKS, ids=[f"block{k}" for k in range(len(BLOCKS))])
def test_every_toml_example_parses(block: str) -> None:
    tomllib.loads(block)


def test_the_minimal_example_is_a_complete_config() -> None:
    minimal = next(b for b in BLOCKS if "[[vehicles]]" in b)
    config = parse_config(tomllib.loads(minimal), "minimal.toml")
    assert config.names == ("a", "b") and config.gains.kp == 3.5


def test_every_key_of_the_schema_is_documented() -> None:
    text = DOC.read_text(encoding="utf-8")
    documented = set(re.findall(r"^\| `([a-z_0-9]+)` \|", text, flags=re.M))
    schema_keys = {
        "takeoff_altitude_m", "duration_s", "log_dir", "lat_deg", "lon_deg", "alt_m", "name", "url", "system_id",
        "component_id", "autopilot", "hover_thrust", "min_thrust", "max_thrust", "max_tilt_deg", "origin_enu_m",
        "shape", "radius_m", "spacing_m", "first_vertex_bearing_deg", "rows_heading_deg", "heading_deg", "columns", "edges", "topology", "weight", "pins",
        "scheme", "rate_hz", "kp", "kd", "alpha1", "alpha1_prime", "max_accel_mps2", "min_vertical_accel_mps2",
        "policy", "geofence_min_m", "geofence_max_m", "min_altitude_m", "max_speed_mps", "telemetry_timeout_s",
        "on_disconnect", "broker", "fleet", "prefix", "password_env", "password_file", "ca_file", "cert_file",
        "key_file", "signing_key_env", "signing_key_file", "preset", "delay_s", "tilt_time_constant_s",
        "thrust_time_constant_s", "thrust_delay_s", "drag_per_s", "predict", "enabled", "rho1", "rho2", "rho3", "alpha",
        "max_disturbance_mps2", "tolerance_m", "deadline_s", "saturation_window_s", "saturation_fraction", "action",
        "assign_slots", "ramp_s", "settle_s", "rest_speed_mps", "min_separation_m", "separation_action",
        "max_rate_deg_s", "start_at_full_speed", "telemetry_streams",
    }
    assert schema_keys - documented == set()
