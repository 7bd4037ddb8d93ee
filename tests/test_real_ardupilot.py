"""Real ArduPilot Copter SITL (ArduCopter 4.7.0-dev, its own quad physics) in the loop.

These tests start three real ArduPilot instances with ``../shared/ardupilot-sitl/ardupilot-sitl``
(homes 3 m apart along East, real time) and fly ``sitl/ardupilot_sitl_3.toml`` with
``ftf-offboard fly`` on the wall clock, as docs/ardupilot.md tells a user to. They run when that
launcher is present (CI has it) and are skipped with a one-line reason elsewhere.

The instances are started WITHOUT ``--param GUID_OPTIONS=8``: the supervisor itself must set
GUID_OPTIONS bit 3 and read it back, or ArduPilot would read our thrust as a climb rate.
They are started at a free block of instance numbers (``--first K``: TCP 5760+10·K…, MAV_SYSID
K+1…), and the config is rewritten to those ports, system ids and the home of instance K, so
two runs, or a SITL someone left on 5760, cannot cross. One fleet serves the module's flights
(ArduPilot's EKF needs ≈ 41 s before the first one); every instance is stopped at the end.

The module ends with the differential tests of the built-in vehicle's ArduPilot personality
against one real instance of their own (docs/sim.md, "The ArduPilot personality").

Thresholds are what was measured on this build (docs/ardupilot.md, "Measured"): the last 10 s
of the formation max‖e_i‖ 0.050–0.070 m and pairwise-distance error 0.017–0.044 m (two
flights); the bound is issue 7's 0.10 m for both.
"""

from __future__ import annotations

import csv
import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from e2e_flights import what_it_said
from pymavlink import mavutil

from benchmarks.ardupilot_step_response import measure_builtin, measure_real
from benchmarks.real_px4_formation import PX4_SIH, fly, start_px4_fleet, stop_px4_fleet
from benchmarks.step_response import StepFigures
from ftf_offboard.ports import free_tcp_port, free_udp_port_block
from ftf_offboard.run_metrics import formation_series
from ftf_offboard.supervisor.links import SUPERVISOR_SYSTEM_ID

REPO_ROOT = Path(__file__).resolve().parent.parent
ARDUPILOT_SITL = REPO_ROOT.parent / "shared" / "ardupilot-sitl" / "ardupilot-sitl"
CONFIG = REPO_ROOT / "sitl" / "ardupilot_sitl_3.toml"
HOME_LAT_DEG, HOME_LON_DEG = 47.397742, 8.545594
"""The launcher's home of instance 0; instance k's is k·spacing m East of it."""
SPACING_M = 3.0
COUNT = 3

STEADY_ERROR_BOUND_M = 0.10
"""max‖e_i‖ over the last 10 s of the formation phase, from ArduPilot's own telemetry, m
(measured 0.050–0.070 m)."""
PAIR_DISTANCE_BOUND_M = 0.10
"""|‖p_i − p_j‖ − ‖Δ_i − Δ_j‖| over the last 10 s, m (measured at most 0.017–0.044 m)."""
AGENTS_STEADY_ERROR_BOUND_M = 0.12
"""max‖e_i‖ over the last 10 s for the distributed agents, m: measured 0.028–0.079 m in five flights
with the config's measured thrust lag (0 s), 0.034–0.065 m in two with its vertical dead time (0 s)
too. With PX4's 0.05 + 0.05 s the vertical command rang at 5–7 Hz,
clipped at the thrust limits when the agents' samples were 12–16 ms old, and the vehicles sat up to
0.2 m above their slots (0.105–0.287 m; docs/ardupilot.md, "The vertical loop")."""
MIXED_GRAPH = ('[formation.graph]\nedges = [["ap_0", "ap_1", 0.5], ["ap_1", "px4_0", 0.5], ["px4_0", "ap_0", 0.5]]\n'
               'pins = { ap_0 = 1.5, ap_1 = 1.5, px4_0 = 1.5 }')
"""The mixed fleet flies sitl/px4_sitl_3.toml's graph (every vehicle pinned), not the ArduPilot
config's paper path: at the path's far end, pinned only through ap_1 and ap_0, the real PX4
held its slot to 0.18 and 0.25 m over the last 10 s (two flights; the ArduPilot vehicles 0.04–0.13 m),
as three PX4 on the paper's graph do (tests/test_real_px4.py, PAPER_GRAPH): EKF2 wanders more
than ArduPilot's EKF3 on SITL, and a vehicle needs its own pin to follow its estimate's wander."""
MIXED_REAL_ERROR_BOUND_M = 0.15
"""max‖e_i‖ over the last 10 s with one real PX4 among real ArduPilot ones and :data:`MIXED_GRAPH`,
m (measured 0.077 and 0.080 m in two flights, the PX4 vehicle's; 0.062–0.112 m over every 10 s
window after the first 10 s; the ArduPilot vehicles 0.010–0.023 m)."""
METRES_PER_DEGREE_LAT = 111320.0
"""The launchers' metres per degree of latitude (and of longitude × cos latitude)."""
GUIDED_NOGPS = 20
LAND = 9
LOITER = 5
RTL = 6
RETURN_ALTITUDE_CM = 500.0
"""RTL_ALT while the killed supervisor's vehicles are brought back, cm (ArduCopter's default,
15 m, costs a 30 s descent)."""

