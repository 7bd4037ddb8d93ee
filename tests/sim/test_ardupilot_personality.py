"""The built-in vehicle's ArduPilot personality (``ftf-offboard sim --autopilot ardupilot``) on the
wire, over TCP as ArduPilot SITL serves it, to a plain pymavlink client: identity, streams,
parameters, the mode/arming sequence with ArduPilot's base_mode/system_status and STATUSTEXT,
both thrust semantics of GUIDED_NOGPS and GUID_TIMEOUT (against the ground truth)."""

from __future__ import annotations

import math
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.frames import attitude_quaternion_ned
from ftf_offboard.ports import free_tcp_port, free_udp_port_block
from ftf_offboard.sim import SwarmOptions
from ftf_offboard.sim.ardupilot_inner import HOVER_THRUST
from tests.sim.conftest import GCS_COMPONENT_ID, GCS_SYSTEM_ID, Client, SwarmThread

GUIDED_NOGPS, LAND, STABILIZE = 20, 9, 0
FAILED = mavlink.MAV_RESULT_FAILED
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


class TcpClient(Client):
    """The pymavlink ground station on the vehicle's TCP port (ArduPilot SITL's serial0)."""

    def __init__(self, port: int, target_system: int = 1) -> None:
        self.connection = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=GCS_SYSTEM_ID,
                                                     source_component=GCS_COMPONENT_ID)
        self.target_system = target_system
        self.mav = self.connection.mav
        self.last: dict[str, Any] = {}


@contextmanager
def ardupilot_vehicle(**overrides: Any) -> Iterator[tuple[SwarmThread, TcpClient]]:
    """One ArduPilot-personality vehicle listening on a free TCP port, and a client on it."""
    udp = free_udp_port_block(2)
    options = SwarmOptions(target_base_port=udp, bind_base_port=udp + 1, autopilot="ardupilot",
                           tcp_base_port=free_tcp_port(), **overrides)
    thread = SwarmThread(options)
    thread.start()
    client = TcpClient(options.tcp_port(0) or 0)
    try:
        yield thread, client
    finally:
        client.close()
        thread.stop()


def _heartbeat(client: TcpClient, condition: Any = None, timeout: float = 5.0) -> Any:
    return client.wait("HEARTBEAT", timeout, condition)


def _fields(heartbeat: Any) -> tuple[int, int, int]:
    return heartbeat.base_mode, heartbeat.custom_mode, heartbeat.system_status


def _statustexts(client: TcpClient, seconds: float) -> list[str]:
    texts, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        message = client.recv(0.1)
        if message is not None and message.get_type() == "STATUSTEXT":
            texts.append(message.text)
    return texts


def _send_attitude(client: TcpClient, roll: float, pitch: float, thrust: float, yaw: float = math.pi / 2) -> None:
    q = attitude_quaternion_ned(np.array([[roll, pitch, yaw]]))[0]
    client.mav.set_attitude_target_send(0, 1, 1, 0b111, [float(v) for v in q], 0.0, 0.0, 0.0, thrust)


def _stream(thread: SwarmThread, client: TcpClient, seconds: float, roll: float, pitch: float, thrust: float) -> None:
    """Send attitude setpoints at 50 Hz for ``seconds`` of simulated time."""
    end = thread.call(lambda: thread.swarm.sim_time_s) + seconds  # type: ignore[union-attr]
    while thread.call(lambda: thread.swarm.sim_time_s) < end:  # type: ignore[union-attr]
        _send_attitude(client, roll, pitch, thrust)
        client.drain()
        time.sleep(0.02)


def _truth(thread: SwarmThread) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    swarm = thread.swarm
    assert swarm is not None
    return thread.call(lambda: (swarm.true_positions_enu()[0], swarm.fleet.dynamics.state.velocities[0].copy(),
                                swarm.true_euler_enu()[0]))


def _arm_in_guided_nogps(thread: SwarmThread, client: TcpClient) -> None:
    client.mav.set_mode_send(1, 1, GUIDED_NOGPS)
    assert client.command_acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0) == [mavlink.MAV_RESULT_ACCEPTED]


