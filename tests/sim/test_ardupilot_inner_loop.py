"""The ``ardupilot`` inner loop and personality: hand-derived checks of its pieces, and (when the
real ArduCopter 4.7.0-dev SITL is beside the repository) a differential test against it, flown
by the same MAVLink clients: the step responses and the thrust step
(``benchmarks/ardupilot_step_response.py``'s client), and the mode sequence, both thrust
semantics and GUID_TIMEOUT (a probe client below), as ``tests/sim/test_px4_inner_loop.py`` does
for PX4."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from benchmarks.ardupilot_step_response import (
    ARDUPILOT_SITL,
    measure_builtin,
    measure_real,
)
from benchmarks.step_response import StepFigures, step_figures
from ftf_offboard.laws.thrust import STANDARD_GRAVITY_MPS2
from ftf_offboard.model import QuadState
from ftf_offboard.ports import free_tcp_port, free_udp_port_block
from ftf_offboard.sim.ardupilot_inner import (
    TILT_DEAD_TIME_S,
    TILT_LAG_S,
    YAW_DEAD_TIME_S,
    YAW_LAG_S,
    ArduCopterInnerLoop,
    collective_thrust_n,
)

REPO_ROOT = Path(__file__).resolve().parents[2]
DT_S = 0.001
requires_ardupilot = pytest.mark.skipif(not ARDUPILOT_SITL.exists(),
                                        reason=f"real ArduPilot SITL not present ({ARDUPILOT_SITL})")


def _step(axis: int, size_rad: float, duration_s: float = 2.0) -> StepFigures:
    state = QuadState.at_rest(np.array([[0.0, 0.0, 10.0]]), yaw=0.0)
    loop = ArduCopterInnerLoop(1, state.euler, round(1 / DT_S))
    target = np.zeros((1, 3))
    target[0, axis] = size_rad
    loop.set_desired(target, state.euler[:, 2])
    times, values = [], []
    for k in range(round(duration_s / DT_S)):
        loop.step(state, np.array([True]), DT_S)
        times.append((k + 1) * DT_S)
        values.append(state.euler[0, axis])
    return step_figures(np.array(times), np.array(values), 0.0, size_rad, duration_s)


@pytest.mark.parametrize(("axis", "dead", "lag"), [(0, TILT_DEAD_TIME_S, TILT_LAG_S), (1, TILT_DEAD_TIME_S, TILT_LAG_S),
                                                   (2, YAW_DEAD_TIME_S, YAW_LAG_S)])
def test_a_step_is_the_dead_time_then_the_first_order_lag(axis: int, dead: float, lag: float) -> None:
    """10/63/90 % at d + 0.105 T, d + T, d + 2.303 T; no overshoot, no steady-state error."""
    figures = _step(axis, math.radians(10.0))
    assert figures.t10_s == pytest.approx(dead + 0.105 * lag, abs=2e-3)
    assert figures.t63_s == pytest.approx(dead + lag, abs=2e-3)
    assert figures.t90_s == pytest.approx(dead + 2.303 * lag, abs=3e-3)
    assert figures.overshoot < 0.002 and figures.steady_state == pytest.approx(1.0, abs=0.01)


def test_motors_off_leave_the_attitude_alone_and_the_hover_thrust_holds_the_weight() -> None:
    state = QuadState.at_rest(np.array([[0.0, 0.0, 0.0]]), yaw=0.0)
    loop = ArduCopterInnerLoop(1, state.euler, 1000)
    loop.set_desired(np.array([[0.3, 0.0, 0.0]]), state.euler[:, 2])
    for _ in range(500):
        loop.step(state, np.array([False]), DT_S)
    assert state.euler[0, 0] == 0.0
    hover = np.array([0.369])
    assert collective_thrust_n(hover, 1.5, STANDARD_GRAVITY_MPS2, hover)[0] == pytest.approx(1.5 * STANDARD_GRAVITY_MPS2)
    assert collective_thrust_n(np.array([0.0]), 1.5, STANDARD_GRAVITY_MPS2, hover)[0] == 0.0


# -- against the real ArduCopter SITL ------------------------------------------------------------------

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


@requires_ardupilot
@pytest.mark.real_ardupilot
@pytest.mark.timeout(900)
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


@requires_ardupilot
@pytest.mark.real_ardupilot
@pytest.mark.timeout(900)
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