pytestmark = [
    pytest.mark.real_ardupilot,
    pytest.mark.skipif(not ARDUPILOT_SITL.exists(), reason=f"real ArduPilot SITL not present ({ARDUPILOT_SITL})"),
    pytest.mark.timeout(900),
]


@dataclass
class Fleet:
    directory: Path
    first: int
    config: Path

    def vehicle_port(self, k: int) -> int:
        return 5760 + 10 * (self.first + k)

    def observer_port(self, k: int) -> int:
        """SITL's second MAVLink port (a ground station's) of vehicle k."""
        return 5762 + 10 * (self.first + k)

    def system_id(self, k: int) -> int:
        return self.first + k + 1


def _tcp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _free_first_instance() -> int:
    """An instance number K whose COUNT instances' TCP ports are all free (MAV_SYSID K+1 ≤ 255)."""
    rng = random.Random()
    for _ in range(100):
        first = rng.randrange(10, 250 - COUNT)
        ports = [5760 + 10 * (first + k) + j for k in range(COUNT) for j in range(3)]
        if all(_tcp_free(p) for p in ports):
            return first
    raise RuntimeError("no free block of ArduPilot SITL instance ports")


def _config_for(first: int, directory: Path) -> Path:
    """sitl/ardupilot_sitl_3.toml moved to instances first…first+2: ports, system ids and [origin]
    (the launcher's home of instance ``first``, computed as the launcher does)."""
    text = CONFIG.read_text()
    for k in range(COUNT):
        text = text.replace(f"tcp://127.0.0.1:{5760 + 10 * k}", f"tcp://127.0.0.1:{5760 + 10 * (first + k)}")
        text = text.replace(f"system_id = {k + 1}\n", f"system_id = {first + k + 1}\n")
    lon = HOME_LON_DEG + first * SPACING_M / (METRES_PER_DEGREE_LAT * math.cos(math.radians(HOME_LAT_DEG)))
    text = text.replace(f"lon_deg = {HOME_LON_DEG}", f"lon_deg = {lon:.9f}")
    assert f"lon_deg = {lon:.9f}" in text and f"system_id = {first + COUNT}\n" in text
    path = directory / "ardupilot_sitl_3.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    """Three real ArduPilot SITL instances at a free instance block, GUID_OPTIONS at its default."""
    work = tmp_path_factory.mktemp("ardupilot")
    first = _free_first_instance()
    directory = work / "sitl"
    started = subprocess.run([str(ARDUPILOT_SITL), "start", str(COUNT), "--first", str(first), "--spacing",
                              f"{SPACING_M:g}", "--dir", str(directory)],
                             capture_output=True, text=True, timeout=120, check=False)
    try:
        assert started.returncode == 0, started.stderr
        yield Fleet(directory, first, _config_for(first, work))
    finally:
        subprocess.run([str(ARDUPILOT_SITL), "stop", str(directory)], capture_output=True, timeout=60, check=False)


def _fly(fleet: Fleet, run_dir: Path) -> subprocess.Popen[str]:
    """``ftf-offboard fly`` of the fleet's config, as the real-PX4 tests start it."""
    return fly(run_dir, fleet.config)


def _finish(child: subprocess.Popen[str], timeout_s: float = 400.0) -> int:
    try:
        child.wait(timeout=timeout_s)
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
    return child.returncode


def _wait_for_formation(run_dir: Path, child: subprocess.Popen[str], seconds: float) -> None:
    """Wait until run.json shows the formation phase begun ``seconds`` ago (on the CSV's clock)."""
    deadline = time.monotonic() + 300.0
    while time.monotonic() < deadline:
        assert child.poll() is None, what_it_said(child)
        try:
            series = formation_series(run_dir)
        except (OSError, ValueError, KeyError):
            series = None
        if series is not None and series.tau_s[-1] >= seconds:
            return
        time.sleep(0.5)
    pytest.fail("the formation phase did not last long enough")


class _Observer:
    """A ground station on one vehicle's second SITL port (by default system 250, component 190)."""

    def __init__(self, fleet: Fleet, k: int, source_system: int = 250, source_component: int = 190) -> None:
        self.system_id = fleet.system_id(k)
        self.link = mavutil.mavlink_connection(f"tcp:127.0.0.1:{fleet.observer_port(k)}", source_system=source_system,
                                               source_component=source_component)
        self.link.mav.request_data_stream_send(self.system_id, 1, 0, 10, 1)

    def heartbeat(self, timeout_s: float = 5.0):  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            message = self.link.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if message is not None and message.get_srcSystem() == self.system_id and message.get_srcComponent() == 1:
                return message
        return None

    def set_mode(self, mode: int) -> None:
        self.link.mav.command_long_send(self.system_id, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                        mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, 0, 0, 0, 0, 0)

    def position_enu(self, k: int, timeout_s: float = 10.0) -> tuple[float, float]:
        """Vehicle k's horizontal position from LOCAL_POSITION_NED, in the config's frame (the
        origin at vehicle 0's home, vehicle k's home :data:`SPACING_M`·k East of it), m."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            message = self.link.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if message is not None and message.get_srcSystem() == self.system_id:
                return SPACING_M * k + message.y, message.x
        raise AssertionError(f"no LOCAL_POSITION_NED from vehicle {k} within {timeout_s:g} s")

    def relative_altitude_m(self, timeout_s: float = 10.0) -> float:
        """The vehicle's height above its home from GLOBAL_POSITION_INT, m."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            message = self.link.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.5)
            if message is not None and message.get_srcSystem() == self.system_id:
                return message.relative_alt / 1000.0
        raise AssertionError(f"no GLOBAL_POSITION_INT from system {self.system_id} within {timeout_s:g} s")

    def close(self) -> None:
        self.link.close()