def test_pymavlink_sees_an_arducopter_that_boots_in_stabilize_and_streams_only_heartbeats() -> None:
    with ardupilot_vehicle() as (_, client):
        heartbeat = _heartbeat(client)
        assert (heartbeat.type, heartbeat.autopilot) == (2, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
        assert _fields(heartbeat) == (81, STABILIZE, mavlink.MAV_STATE_STANDBY)
        assert client.connection.flightmode == "STABILIZE", "pymavlink's ArduCopter mode table"
        seen, deadline = set(), time.monotonic() + 2.5
        while time.monotonic() < deadline:
            message = client.recv(0.2)
            if message is not None:
                seen.add(message.get_type())
        assert seen == {"HEARTBEAT"}, seen


def test_request_data_stream_and_set_message_interval_start_telemetry() -> None:
    with ardupilot_vehicle() as (_, client):
        _heartbeat(client)
        client.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_POSITION, 10, 1)
        client.wait("LOCAL_POSITION_NED")
        client.wait("GLOBAL_POSITION_INT")
        client.command_acks(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 20000)
        stamps = [client.wait("ATTITUDE").time_boot_ms for _ in range(30)]
        assert np.mean(np.diff(stamps[5:])) == pytest.approx(20.0, abs=1.0), "50 Hz ATTITUDE"
        client.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_POSITION, 0, 0)
        client.drain()
        time.sleep(0.3)
        client.drain()
        with pytest.raises(AssertionError):
            client.wait("LOCAL_POSITION_NED", timeout=1.0)


def test_parameters_have_arducopters_names_types_and_plain_float_values() -> None:
    with ardupilot_vehicle(system_id_base=7) as (_, client):
        client.target_system = 7
        _heartbeat(client)
        expected = {"MOT_THST_HOVER": (0.39, 9), "GUID_OPTIONS": (0.0, 6), "GUID_TIMEOUT": (3.0, 9),
                    "MAV_SYSID": (7.0, 4), "WPNAV_SPEED_UP": (250.0, 9), "LAND_SPEED": (50.0, 4)}
        for name, (value, param_type) in expected.items():
            client.mav.param_request_read_send(7, 1, name.encode(), -1)
            answer = client.wait("PARAM_VALUE", condition=lambda m, n=name: m.param_id == n)
            assert answer.param_value == pytest.approx(value) and answer.param_type == param_type, name
        client.mav.param_set_send(7, 1, b"GUID_OPTIONS", 8.0, mavlink.MAV_PARAM_TYPE_INT32)
        echo = client.wait("PARAM_VALUE", condition=lambda m: m.param_id == "GUID_OPTIONS")
        assert echo.param_value == 8.0
        client.mav.param_request_read_send(7, 1, b"MPC_THR_HOVER", -1)
        with pytest.raises(AssertionError):
            client.wait("PARAM_VALUE", timeout=1.0, condition=lambda m: m.param_id == "MPC_THR_HOVER")


