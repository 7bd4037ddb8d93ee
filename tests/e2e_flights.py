"""Helpers of the end-to-end tests: the built-in simulator and ``ftf-offboard fly`` as child
processes over real UDP on 127.0.0.1, a config written for the test's own ports, and readers for
a run's logs. Every process is started through the ``children`` fixture, which stops it.
"""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import socket
import subprocess
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from ftf_offboard.run_metrics import FormationSeries, formation_series

SECTION4 = Path(__file__).resolve().parents[1] / "ftf_offboard" / "data" / "section4.toml"
INITIAL_POSITIONS = "-5,2,1;2,-4,0;1,3,0"
"""The paper's (39), as the simulator's --initial-positions."""
SUPERVISOR_SYSTEM_ID = 245
SPEED_OUTSIDE_LOCKSTEP = 4
"""While no vehicle streams (connecting, landing) the simulator runs this many times faster than
real time; the supervisor's vehicle clock follows it."""
WAIT_LIMIT_S = 200.0
"""Guard against a hung child: how long a test waits for a log condition before failing."""
STARVED_STOP_S = (0.02, 0.06)
"""Range of each SIGSTOP of a starved process, s (uniform, seeded)."""
STARVED_PERIOD_S = 0.08
"""One SIGSTOP per this period, s: a starved process runs about half the time."""


def what_it_said(child: subprocess.Popen[str], limit: int = 2000) -> str:
    """The end of an exited child's stdout and stderr, for an assertion's message: ``fly``
    reports its outcome and failure on stdout (``--quiet`` only drops the live display)."""
    if child.poll() is None:
        return "still running"
    out = child.stdout.read() if child.stdout else ""
    err = child.stderr.read() if child.stderr else ""
    return f"exit {child.returncode}; stdout: {out[-limit:]!r}; stderr: {err[-limit:]!r}"


def write_config(directory: Path, target_base_port: int, *, duration_s: float, leader_altitude_m: float = 5.0,
                 vehicle_ports: list[int] | None = None, mqtt: tuple[str, int, str] | None = None) -> Path:
    """The Section 4 config with vehicle i on udpin 127.0.0.1:(vehicle_ports[i] or base+i), and
    with ``mqtt = (host, port, fleet)`` an ``[mqtt]`` table for that broker and fleet."""
    text = SECTION4.read_text()
    ports = vehicle_ports or [target_base_port + i for i in range(3)]
    for i, port in enumerate(ports):
        text = text.replace(f"udpin://127.0.0.1:{14540 + i}", f"udpin://127.0.0.1:{port}")
    text = text.replace("duration_s = 40.0", f"duration_s = {duration_s}")
    text = text.replace("center = [0.0, 0.0, 5.0]", f"center = [0.0, 0.0, {leader_altitude_m}]")
    assert "[origin]" in text, "the embedded config names the simulator's world origin"
    if mqtt is not None:
        host, port, fleet = mqtt
        text += f'\n[mqtt]\nbroker = "mqtt://{host}:{port}"\nfleet = "{fleet}"\n'
    path = directory / "flight.toml"
    path.write_text(text)
    return path


MIRRORED_GRID_STARTS = ((-1.5, -1.5, 0.0), (1.5, -1.5, 0.0), (-1.5, 1.5, 0.0), (1.5, 1.5, 0.0))
"""v0 and v1 start south, v2 and v3 north of the 2-column grid of :func:`write_mirrored_grid_config`,
whose first row (v0, v1) is the north one: the file's order would send them across each other."""
MIRRORED_GRID_SPACING_M = 3.0


def write_mirrored_grid_config(directory: Path, base_port: int, *, autopilot: str = "px4", mission: str = "",
                               formation: str = "", tables: str = "") -> Path:
    """Four vehicles v0..v3 on udpin 127.0.0.1:base_port + i in a 2-column grid, ring graph, the
    leader holding at 2 m, a 1 m minimum separation; ``mission``, ``formation`` (lines) and
    ``tables`` (whole tables) are added to the file as given."""
    vehicles = "".join(f'[[vehicles]]\nname = "v{i}"\nurl = "udpin://127.0.0.1:{base_port + i}"\nsystem_id = {i + 1}\n'
                       f'autopilot = "{autopilot}"\n\n' for i in range(4))
    path = directory / "mirrored.toml"
    path.write_text(f"""[mission]
takeoff_altitude_m = 1.5
{mission}
[origin]
lat_deg = 47.397742
lon_deg = 8.545594
alt_m = 488.0

{vehicles}[formation]
shape = "grid"
spacing_m = {MIRRORED_GRID_SPACING_M}
columns = 2
{formation}
[formation.graph]
topology = "ring"
pins = {{ v0 = 1.0, v3 = 1.0 }}

[leader]
kind = "hold"
position = [0.0, 0.0, 2.0]

{tables}[safety]
min_separation_m = 1.0
""")
    return path