def _clear_start_enu(fleet: Fleet, flying: tuple[int, int], clearance_m: float = 3.0) -> tuple[float, float]:
    """A ground point ``clearance_m`` or more from where real vehicles ``flying`` stand now,
    beside the middle of the two: the earlier flights (a killed supervisor's ArduPilot drifts
    freely) leave them anywhere, once within 1 m of the third vehicle's home."""
    positions = []
    for k in flying:
        try:
            observer = _Observer(fleet, k)
        except ConnectionRefusedError:  # SITL opens its second port once a client took the first:
            positions.append(np.array([SPACING_M * k, 0.0]))  # nothing has flown, it is at home
            continue
        try:
            positions.append(np.array(observer.position_enu(k)))
        finally:
            observer.close()
    middle, across = 0.5 * (positions[0] + positions[1]), positions[1] - positions[0]
    normal = np.array([-across[1], across[0]]) / max(float(np.linalg.norm(across)), 1e-6)
    x, y = middle + clearance_m * normal
    return float(x), float(y)


def _return_and_wait_disarmed(fleet: Fleet, timeout_s: float = 150.0) -> None:
    """Bring every armed vehicle back to where it armed with ArduPilot's RTL from a ground station
    (one standing on the ground lands where it is) and wait until each is disarmed.
    A vehicle the supervisor no longer commands (a killed supervisor's, a pilot's) drifts or holds
    wherever the formation's transient left it, and the module's later flights take off where
    the vehicles stand: left there, two could stand closer than ``safety.min_separation_m`` or
    one outside the geofence, and those flights would end at takeoff."""
    for k in range(COUNT):
        _set_parameter(fleet, k, "RTL_ALT", RETURN_ALTITUDE_CM)
        _set_parameter(fleet, k, "RTL_LOIT_TIME", 0.0)
    observers = [_Observer(fleet, k) for k in range(COUNT)]
    try:
        for observer in observers:
            heartbeat = observer.heartbeat()
            if heartbeat is not None and heartbeat.base_mode & 0x80:
                observer.set_mode(RTL if observer.relative_altitude_m() > 0.5 else LAND)
        deadline = time.monotonic() + timeout_s
        pending = set(range(COUNT))
        while pending and time.monotonic() < deadline:
            for k in list(pending):
                heartbeat = observers[k].heartbeat(2.0)
                if heartbeat is not None and not heartbeat.base_mode & 0x80:
                    pending.discard(k)
                elif heartbeat is not None and heartbeat.custom_mode not in (RTL, LAND):
                    observers[k].set_mode(LAND)
        assert not pending, f"vehicles {sorted(pending)} still armed {timeout_s:g} s after RTL"
    finally:
        for observer in observers:
            observer.close()


def test_formation_on_real_ardupilot(fleet: Fleet, tmp_path: Path) -> None:
    """The config on three real ArduPilot: GUID_OPTIONS set by the supervisor and read back,
    take off, the paper's circle, land, every vehicle disarmed by ArduPilot, exit 0; in the last
    10 s of the formation max‖e_i‖ and every pairwise distance's error within 0.10 m."""
    run_dir = tmp_path / "run"
    child = _fly(fleet, run_dir)
    assert _finish(child) == 0, what_it_said(child)
    summary = json.loads((run_dir / "run.json").read_text())
    vehicles = summary["vehicles"]
    assert {v["role"] for v in vehicles.values()} == {"landed"}, vehicles
    assert all(v["armed"] is False and v["last_mode"] == "LAND" for v in vehicles.values()), vehicles
    assert all(v["parameters"]["GUID_OPTIONS"] == 8.0 for v in vehicles.values()), vehicles
    assert sum("GUID_OPTIONS set to 8 and read back" in e for e in summary["events"]) == COUNT
    assert all(0.2 < v["parameters"]["MOT_THST_HOVER"] < 0.6 for v in vehicles.values())
    assert summary["convergence_monitor"]["findings"] == []
    # the homes 3 m apart along East, as measured from each vehicle's own GLOBAL_POSITION_INT
    origins = np.array([v["origin_enu_m"] for v in vehicles.values()])
    assert np.abs(origins[:, 0] - np.array([0.0, 3.0, 6.0])).max() < 0.1, origins
    assert np.abs(origins[:, 1]).max() < 0.1, origins

    series = formation_series(run_dir)
    tau, worst, positions = series.tau_s, series.worst_error_m, series.positions
    assert tau[-1] > 55.0
    last = tau >= tau[-1] - 10.0
    assert worst[last].max() < STEADY_ERROR_BOUND_M, worst[last].max()
    side = 2.0 * math.sqrt(3.0)         # the triangle of radius 2 m
    names = sorted(positions)
    for a in range(COUNT):
        for b in range(a + 1, COUNT):
            pa, pb = positions[names[a]], positions[names[b]]
            assert np.array_equal(pa[:, 0], pb[:, 0])   # the same ticks
            window = pa[:, 0] >= pa[-1, 0] - 10.0
            gaps = np.linalg.norm(pa[window, 1:] - pb[window, 1:], axis=1)
            assert np.abs(gaps - side).max() < PAIR_DISTANCE_BOUND_M, (names[a], names[b], np.abs(gaps - side).max())