def test_modes_arming_and_landing_report_what_real_arducopter_reports() -> None:
    """The measured base_mode/custom_mode/system_status of each phase, the refusals and texts,
    and LAND's disarm about 2.1 s after touchdown."""
    with ardupilot_vehicle(params={"GUID_OPTIONS": 8}) as (thread, client):
        _heartbeat(client)
        assert client.command_acks(mavlink.MAV_CMD_DO_SET_MODE, 1, LAND) == [mavlink.MAV_RESULT_ACCEPTED]
        assert _fields(_heartbeat(client, lambda m: m.custom_mode == LAND)) == (89, LAND, 3)
        client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)
        assert client.wait("COMMAND_ACK").result == FAILED
        assert "Arm: LAND mode not armable" in [client.wait("STATUSTEXT").text]
        assert client.command_acks(mavlink.MAV_CMD_DO_SET_MODE, 1, 3) == [FAILED], "AUTO is not flown here"
        client.mav.set_mode_send(1, 1, GUIDED_NOGPS)
        assert _fields(_heartbeat(client, lambda m: m.custom_mode == GUIDED_NOGPS)) == (89, GUIDED_NOGPS, 3)
        assert client.connection.flightmode == "GUIDED_NOGPS"
        client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)
        assert client.wait("COMMAND_ACK").result == mavlink.MAV_RESULT_ACCEPTED
        assert client.wait("STATUSTEXT").text == "Arming motors"
        assert _fields(_heartbeat(client, lambda m: m.base_mode & ARMED)) == (217, GUIDED_NOGPS, 3)
        _stream(thread, client, 2.0, 0.0, 0.0, HOVER_THRUST + 0.1)
        assert _fields(_heartbeat(client)) == (209, GUIDED_NOGPS, 4)
        height = _truth(thread)[0][2]
        assert height > 0.5
        client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, LAND)
        assert _fields(_heartbeat(client, lambda m: m.custom_mode == LAND)) == (217, LAND, 4)
        swarm = thread.swarm
        assert swarm is not None
        touchdown = None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            contact, now, armed = thread.call(lambda: (bool(swarm.fleet.dynamics.in_contact[0]), swarm.sim_time_s,
                                                       swarm.fleet.commanders[0].armed))
            if contact and touchdown is None:
                touchdown = now
            if not armed:
                break
            time.sleep(0.02)
        assert touchdown is not None and now - touchdown == pytest.approx(2.1, abs=0.1)
        assert _fields(_heartbeat(client, lambda m: not m.base_mode & ARMED)) == (89, LAND, 3)


def test_a_battery_below_batt_arm_volt_refuses_the_arm_with_arducopters_texts() -> None:
    with ardupilot_vehicle(params={"BATT_ARM_VOLT": 50.0}) as (_, client):
        _heartbeat(client)
        client.mav.set_mode_send(1, 1, GUIDED_NOGPS)
        client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)
        assert client.wait("COMMAND_ACK").result == FAILED
        texts = _statustexts(client, 1.0)
        assert texts[:2] == ["Arm: Battery 1 below minimum arming voltage",
                             "PreArm: Battery 1 below minimum arming voltage"], texts
        client.mav.param_set_send(1, 1, b"ARMING_CHECK", 0.0, mavlink.MAV_PARAM_TYPE_INT32)
        client.wait("PARAM_VALUE", condition=lambda m: m.param_id == "ARMING_CHECK")
        assert client.command_acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0) == [mavlink.MAV_RESULT_ACCEPTED]


def test_thrust_is_a_climb_rate_demand_by_default() -> None:
    """GUID_OPTIONS 0: 0.75 climbs, 0.5 holds the altitude, 0.25 descends at half WPNAV_SPEED_DN."""
    with ardupilot_vehicle() as (thread, client):
        _heartbeat(client)
        _arm_in_guided_nogps(thread, client)
        _stream(thread, client, 3.0, 0.0, 0.0, 0.75)
        assert _truth(thread)[1][2] == pytest.approx(1.25, abs=0.1)
        _stream(thread, client, 3.0, 0.0, 0.0, 0.5)
        held = _truth(thread)[0][2]
        _stream(thread, client, 2.0, 0.0, 0.0, 0.5)
        assert _truth(thread)[0][2] == pytest.approx(held, abs=0.05)
        _stream(thread, client, 2.5, 0.0, 0.0, 0.25)
        assert _truth(thread)[1][2] == pytest.approx(-0.75, abs=0.08)