def start_simulator(children: Any, target_base_port: int, bind_base_port: int, *, one_port: bool = False,
                    signing_key: str | None = None, params: tuple[str, ...] = (), inner_loop: str = "paper") -> Any:
    """The built-in simulator, 3 vehicles at (39), lockstep at 50 Hz (and 4× real time while
    nothing streams), the paper's inner loop unless ``inner_loop`` says ``px4`` (these flights
    check the paper's law end to end, so the vehicle flies the attitude law (27) the law
    assumes); returns once it is bound.
    ``one_port``: every vehicle sends to ``target_base_port`` (PX4 instances beyond 10 do).
    ``signing_key``: 64 hex digits, the vehicles sign and check MAVLink 2 signatures.
    ``params``: ``NAME=VALUE`` parameters set on every vehicle."""
    child = children.ftf_offboard(
        "sim", "--count", "3", "--target-base-port", str(target_base_port), "--bind-base-port",
        str(bind_base_port), "--gcs-port", "0", f"--initial-positions={INITIAL_POSITIONS}", "--lockstep", "--lockstep-period", "0.02",
        "--speed", str(SPEED_OUTSIDE_LOCKSTEP), "--inner-loop", inner_loop,
        *(["--single-target-port"] if one_port else []),
        *(["--signing-key", signing_key] if signing_key else []),
        *(argument for param in params for argument in ("--param", param)))
    line = child.stdout.readline()
    assert line.startswith("ready:"), (line, child.stderr.read() if child.poll() is not None else "")
    return child


def start_flight(children: Any, config: Path, run_dir: Path) -> Any:
    """``ftf-offboard fly CONFIG --clock vehicle --out RUN_DIR --quiet`` as a child."""
    return children.ftf_offboard("fly", str(config), "--clock", "vehicle", "--out", str(run_dir), "--quiet")


def starve(child: subprocess.Popen[str], stop: threading.Event) -> None:
    """SIGSTOP ``child`` for :data:`STARVED_STOP_S` of every :data:`STARVED_PERIOD_S` until
    ``stop`` is set or it exits, as a machine whose other work takes the CPU would; it always
    ends with the child continued."""
    pattern = random.Random(11)
    try:
        while not stop.is_set() and child.poll() is None:
            os.kill(child.pid, signal.SIGSTOP)
            pause_s = pattern.uniform(*STARVED_STOP_S)
            time.sleep(pause_s)
            os.kill(child.pid, signal.SIGCONT)
            time.sleep(STARVED_PERIOD_S - pause_s)
    except ProcessLookupError:
        return
    finally:
        if child.poll() is None:
            os.kill(child.pid, signal.SIGCONT)


def fly_starved(child: subprocess.Popen[str], timeout_s: float = 300.0) -> tuple[int, str]:
    """Starve ``child`` (:func:`starve`) from now until it exits; its exit code and stderr.
    It is always continued, and killed by the caller's fixture if it outlives ``timeout_s``."""
    stop = threading.Event()
    starver = threading.Thread(target=starve, args=(child, stop), daemon=True)
    starver.start()
    try:
        _, stderr = child.communicate(timeout=timeout_s)
    finally:
        stop.set()
        starver.join(timeout=5)
    return child.returncode, stderr


def starved_flight_landed(run_dir: Path) -> FormationSeries:
    """Assert a starved flight landed every vehicle disarmed with no convergence-monitor finding
    and really was starved (tick gaps above 50 ms at the 99th percentile of its formation);
    return its formation series."""
    summary = json.loads((run_dir / "run.json").read_text())
    assert {v["role"] for v in summary["vehicles"].values()} == {"landed"}, summary["vehicles"]
    assert all(v["armed"] is False for v in summary["vehicles"].values())
    assert summary["convergence_monitor"]["findings"] == []
    series = formation_series(run_dir)
    assert np.percentile(np.diff(series.tau_s[series.tau_s >= 2.0]), 99) > 0.05, "the supervisor was not starved"
    return series


def csv_rows(run_dir: Path) -> list[dict[str, str]]:
    """The rows of controller.csv written so far (a partial last line is dropped)."""
    path = run_dir / "controller.csv"
    if not path.exists():
        return []
    lines = path.read_text().splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]
    return list(csv.DictReader(lines))


def wait_for_rows(run_dir: Path, condition: Callable[[list[dict[str, str]]], bool], child: Any) -> list[dict[str, str]]:
    """Poll controller.csv (flushed every second) until ``condition(rows)`` holds."""
    deadline = time.monotonic() + WAIT_LIMIT_S
    while time.monotonic() < deadline:
        rows = csv_rows(run_dir)
        if condition(rows):
            return rows
        assert child.poll() is None, f"flight ended early: {child.stderr.read()}"
        time.sleep(0.2)
    raise AssertionError("the flight never reached the awaited state")