def test_distributed_agents_fly_the_formation_on_real_ardupilot(fleet: Fleet, mosquitto_broker: tuple[str, int],
                                                               tmp_path: Path) -> None:
    """The config with an [mqtt] table (30 s of formation), one ``ftf-offboard agent`` per real
    ArduPilot on a real mosquitto: each knows the others only from the broker, all land
    disarmed with exit 0, each holds its slot over the last 10 s within
    :data:`AGENTS_STEADY_ERROR_BOUND_M`, and they land together (agreed over the bus)."""
    host, port = mosquitto_broker
    config = tmp_path / "agents.toml"
    text = fleet.config.read_text()
    assert "duration_s = 60.0" in text
    config.write_text(text.replace("duration_s = 60.0", "duration_s = 30.0")
                      + f'\n[mqtt]\nbroker = "mqtt://{host}:{port}"\nfleet = "real-ardupilot-agents"\n')
    names = [f"ap_{k}" for k in range(COUNT)]
    agents = {name: subprocess.Popen([sys.executable, "-m", "ftf_offboard.cli", "agent", str(config), "--vehicle", name,
                                      "--out", str(tmp_path / name), "--quiet"], text=True, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, start_new_session=True) for name in names}
    codes = {name: _finish(agent) for name, agent in agents.items()}
    assert codes == dict.fromkeys(names, 0), {name: agent.stderr.read()[-1000:] for name, agent in agents.items()}
    held_s = {}
    for name in names:
        summary = json.loads((tmp_path / name / "run.json").read_text())
        vehicle = summary["vehicles"][name]
        assert vehicle["role"] == "landed" and vehicle["armed"] is False and vehicle["last_mode"] == "LAND", vehicle
        assert summary["convergence_monitor"]["findings"] == [], name
        held_s[name] = summary["settle"]["land_s"] - summary["settle"]["start_s"]
        series = formation_series(tmp_path / name)
        last = series.tau_s >= series.tau_s[-1] - 10.0
        assert series.worst_error_m[last].max() < AGENTS_STEADY_ERROR_BOUND_M, (name, series.worst_error_m[last].max())
    assert max(held_s.values()) - min(held_s.values()) < 0.3, f"the agents landed at different times: {held_s}"


def test_a_mode_change_by_another_client_is_respected(fleet: Fleet, tmp_path: Path) -> None:
    """A ground station on ap_1's second port switches it to LOITER mid-formation: the
    supervisor never commands it again (role pilot, exit 1) and lands the others."""
    run_dir = tmp_path / "pilot"
    child = _fly(fleet, run_dir)
    try:
        _wait_for_formation(run_dir, child, 3.0)
        gcs = _Observer(fleet, 1)
        try:
            for _ in range(5):
                gcs.set_mode(LOITER)
                time.sleep(0.2)
        finally:
            gcs.close()
        assert _finish(child) == 1
        summary = json.loads((run_dir / "run.json").read_text())
        roles = {name: v["role"] for name, v in summary["vehicles"].items()}
        assert roles == {"ap_0": "landed", "ap_1": "pilot", "ap_2": "landed"}, roles
        assert summary["vehicles"]["ap_1"]["last_mode"] == "LOITER"
        reason = summary["vehicles"]["ap_1"]["reason"]
        assert reason.startswith("mode changed to LOITER"), reason
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGINT)
            _finish(child, 120.0)
        _return_and_wait_disarmed(fleet)


def test_a_killed_supervisor_leaves_the_vehicles_level_holding_altitude_and_armed(fleet: Fleet, tmp_path: Path) -> None:
    """What docs/ardupilot.md warns of: ArduPilot has no offboard-loss failsafe in GUIDED_NOGPS.
    The supervisor killed mid-formation (SIGKILL: nothing can land them), each vehicle flies its
    last setpoint for GUID_TIMEOUT (3 s), open loop, then levels and holds whatever altitude that
    left it at, still armed in GUIDED_NOGPS, drifting horizontally with nothing holding it. The
    test brings them back with RTL."""
    run_dir = tmp_path / "killed"
    child = _fly(fleet, run_dir)
    observer = None
    try:
        _wait_for_formation(run_dir, child, 3.0)
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()
        observer = _Observer(fleet, 0)
        deadline = time.monotonic() + 10.0
        samples: list[tuple[float, float, float, float, int, int]] = []
        while time.monotonic() < deadline:
            message = observer.link.recv_match(type=["ATTITUDE", "GLOBAL_POSITION_INT", "HEARTBEAT"], blocking=True,
                                               timeout=0.5)
            if message is None or message.get_srcSystem() != observer.system_id:
                continue
            attitude = observer.link.messages.get("ATTITUDE")
            position = observer.link.messages.get("GLOBAL_POSITION_INT")
            heartbeat = observer.link.messages.get("HEARTBEAT")
            if attitude is not None and position is not None and heartbeat is not None:
                samples.append((time.monotonic(), attitude.roll, attitude.pitch, position.relative_alt / 1000.0,
                                heartbeat.custom_mode, heartbeat.base_mode))
        assert samples, "no telemetry from the vehicle after the supervisor was killed"
        late = [s for s in samples if s[0] >= samples[-1][0] - 3.0]     # from 7 s after the kill on
        assert all(s[4] == GUIDED_NOGPS and s[5] & 0x80 for s in late), "not armed in GUIDED_NOGPS"
        assert max(max(abs(s[1]), abs(s[2])) for s in late) < math.radians(3.0)     # level
        # holding an altitude: which one depends on where the 3 s of the last setpoint took it
        # (measured: ≈ 5 m in one run; on the ground, still armed, in another)
        altitudes = [s[3] for s in late]
        assert max(altitudes) - min(altitudes) < 0.5, altitudes
    finally:
        if observer is not None:
            observer.close()
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
        _return_and_wait_disarmed(fleet)