def test_with_guid_options_bit_3_thrust_is_normalized_thrust() -> None:
    """GUID_OPTIONS 8: 0.5 is far above the hover thrust 0.369 and climbs ever faster; 0.369 hovers."""
    with ardupilot_vehicle(params={"GUID_OPTIONS": 8}) as (thread, client):
        _heartbeat(client)
        _arm_in_guided_nogps(thread, client)
        _stream(thread, client, 1.0, 0.0, 0.0, 0.5)
        first = _truth(thread)[1][2]
        _stream(thread, client, 1.0, 0.0, 0.0, 0.5)
        assert _truth(thread)[1][2] > first + 1.0 > 1.0, "0.5 accelerates upwards: thrust, not a rate"
        _stream(thread, client, 1.0, 0.0, 0.0, 0.2)
        _stream(thread, client, 0.5, 0.0, 0.0, HOVER_THRUST)
        before = _truth(thread)[1][2]
        _stream(thread, client, 1.0, 0.0, 0.0, HOVER_THRUST)
        after = _truth(thread)[1][2]
        assert abs(after - before) < 0.1, "the hover thrust neither accelerates nor brakes (drag aside)"


def test_after_guid_timeout_it_levels_and_holds_altitude_still_armed_in_guided_nogps() -> None:
    """The last setpoint (5° pitch) is flown for GUID_TIMEOUT (3 s), then the vehicle levels and
    holds its altitude; no failsafe: still armed in GUIDED_NOGPS, drifting horizontally."""
    with ardupilot_vehicle(params={"GUID_OPTIONS": 8}) as (thread, client):
        _heartbeat(client)
        _arm_in_guided_nogps(thread, client)
        _stream(thread, client, 1.0, 0.0, 0.0, HOVER_THRUST + 0.1)
        _stream(thread, client, 1.0, 0.0, 0.0, HOVER_THRUST - 0.1)
        _stream(thread, client, 1.0, 0.0, math.radians(5.0), HOVER_THRUST / math.cos(math.radians(5.0)))
        swarm = thread.swarm
        assert swarm is not None
        last_s = thread.call(lambda: swarm.sim_time_s)
        samples = []
        while thread.call(lambda: swarm.sim_time_s) < last_s + 6.0:
            now = thread.call(lambda: swarm.sim_time_s)
            position, velocity, euler = _truth(thread)
            samples.append((now - last_s, position[2], math.degrees(abs(euler[1])), math.hypot(*velocity[:2])))
            client.drain()
            time.sleep(0.05)
        rows = np.array(samples)
        before = rows[(rows[:, 0] > 0.5) & (rows[:, 0] < 2.9)]
        after = rows[rows[:, 0] > 3.6]
        assert before[:, 2].min() > 4.0, "the last setpoint is flown until GUID_TIMEOUT"
        assert after[:, 2].max() < 0.5, "then level"
        assert np.ptp(after[:, 1]) < 0.2, "holding the altitude"
        assert after[:, 3].min() > 0.5, "nothing holds it horizontally"
        heartbeat = _heartbeat(client)
        assert heartbeat.base_mode & ARMED and heartbeat.custom_mode == GUIDED_NOGPS


def _fly_watching(thread: SwarmThread, client: TcpClient, seconds: float,
                  heartbeats: bool) -> tuple[list[tuple[float, str]], float]:
    """Hover setpoints at 50 Hz for ``seconds`` of simulated time, our HEARTBEAT twice a second
    when ``heartbeats``: the STATUSTEXTs and the modes the vehicle reported, with their times, and
    the time of our last heartbeat (−inf: none)."""
    swarm = thread.swarm
    assert swarm is not None
    seen: list[tuple[float, str]] = []
    end = thread.call(lambda: swarm.sim_time_s) + seconds
    last_heartbeat = -math.inf
    while (now := thread.call(lambda: swarm.sim_time_s)) < end:
        _send_attitude(client, 0.0, 0.0, HOVER_THRUST)
        if heartbeats and now - last_heartbeat >= 0.5:
            client.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                      mavlink.MAV_STATE_ACTIVE)
            last_heartbeat = now
        while (message := client.connection.recv_match(blocking=False)) is not None:
            if message.get_srcSystem() != client.target_system:
                continue
            if message.get_type() == "STATUSTEXT":
                seen.append((now, message.text))
            elif message.get_type() == "HEARTBEAT":
                seen.append((now, f"mode {message.custom_mode}"))
        time.sleep(0.02)
    return seen, last_heartbeat


