"""``ftf-offboard check CONFIG --live``: the slot assignment and separations printed from the
vehicles' own positions, heard over real UDP from the built-in simulator (``--gcs-port 0``,
free ports of 127.0.0.1), and one line on stderr when a vehicle is not heard."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from e2e_flights import MIRRORED_GRID_STARTS, write_mirrored_grid_config

from ftf_offboard.ports import free_udp_port_block

pytestmark = pytest.mark.timeout(120)

LIVE_WAIT_S = 20.0
"""The bound given to --live: it returns as soon as every vehicle is placed, so this only
matters when the test would fail."""


def _config(directory: Path, base_port: int, autopilot: str = "px4") -> Path:
    return write_mirrored_grid_config(directory, base_port, autopilot=autopilot)


def _simulator(children: Any, base_port: int, starts: tuple[tuple[float, float, float], ...],
               autopilot: str = "px4") -> None:
    """The built-in simulator in real time, vehicle i sending to base_port + i."""
    positions = ";".join(",".join(f"{c:g}" for c in p) for p in starts)
    child = children.ftf_offboard("sim", "--count", str(len(starts)), "--target-base-port", str(base_port),
                                  "--bind-base-port", str(base_port + 4), "--gcs-port", "0",
                                  f"--initial-positions={positions}", "--autopilot", autopilot)
    line = child.stdout.readline()
    assert line.startswith("ready:"), (line, child.stderr.read() if child.poll() is not None else "")


def _check(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ftf_offboard.cli", "check", "--horizon", "2", *args],
                          capture_output=True, text=True, timeout=100, check=False)


def _live_section(stdout: str) -> list[str]:
    lines = stdout.splitlines()
    return lines[next(i for i, line in enumerate(lines) if line.startswith("live: ")):]


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_live_check_prints_where_the_vehicles_are_and_who_takes_which_slot(children: Any, tmp_path: Path,
                                                                          autopilot: str) -> None:
    """PX4 streams positions unasked; ArduPilot only once asked (the stream requests)."""
    base = free_udp_port_block(8)
    _simulator(children, base, MIRRORED_GRID_STARTS, autopilot)
    result = _check(str(_config(tmp_path, base, autopilot)), "--live", f"{LIVE_WAIT_S:g}")
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    live = _live_section(result.stdout)
    assert live[0].startswith(f"live: 4 of 4 vehicles placed within {LIVE_WAIT_S:g} s"), live[0]
    for i, start in enumerate(MIRRORED_GRID_STARTS):
        match = re.match(rf"  v{i}: \(([-+.\d]+), ([-+.\d]+), ([-+.\d]+)\); nearest v\d at ([.\d]+) m$", live[1 + i])
        assert match, live[1 + i]
        assert np.allclose([float(g) for g in match.groups()[:3]], start, atol=0.05), live[1 + i]
        assert float(match.group(4)) == pytest.approx(3.0, abs=0.05)
    assert re.match(r"  closest pair: v\d–v\d 3\.00 m apart \(safety\.min_separation_m = 1: clear\)$", live[5]), live[5]
    # Each takes the slot above it (the flight in tests/test_e2e_slots.py takes the same ones).
    assert live[6].startswith("  slots from these positions after the takeoff's 1.5 m climb"), live[6]
    assert live[6].endswith("v0 → v2's, v1 → v3's, v2 → v0's, v3 → v1's"), live[6]


def test_a_vehicle_not_heard_and_two_too_close_are_said_and_exit_1(children: Any, tmp_path: Path) -> None:
    base = free_udp_port_block(8)
    _simulator(children, base, ((-1.5, -1.5, 0.0), (-1.0, -1.5, 0.0), (-1.5, 1.5, 0.0)))  # no v3
    result = _check(str(_config(tmp_path, base)), "--live", "3")
    assert result.returncode == 1, result.stderr
    live = _live_section(result.stdout)
    assert live[0].startswith("live: 3 of 4 vehicles placed within 3 s"), live[0]
    assert live[4] == f"  v3: not placed (no heartbeat from system 4 on udpin://127.0.0.1:{base + 3})", live[4]
    assert "closest pair: v0–v1 0.50 m apart (safety.min_separation_m = 1: TOO CLOSE" in live[5], live[5]
    assert "land the formation" in live[5]
    assert live[6] == "  slots: not assigned here, not every vehicle was placed (v3)"
    assert result.stderr.splitlines() == [
        f"ftf-offboard: check --live: 1 of 4 vehicles not placed within 3 s: v3 (no heartbeat from system 4 on "
        f"udpin://127.0.0.1:{base + 3})"]


def test_no_vehicle_heard_is_one_line_and_exit_1(tmp_path: Path) -> None:
    base = free_udp_port_block(4)
    result = _check(str(_config(tmp_path, base)), "--live", "0.5")
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("ftf-offboard: check --live: no vehicle heard within 0.5 s on udpin://127.0.0.1:")
    assert f"udpin://127.0.0.1:{base + 3}" in lines[0]


@pytest.mark.parametrize(("arguments", "message"), [
    (("--live", "--offline"), "--live: listens on the config's links, which --offline leaves alone"),
    (("--live", "0"), "--live: expected a wait in (0, 120] s, got 0"),
    (("--live", "nan"), "--live: expected a wait in (0, 120] s, got nan"),
])
def test_bad_live_arguments_are_one_line_and_exit_2(tmp_path: Path, arguments: tuple[str, ...], message: str) -> None:
    result = _check(str(_config(tmp_path, free_udp_port_block(4))), *arguments)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ftf-offboard: error: {message}"), result.stderr