def test_with_the_gcs_failsafe_on_our_heartbeat_a_killed_supervisors_vehicles_return_and_land(
        fleet: Fleet, tmp_path: Path) -> None:
    """What docs/ardupilot.md advises for a supervisor that may die: ``MAV_GCS_SYSID`` = the
    supervisor's system id and ``FS_GCS_ENABLE`` = 1 (RTL), set from a ground station. Killed
    mid-formation (SIGKILL), the supervisor's HEARTBEAT stops, and FS_GCS_TIMEOUT (5 s) later every
    vehicle switches itself to RTL, flies back to where it armed, lands and disarms."""
    run_dir = tmp_path / "failsafe"
    for k in range(COUNT):
        _set_parameter(fleet, k, "RTL_ALT", RETURN_ALTITUDE_CM)
        _set_parameter(fleet, k, "RTL_LOIT_TIME", 0.0)
        _set_parameter(fleet, k, "MAV_GCS_SYSID", float(SUPERVISOR_SYSTEM_ID))
        _set_parameter(fleet, k, "FS_GCS_ENABLE", 1.0)
    child = _fly(fleet, run_dir)
    observers: list[_Observer] = []
    try:
        _wait_for_formation(run_dir, child, 3.0)
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()
        killed_at = time.monotonic()
        observers = [_Observer(fleet, k) for k in range(COUNT)]
        returned_after_s: dict[int, float] = {}
        disarmed: set[int] = set()
        while len(disarmed) < COUNT and time.monotonic() < killed_at + 150.0:
            for k, observer in enumerate(observers):
                heartbeat = observer.heartbeat(1.0)
                if heartbeat is None:
                    continue
                if heartbeat.custom_mode == RTL:
                    returned_after_s.setdefault(k, time.monotonic() - killed_at)
                if k in returned_after_s and not heartbeat.base_mode & 0x80:
                    disarmed.add(k)
        assert sorted(returned_after_s) == list(range(COUNT)), returned_after_s
        assert all(4.0 <= s <= 12.0 for s in returned_after_s.values()), returned_after_s
        assert disarmed == set(range(COUNT)), f"disarmed {sorted(disarmed)} within 150 s of the kill"
        armed_at = {row["vehicle"]: (float(row["x_m"]), float(row["y_m"]))
                    for row in reversed(list(csv.DictReader((run_dir / "controller.csv").open())))}
        for k, observer in enumerate(observers):
            x, y = observer.position_enu(k)
            home_x, home_y = armed_at[f"ap_{k}"]
            assert math.hypot(x - home_x, y - home_y) < 1.0, (k, (x, y), (home_x, home_y))
    finally:
        for observer in observers:
            observer.close()
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
        _return_and_wait_disarmed(fleet)
        for k in range(COUNT):
            _clear_gcs_failsafe(fleet, k)
            _set_parameter(fleet, k, "FS_GCS_ENABLE", 0.0)
            _set_parameter(fleet, k, "MAV_GCS_SYSID", 255.0)


def _clear_gcs_failsafe(fleet: Fleet, k: int, timeout_s: float = 15.0) -> None:
    """Heartbeats as the supervisor's system from vehicle k's second port until ArduPilot says
    "GCS Failsafe Cleared". What the next ``fly`` does by itself while MAV_GCS_SYSID names it:
    a vehicle whose GCS failsafe fired refuses to arm ("Arm: GCS failsafe on") until it hears its
    GCS again, and with FS_GCS_ENABLE set back to 0 first it would never check again."""
    supervisor = _Observer(fleet, k, SUPERVISOR_SYSTEM_ID, 191)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            supervisor.link.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                               mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavutil.mavlink.MAV_STATE_ACTIVE)
            text = supervisor.link.recv_match(type="STATUSTEXT", blocking=True, timeout=0.5)
            if text is not None and text.get_srcSystem() == supervisor.system_id and "failsafe cleared" in text.text.lower():
                return
        pytest.fail(f"ap_{k}: no 'GCS Failsafe Cleared' within {timeout_s:g} s of our heartbeats")
    finally:
        supervisor.close()