def formation_converged(rows: list[dict[str, str]], threshold_m: float = 0.05) -> bool:
    """True once the last formation tick of every commanded vehicle has ‖e_i‖ < threshold."""
    last: dict[str, float] = {}
    for row in rows:
        if row["phase"] == "formation" and row["role"] == "commanded" and row["ex_m"] != "nan":
            last[row["vehicle"]] = sum(float(row[k]) ** 2 for k in ("ex_m", "ey_m", "ez_m")) ** 0.5
    return len(last) == 3 and max(last.values()) < threshold_m


def in_formation(rows: list[dict[str, str]]) -> bool:
    return any(row["phase"] == "formation" for row in rows)


def finish(child: Any, timeout_s: float = WAIT_LIMIT_S) -> tuple[int, str]:
    """Wait (at most ``timeout_s`` of wall time) for the flight to end; its exit code and stderr."""
    _, stderr = child.communicate(timeout=timeout_s)
    return child.returncode, stderr


def run_summary(run_dir: Path) -> dict[str, Any]:
    return json.loads((run_dir / "run.json").read_text())


def tlog_messages(path: Path) -> list[Any]:
    """Every message of a .tlog, read with pymavlink (the format MAVProxy writes)."""
    log = mavutil.mavlink_connection(str(path))
    messages = []
    while (message := log.recv_match()) is not None:
        messages.append(message)
    return messages


PX4_UNREAD_STREAMS = frozenset({
    "ATTITUDE_QUATERNION", "GPS_RAW_INT", "VFR_HUD", "ATTITUDE_TARGET", "POSITION_TARGET_LOCAL_NED", "ALTITUDE",
    "HIGHRES_IMU", "ODOMETRY", "DISTANCE_SENSOR", "SERVO_OUTPUT_RAW", "SCALED_PRESSURE", "ESTIMATOR_STATUS",
    "VIBRATION",
})
"""What ``telemetry_streams = "needed"`` stops on PX4, by name, written out here rather than read
from the adapter (the built-in vehicle produces the first six)."""
STREAMS_SETTLED_AFTER_MS = 3000
"""Vehicle time after a vehicle's first position sample by which the stream requests have taken
effect (they go out as soon as its heartbeat is heard, and again every 2 s while connecting)."""


def stream_rates(messages: list[Any], system_id: int) -> tuple[set[str], dict[str, float]]:
    """A vehicle's message names in its .tlog ``messages`` before :data:`STREAMS_SETTLED_AFTER_MS`,
    and after it each name's rate, Hz (its count over the span of LOCAL_POSITION_NED's
    time_boot_ms)."""
    own = [m for m in messages if m.get_srcSystem() == system_id and m.get_type() != "BAD_DATA"]
    first_ms = next(m.time_boot_ms for m in own if m.get_type() == "LOCAL_POSITION_NED")
    split = next(k for k, m in enumerate(own) if m.get_type() == "LOCAL_POSITION_NED"
                 and m.time_boot_ms >= first_ms + STREAMS_SETTLED_AFTER_MS)
    after = own[split:]
    positions = [m.time_boot_ms for m in after if m.get_type() == "LOCAL_POSITION_NED"]
    span_s = (positions[-1] - positions[0]) / 1000.0
    counts = Counter(m.get_type() for m in after)
    return {m.get_type() for m in own[:split]}, {name: count / span_s for name, count in counts.items()}


class LinkCutter:
    """A UDP relay between one simulated vehicle and the supervisor that can be cut: link loss.

    The vehicle sends to ``vehicle_side_port`` (its target port); the relay forwards to the
    supervisor's ``supervisor_port`` from its own socket and carries the answers back.
    """

    def __init__(self, vehicle_side_port: int, supervisor_port: int) -> None:
        self._vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._vehicle_side.bind(("127.0.0.1", vehicle_side_port))
        self._supervisor_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._supervisor_side.bind(("127.0.0.1", 0))
        self._supervisor = ("127.0.0.1", supervisor_port)
        self._vehicle: tuple[str, int] | None = None
        self._cut = threading.Event()
        self._stop = threading.Event()
        for sock in (self._vehicle_side, self._supervisor_side):
            sock.settimeout(0.05)
        self._threads = [threading.Thread(target=self._pump, args=(True,), daemon=True),
                         threading.Thread(target=self._pump, args=(False,), daemon=True)]
        for thread in self._threads:
            thread.start()

    def _pump(self, from_vehicle: bool) -> None:
        source = self._vehicle_side if from_vehicle else self._supervisor_side
        while not self._stop.is_set():
            try:
                data, address = source.recvfrom(65536)
            except (socket.timeout, OSError):
                continue
            if self._cut.is_set():
                continue
            if from_vehicle:
                self._vehicle = address
                self._supervisor_side.sendto(data, self._supervisor)
            elif self._vehicle is not None:
                self._vehicle_side.sendto(data, self._vehicle)

    def cut(self) -> None:
        """Drop everything from now on, both ways."""
        self._cut.set()

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(1.0)
        self._vehicle_side.close()
        self._supervisor_side.close()