def test_the_gcs_failsafe_returns_a_flying_vehicle_when_its_ground_stations_heartbeats_stop() -> None:
    """FS_GCS_ENABLE 1 and MAV_GCS_SYSID our system (FS_GCS_TIMEOUT 2 s here): while our
    heartbeats come it flies on in GUIDED_NOGPS; FS_GCS_TIMEOUT after the last, "GCS Failsafe" and
    RTL, though its setpoints still come; our next heartbeat clears it ("GCS Failsafe Cleared")."""
    params = {"GUID_OPTIONS": 8, "FS_GCS_ENABLE": 1, "FS_GCS_TIMEOUT": 2.0, "MAV_GCS_SYSID": GCS_SYSTEM_ID}
    with ardupilot_vehicle(params=params) as (thread, client):
        _heartbeat(client)
        client.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                  mavlink.MAV_STATE_ACTIVE)
        _arm_in_guided_nogps(thread, client)
        _stream(thread, client, 1.0, 0.0, 0.0, HOVER_THRUST + 0.1)
        heard, silent_from = _fly_watching(thread, client, 4.0, heartbeats=True)
        assert f"mode {GUIDED_NOGPS}" in {what for _, what in heard[-5:]}
        assert not any("Failsafe" in what for _, what in heard), heard
        silent, _ = _fly_watching(thread, client, 4.0, heartbeats=False)
        failsafe = next(t for t, what in silent if what == "GCS Failsafe") - silent_from
        assert 2.0 <= failsafe <= 2.6, (failsafe, silent)
        assert next(t for t, what in silent if what == "mode 6") - silent_from <= 3.2, silent   # RTL
        again, _ = _fly_watching(thread, client, 1.0, heartbeats=True)
        assert "GCS Failsafe Cleared" in {what for _, what in again}, again


def test_after_a_gcs_failsafe_on_the_ground_arming_waits_for_the_ground_station() -> None:
    """Heard once, then silent for FS_GCS_TIMEOUT: disarmed, it only says "GCS Failsafe"; arming
    is refused ("Arm: GCS failsafe on") until our next heartbeat clears it, then accepted."""
    params = {"FS_GCS_ENABLE": 5, "FS_GCS_TIMEOUT": 2.0, "MAV_GCS_SYSID": GCS_SYSTEM_ID}
    with ardupilot_vehicle(params=params) as (_, client):
        _heartbeat(client)
        client.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                  mavlink.MAV_STATE_ACTIVE)
        assert "GCS Failsafe" in _statustexts(client, 3.5)
        client.mav.set_mode_send(1, 1, GUIDED_NOGPS)
        client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)
        assert client.wait("COMMAND_ACK").result == FAILED
        assert "Arm: GCS failsafe on" in _statustexts(client, 0.5)
        client.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                  mavlink.MAV_STATE_ACTIVE)
        assert "GCS Failsafe Cleared" in _statustexts(client, 0.5)
        assert client.command_acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0) == [mavlink.MAV_RESULT_ACCEPTED]


def _ready(child: Any) -> str:
    line = child.stdout.readline()
    assert line.startswith("ready:"), (line, child.stderr.read() if child.poll() is not None else "")
    return line


def test_the_command_line_serves_tcp_and_says_so(children: Any) -> None:
    tcp, udp = free_tcp_port(), free_udp_port_block(2)
    child = children.ftf_offboard("sim", "--autopilot", "ardupilot", "--tcp-base-port", str(tcp), "--target-base-port",
                                  str(udp), "--bind-base-port", str(udp + 1))
    line = _ready(child)
    assert f"TCP {tcp}" in line and "inner loop ardupilot" in line and "autopilot ardupilot" in line
    client = TcpClient(tcp)
    try:
        assert client.wait("HEARTBEAT").autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    finally:
        client.close()