def _set_parameter(fleet: Fleet, k: int, name: str, value: float) -> None:
    """PARAM_SET from a ground station on vehicle k's second port, read back."""
    gcs = _Observer(fleet, k)
    try:
        for _ in range(10):
            gcs.link.mav.param_set_send(gcs.system_id, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            answer = gcs.link.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if answer is not None and answer.param_id == name and abs(answer.param_value - value) < 1e-3:
                return
        pytest.fail(f"{name} did not read back as {value:g}")
    finally:
        gcs.close()


def test_a_refused_arm_is_reported_with_ardupilots_own_words(fleet: Fleet, tmp_path: Path) -> None:
    """ap_2's pre-arm check fails (BATT_ARM_VOLT above its battery's voltage): the flight fails
    in the arm phase naming ap_2, ArduPilot's STATUSTEXT is in the events under ap_2's name, the
    vehicles that did arm are landed (disarmed), exit 1."""
    _set_parameter(fleet, 2, "BATT_ARM_VOLT", 50.0)
    run_dir = tmp_path / "refused"
    try:
        child = _fly(fleet, run_dir)
        assert _finish(child, 200.0) == 1
    finally:
        _set_parameter(fleet, 2, "BATT_ARM_VOLT", 0.0)
    summary = json.loads((run_dir / "run.json").read_text())
    assert summary["failure"].startswith("not every vehicle armed within 5 s, last answer: ap_2 "), summary["failure"]
    said = [e for e in summary["events"] if " ap_2 says: " in e]
    assert any("Battery" in e and ("PreArm" in e or "Arm" in e) for e in said), said
    roles = {name: v["role"] for name, v in summary["vehicles"].items()}
    assert roles == {"ap_0": "landed", "ap_1": "landed", "ap_2": "idle"}, roles
    assert all(v["armed"] is False for v in summary["vehicles"].values())


def test_a_mixed_fleet_of_real_ardupilot_and_real_px4(fleet: Fleet, tmp_path: Path) -> None:
    """ap_0 and ap_1 real ArduPilot over TCP, and the third vehicle a real PX4 v1.16 (SIH) over
    UDP, homed 3 m beside where ap_0 and ap_1 stand, on :data:`MIXED_GRAPH`: one formation, one
    law, each vehicle through its own adapter (GUIDED_NOGPS and GUID_OPTIONS on ArduPilot,
    OFFBOARD on PX4), all on the wall clock at real time; all land and disarm, exit 0, no
    convergence-monitor finding, and the formation holds."""
    if not PX4_SIH.exists():
        pytest.skip(f"real PX4 SITL not present ({PX4_SIH})")
    text = fleet.config.read_text()
    third = text.index('[[vehicles]]\nname = "ap_2"')
    end = text.index("[formation]")
    config = tmp_path / "mixed.toml"
    mixed = (text[:third] + '[[vehicles]]\nname = "px4_0"\nurl = "udpin://127.0.0.1:14540"\nsystem_id = 1\n'
             'autopilot = "px4"\n\n' + text[end:])
    graph = mixed.index("[formation.graph]")
    config.write_text(mixed[:graph] + MIXED_GRAPH + mixed[mixed.index("\n\n", graph):])
    x, y = _clear_start_enu(fleet, (0, 1))
    metres_per_degree_lon = METRES_PER_DEGREE_LAT * math.cos(math.radians(HOME_LAT_DEG))
    home = {"PX4_HOME_LAT": f"{HOME_LAT_DEG + y / METRES_PER_DEGREE_LAT:.9f}",
            "PX4_HOME_LON": f"{HOME_LON_DEG + (fleet.first * SPACING_M + x) / metres_per_degree_lon:.9f}"}
    px4 = start_px4_fleet(tmp_path / "px4", count=1, spacing_m=None, environment=home)
    try:
        run_dir = tmp_path / "run"
        child = fly(run_dir, config)
        assert _finish(child) == 0, what_it_said(child)
    finally:
        stop_px4_fleet(px4)
    summary = json.loads((run_dir / "run.json").read_text())
    vehicles = summary["vehicles"]
    assert {v["role"] for v in vehicles.values()} == {"landed"}, vehicles
    assert vehicles["ap_0"]["last_mode"] == "LAND" and vehicles["ap_1"]["last_mode"] == "LAND", vehicles
    assert all(v["armed"] is False for v in vehicles.values()), vehicles
    assert summary["convergence_monitor"]["findings"] == []
    series = formation_series(run_dir)
    last = series.tau_s >= series.tau_s[-1] - 10.0
    assert series.worst_error_m[last].max() < MIXED_REAL_ERROR_BOUND_M, series.worst_error_m[last].max()


def test_a_vehicle_lost_mid_formation_leaves_and_the_others_fly_on(fleet: Fleet, tmp_path: Path) -> None:
    """ap_2's SITL process is killed mid-formation (its TCP connection drops; the link keeps
    trying to connect again): ap_2 leaves as lost after the telemetry timeout, ap_0 and ap_1
    (still connected to the pinned ap_0) finish the formation and land, exit 1. Last of the
    fleet's tests: the fleet has two instances afterwards."""
    run_dir = tmp_path / "lost"
    child = _fly(fleet, run_dir)
    try:
        _wait_for_formation(run_dir, child, 3.0)
        pids = (fleet.directory / "pids").read_text().split()
        os.kill(int(pids[2]), signal.SIGKILL)       # instance first+2, started by the fixture
        assert _finish(child) == 1
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
    summary = json.loads((run_dir / "run.json").read_text())
    vehicles = summary["vehicles"]
    assert vehicles["ap_2"]["role"] == "lost" and vehicles["ap_2"]["reason"].startswith("telemetry "), vehicles
    assert vehicles["ap_0"]["role"] == "landed" and vehicles["ap_1"]["role"] == "landed", vehicles
    assert summary["outcome"] == "end of the trajectory", summary["outcome"]
    assert summary["results"]["vehicles"]["ap_0"]["flew_until_s"] > 55.0


# -- the built-in ArduPilot personality against the real SITL ----------------------------------------
# Differential tests, as tests/sim/test_px4_inner_loop.py is for PX4: the same MAVLink clients fly
# one real instance of their own (a free instance number, real time) and ``ftf-offboard sim
# --autopilot ardupilot``; the figures must agree (docs/sim.md, "The ArduPilot personality").

TOLERANCE_S = {"roll": (0.02, 0.03, 0.04), "pitch": (0.02, 0.03, 0.04), "yaw": (0.06, 0.1, 0.1)}
"""How close the built-in ardupilot loop's 10/63/90 % times must be to real ArduCopter's, s
(measured differences: roll/pitch ≤ 0.015 s, yaw ≤ 0.09 s)."""
TOLERANCE_OVERSHOOT = {"roll": 0.03, "pitch": 0.03, "yaw": 0.12}
"""Overshoot tolerance (real: 0.5–0.8 % roll/pitch, 9.5 % yaw, which the first-order model lacks)."""


def _differences(axis: str, real: StepFigures, sim: StepFigures) -> list[str]:
    out = [f"{name}: real {getattr(real, name):.3f} s, sim {getattr(sim, name):.3f} s"
           for name, tolerance in zip(("t10_s", "t63_s", "t90_s"), TOLERANCE_S[axis])
           if not abs(getattr(real, name) - getattr(sim, name)) <= tolerance]
    if not abs(real.overshoot - sim.overshoot) <= TOLERANCE_OVERSHOOT[axis]:
        out.append(f"overshoot: real {real.overshoot:.3f}, sim {sim.overshoot:.3f}")
    return out


def _free_instance() -> int:
    """A SITL instance number K whose ports 5760+10K..5762+10K are free."""
    for first in range(60, 250):
        ports = [5760 + 10 * first + j for j in range(3)]
        free = True
        for port in ports:
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                try:
                    s.bind(("127.0.0.1", port))
                except OSError:
                    free = False
        if free:
            return first
    raise RuntimeError("no free ArduPilot SITL instance")


def test_builtin_ardupilot_loop_matches_real_arducopter_and_px4s_loop_does_not() -> None:
    """Real ArduCopter SITL (one instance, real time) and the built-in personality (lockstep) flown
    by the same step client; the personality with PX4's inner loop is measured too, to show the
    comparison can tell loops apart."""
    real = measure_real(_free_instance())
    builtin = measure_builtin("ardupilot")
    for axis in ("roll", "pitch", "yaw"):
        assert _differences(axis, getattr(real, axis), getattr(builtin, axis)) == [], axis
    assert builtin.climb_m == pytest.approx(real.climb_m, rel=0.15)
    assert builtin.hover_thrust == pytest.approx(real.hover_thrust, abs=0.01)
    px4_loop = measure_builtin("px4")
    assert _differences("roll", real.roll, px4_loop.roll), "PX4's loop is not ArduPilot's: the comparison must see it"


class _Probe:
    """A ground station on one vehicle's TCP port, flying a fixed script on the wall clock."""

    def __init__(self, port: int, timeout_s: float) -> None:
        self.link = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=245, source_component=190)
        heartbeat = self.link.wait_heartbeat(timeout=timeout_s)
        assert heartbeat is not None, f"no HEARTBEAT on TCP {port}"
        self.system = self.link.target_system
        self.heartbeat: Any = heartbeat
        self.z_up_m = 0.0
        self.vz_up_mps = 0.0
        self.pitch_rad = 0.0
        self.types: set[str] = set()
        self.texts: list[str] = []

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            message = self.link.recv_match(blocking=True, timeout=max(0.0, min(0.02, end - time.monotonic())))
            while message is not None:
                kind = message.get_type()
                self.types.add(kind)
                if kind == "HEARTBEAT" and message.get_srcSystem() == self.system:
                    self.heartbeat = message
                elif kind == "LOCAL_POSITION_NED":
                    self.z_up_m, self.vz_up_mps = -message.z, -message.vz
                elif kind == "ATTITUDE":
                    self.pitch_rad = message.pitch
                elif kind == "STATUSTEXT":
                    self.texts.append(message.text)
                message = self.link.recv_match(blocking=False)
            if time.monotonic() >= end:
                return

    def fields(self) -> tuple[int, int, int]:
        self.pump(1.2)
        return self.heartbeat.base_mode, self.heartbeat.custom_mode, self.heartbeat.system_status

    def command(self, command: int, *params: float) -> None:
        values = list(params) + [0.0] * (7 - len(params))
        self.link.mav.command_long_send(self.system, 1, command, 0, *values)

    def fly(self, seconds: float, pitch_rad: float, thrust: float) -> None:
        end = time.monotonic() + seconds
        q = [math.cos(pitch_rad / 2), 0.0, math.sin(pitch_rad / 2), 0.0]
        while time.monotonic() < end:
            self.link.mav.set_attitude_target_send(0, self.system, 1, 0b111, q, 0.0, 0.0, 0.0, thrust)
            self.pump(0.02)