@pytest.mark.parametrize(("args", "fragment"), [
    (["--param", "GUID_OPTIONS=nan"], "GUID_OPTIONS"),
    (["--param", "LAND_SPEED=9999"], "LAND_SPEED"),
    (["--autopilot", "inav"], "--autopilot"),
    (["--tcp-base-port", "65535", "--count", "2"], "TCP base port"),
])
def test_bad_arguments_are_one_line_errors(children: Any, args: list[str], fragment: str) -> None:
    udp = free_udp_port_block(4)
    child = children.ftf_offboard("sim", "--autopilot", "ardupilot", "--target-base-port", str(udp),
                                  "--bind-base-port", str(udp + 2), *args)
    _, err = child.communicate(timeout=20)
    assert child.returncode == 2 and fragment in err and len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err


@pytest.mark.skipif(shutil.which("mavproxy.py") is None, reason="MAVProxy is not installed")
def test_mavproxy_takes_it_for_arducopter_with_its_modes_and_parameters(children: Any, tmp_path: Path) -> None:
    """MAVProxy over TCP: ArduCopter mode names (STABILIZE at boot, GUIDED_NOGPS after a SET_MODE
    from another client) and ArduPilot's parameters, saved as plain floats."""
    tcp, udp = free_tcp_port(), free_udp_port_block(2)
    _ready(children.ftf_offboard("sim", "--autopilot", "ardupilot", "--tcp-base-port", str(tcp),
                                 "--target-base-port", str(udp), "--bind-base-port", str(udp + 1)))
    proxy = children.start(["mavproxy.py", f"--master=tcp:127.0.0.1:{tcp}", "--non-interactive"], cwd=tmp_path,
                           stdin=subprocess.DEVNULL)
    parameters = tmp_path / "mav.parm"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not parameters.exists():
        time.sleep(0.2)
    assert parameters.exists(), "MAVProxy saved no parameter file"
    client = TcpClient(tcp)
    try:
        client.mav.set_mode_send(1, 1, GUIDED_NOGPS)
        _heartbeat(client, lambda m: m.custom_mode == GUIDED_NOGPS)
        time.sleep(1.5)
    finally:
        client.close()
    proxy.send_signal(signal.SIGTERM)
    out, _ = proxy.communicate(timeout=10)
    assert "Detected vehicle 1:1" in out and "Mode STABILIZE" in out and "Mode GUIDED_NOGPS" in out, out
    values = dict(line.split()[:2] for line in parameters.read_text().splitlines() if line.strip())
    assert float(values["MOT_THST_HOVER"]) == pytest.approx(0.39)
    assert float(values["MAV_SYSID"]) == 1.0 and float(values["GUID_TIMEOUT"]) == 3.0


def test_garbage_on_the_tcp_stream_is_counted_and_the_stream_goes_on() -> None:
    """Random bytes and a frame with a broken CRC on the stream: counted by the TCP endpoint,
    never raised; requests on the same connection are answered again (the parser may take a
    frame or two to find the frame boundaries again, as a serial link does)."""
    with ardupilot_vehicle() as (thread, client):
        _heartbeat(client)
        rng = np.random.default_rng(7)
        frame = bytearray(client.mav.param_request_read_encode(1, 1, b"GUID_TIMEOUT", -1).pack(client.mav))
        frame[-1] ^= 0xFF
        client.connection.write(bytes(rng.integers(0, 256, 300, dtype=np.uint8)) + bytes(frame))
        answer = None
        for _ in range(10):
            client.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
            try:
                answer = client.wait("PARAM_VALUE", 0.5, lambda m: m.param_id == "GUID_TIMEOUT")
                break
            except AssertionError:
                continue
        assert answer is not None and answer.param_value == 3.0, "a frame the garbage swallowed is lost, not the stream"
        swarm = thread.swarm
        assert swarm is not None
        counters = thread.call(lambda: swarm.vehicles[0].links[-1].endpoint.counters.as_dict())
        assert counters["bad_crc"] + counters["malformed"] >= 1 and counters["handler_errors"] == 0, counters