def behaviour(port: int, timeout_s: float) -> dict[str, Any]:
    """Boot, streams, GUIDED_NOGPS, arm, the climb-rate meaning of thrust, GUID_TIMEOUT, LAND."""
    probe = _Probe(port, timeout_s)
    try:
        probe.pump(3.0)
        out: dict[str, Any] = {"unrequested": probe.types - {"BAD_DATA"}, "boot": probe.fields()}
        for message_id in (30, 32):
            probe.command(511, message_id, 20000)
        deadline = time.monotonic() + timeout_s
        while "LOCAL_POSITION_NED" not in probe.types and time.monotonic() < deadline:
            probe.pump(0.5)
        probe.command(176, 1, 9)
        probe.pump(0.5)
        probe.command(400, 1)
        probe.pump(1.0)
        out["arm_in_land"] = [t for t in probe.texts if t.startswith("Arm")]
        probe.link.mav.set_mode_send(probe.system, 1, 20)
        out["guided_nogps"] = probe.fields()
        for _ in range(20):
            probe.command(400, 1)
            probe.fly(0.5, 0.0, 0.5)
            if probe.heartbeat.base_mode & 128:
                break
        out["armed_on_ground"] = probe.fields()
        probe.fly(6.0, 0.0, 0.75)
        out["flying"] = probe.fields()
        probe.fly(3.0, 0.0, 0.5)
        z_before = probe.z_up_m
        probe.fly(2.0, 0.0, 0.5)
        out["hold_drift_m"] = probe.z_up_m - z_before
        probe.fly(2.5, 0.0, 0.25)
        out["descent_mps"] = probe.vz_up_mps
        probe.fly(2.0, 0.0, 0.5)
        probe.fly(1.0, math.radians(-5.0), 0.5)
        levelled = []
        start = time.monotonic()
        while time.monotonic() - start < 5.0:
            probe.pump(0.05)
            levelled.append((time.monotonic() - start, abs(math.degrees(probe.pitch_rad))))
        out["levelled_after_s"] = next(t for t, pitch in levelled if pitch < 1.0)
        out["after_timeout"] = probe.fields()
        probe.command(176, 1, 9)
        out["land"] = probe.fields()
        deadline = time.monotonic() + 40.0
        while probe.heartbeat.base_mode & 128 and time.monotonic() < deadline:
            probe.pump(0.5)
        out["landed"] = probe.fields()
        out["texts"] = [t for t in probe.texts if t in ("Arming motors", "Disarming motors")]
        return out
    finally:
        probe.link.close()


def test_builtin_ardupilot_mode_sequence_and_thrust_semantics_match_real_arducopter() -> None:
    """The same probe on real ArduCopter SITL (GUID_OPTIONS at its default 0) and on ``ftf-offboard
    sim --autopilot ardupilot``: the HEARTBEAT of each phase, the refusal, the streams nobody
    asked for, thrust as a climb rate (0.5 holds, 0.25 descends at half WPNAV_SPEED_DN),
    GUID_TIMEOUT's levelling 3 s after the last setpoint, LAND's disarm."""
    first = _free_instance()
    started = subprocess.run([str(ARDUPILOT_SITL), "start", "1", "--first", str(first)], capture_output=True,
                             text=True, timeout=120, check=True)
    directory = started.stdout.strip().splitlines()[-1]
    try:
        real = behaviour(5760 + 10 * first, 120.0)
    finally:
        subprocess.run([str(ARDUPILOT_SITL), "stop", directory], capture_output=True, timeout=60, check=False)
    udp, tcp = free_udp_port_block(2), free_tcp_port()
    sim = subprocess.Popen([sys.executable, "-m", "ftf_offboard.cli", "sim", "--autopilot", "ardupilot",
                            "--tcp-base-port", str(tcp), "--target-base-port", str(udp), "--bind-base-port",
                            str(udp + 1)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           start_new_session=True, env={**os.environ, "PYTHONPATH": str(REPO_ROOT)})
    try:
        assert sim.stdout is not None and sim.stdout.readline().startswith("ready:")
        builtin = behaviour(tcp, 10.0)
    finally:
        os.killpg(sim.pid, signal.SIGTERM)
        sim.wait(10)
    mismatches = [f"{phase}: real {real[phase]}, built-in {builtin[phase]}"
                  for phase in ("boot", "guided_nogps", "armed_on_ground", "flying", "after_timeout", "land", "landed",
                                "arm_in_land", "texts") if builtin[phase] != real[phase]]
    assert mismatches == [], (mismatches, real, builtin)
    assert real["arm_in_land"] == ["Arm: LAND mode not armable"]
    assert real["texts"] == ["Arming motors", "Disarming motors"]
    assert builtin["unrequested"] <= real["unrequested"] <= {"HEARTBEAT", "STATUSTEXT", "PARAM_VALUE", "TIMESYNC"}
    assert abs(real["hold_drift_m"]) < 0.2 and abs(builtin["hold_drift_m"]) < 0.2, (real, builtin)
    assert builtin["descent_mps"] == pytest.approx(real["descent_mps"], abs=0.1), (real, builtin)
    assert builtin["levelled_after_s"] == pytest.approx(real["levelled_after_s"], abs=0.4), (real, builtin)
