"""Inner-loop step responses of one PX4-like vehicle over MAVLink: roll, pitch and thrust steps.

A pymavlink client, sharing nothing with the flight code, that works the same way against real
PX4 SITL and against ``ftf-offboard sim``:

1. streams SET_ATTITUDE_TARGET at 50 Hz of vehicle time (level, thrust 0), switches to OFFBOARD,
   arms, and climbs to ``HOVER_HEIGHT_M`` with a small altitude PID on the thrust;
2. a roll step of ``STEP_DEG`` held ``STEP_HOLD_S`` and the step back to level, then the same
   in pitch, then a yaw step of ``YAW_STEP_DEG`` held ``YAW_HOLD_S`` and back (the altitude PID
   keeps flying the thrust; the steps are in the attitude setpoint only);
3. from a settled hover, a thrust step to ``THRUST_STEP`` for ``THRUST_HOLD_S``: the climb;
4. NAV_LAND and waits for the landed state, so the vehicle can be used again.

Times are the vehicle's own (ATTITUDE.time_boot_ms), so it works at any ``--speed`` and in
lockstep. Figures (:class:`StepFigures`, each the mean of the step out and the step back):
10/63/90 % crossing times after the setpoint was sent, peak overshoot, steady state (mean over the
last 0.5 s of the hold) as a fraction of the step.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, astuple, dataclass

import numpy as np
from pymavlink import mavutil

SETPOINT_PERIOD_S = 0.02
"""SET_ATTITUDE_TARGET stream period, s (50 Hz, as the formation controller)."""
HOVER_HEIGHT_M = 4.0
"""Height above home the steps are flown at, m."""
STEP_DEG = 10.0
"""Roll and pitch step size, degrees."""
STEP_HOLD_S = 2.0
"""How long each attitude step is held, s."""
YAW_STEP_DEG = 45.0
"""Yaw step size, degrees."""
YAW_HOLD_S = 4.0
"""How long the yaw step is held, s."""
SETTLE_S = 4.0
"""Hover time before each step, s."""
THRUST_STEP = 0.7
"""Normalized thrust of the thrust step."""
THRUST_HOLD_S = 2.0
"""Duration of the thrust step, s (the climb is measured over it)."""
STEADY_WINDOW_S = 0.5
"""The steady state is the mean over the last this-many seconds of a hold, s."""
_ALT_KP, _ALT_KI, _ALT_KD = 0.08, 0.04, 0.12
"""Altitude PID on normalized thrust: per m, per m·s, per m/s."""


@dataclass(frozen=True)
class StepFigures:
    """One step response: crossing times s after the setpoint, peak overshoot and steady state as
    fractions of the step."""

    t10_s: float
    t63_s: float
    t90_s: float
    overshoot: float
    steady_state: float


@dataclass(frozen=True)
class InnerLoopFigures:
    """Everything one run measures: roll, pitch and yaw steps, climb over the thrust step (m), the
    hover thrust the altitude PID settled at."""

    roll: StepFigures
    pitch: StepFigures
    yaw: StepFigures
    climb_m: float
    hover_thrust: float

    def as_dict(self) -> dict[str, object]:
        """Plain nested dict (for JSON)."""
        return asdict(self)


def crossing_time(times_s: np.ndarray, fraction: np.ndarray, level: float) -> float:
    """First time ``fraction`` reaches ``level`` (linear interpolation between samples); NaN if never."""
    above = np.nonzero(fraction >= level)[0]
    if not len(above):
        return math.nan
    k = int(above[0])
    if k == 0:
        return float(times_s[0])
    f0, f1 = fraction[k - 1], fraction[k]
    return float(times_s[k - 1] + (level - f0) / (f1 - f0) * (times_s[k] - times_s[k - 1]))


def step_figures(times_s: np.ndarray, values: np.ndarray, start: float, command: float, hold_s: float) -> StepFigures:
    """Figures of a step from ``start`` to ``command`` whose samples ``values`` are at ``times_s``
    (s after the setpoint was sent, 0..``hold_s``)."""
    fraction = (values - start) / (command - start)
    steady = fraction[times_s >= hold_s - STEADY_WINDOW_S]
    return StepFigures(
        t10_s=crossing_time(times_s, fraction, 0.1), t63_s=crossing_time(times_s, fraction, 0.632),
        t90_s=crossing_time(times_s, fraction, 0.9), overshoot=float(fraction.max() - 1.0),
        steady_state=float(steady.mean()),
    )


def _quaternion_ned(roll: float, pitch: float, yaw: float) -> list[float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


class StepClient:
    """One MAVLink link to one vehicle, flying attitude setpoints on the vehicle's clock."""

    def __init__(self, listen_port: int, host: str = "127.0.0.1", timeout_s: float = 60.0) -> None:
        self._connect(f"udpin:{host}:{listen_port}", f"{host}:{listen_port}", timeout_s)

    def _connect(self, address: str, where: str, timeout_s: float, hover_thrust: float = 0.5) -> None:
        """Open ``address`` (a pymavlink connection string), wait for the vehicle's heartbeat and
        start the altitude PID's integral where its output is ``hover_thrust``."""
        self.link = mavutil.mavlink_connection(address, source_system=245, source_component=190)
        self.timeout_s = timeout_s
        heartbeat = self.link.wait_heartbeat(timeout=timeout_s)
        if heartbeat is None:
            raise TimeoutError(f"no HEARTBEAT on {where} within {timeout_s:g} s")
        self.system = self.link.target_system
        self.now_s = math.nan
        self.euler = np.zeros(3)
        self.z_up_m = 0.0
        self.vz_up_mps = 0.0
        self.landed_state = 0
        self._next_send_s = -math.inf
        self._integral = (hover_thrust - 0.5) / _ALT_KI
        self.attitude_log: list[tuple[float, float, float, float]] = []

    def _command(self, command: int, *params: float) -> None:
        values = list(params) + [0.0] * (7 - len(params))
        self.link.mav.command_long_send(self.system, 1, command, 0, *values)

    def _send(self, roll: float, pitch: float, yaw: float, thrust: float) -> None:
        self.link.mav.set_attitude_target_send(
            int(self.now_s * 1000) & 0xFFFFFFFF, self.system, 1, 0b00000111,
            _quaternion_ned(roll, pitch, yaw), 0.0, 0.0, 0.0, float(np.clip(thrust, 0.0, 1.0)))

    def _receive(self) -> None:
        """Read what has arrived (blocks ≤ 10 ms wall for the first message)."""
        message = self.link.recv_match(blocking=True, timeout=0.01)
        while message is not None:
            kind = message.get_type()
            if kind == "ATTITUDE" and message.get_srcSystem() == self.system:
                self.now_s = message.time_boot_ms / 1000.0
                self.euler = np.array([message.roll, message.pitch, message.yaw])
                self.attitude_log.append((self.now_s, message.roll, message.pitch, message.yaw))
            elif kind == "LOCAL_POSITION_NED" and message.get_srcSystem() == self.system:
                self.z_up_m, self.vz_up_mps = -message.z, -message.vz
            elif kind == "EXTENDED_SYS_STATE" and message.get_srcSystem() == self.system:
                self.landed_state = message.landed_state
            message = self.link.recv_match(blocking=False)

    def fly(self, duration_s: float, roll: float, pitch: float, yaw: float, thrust: float | None,
            height_m: float = HOVER_HEIGHT_M) -> None:
        """Stream (roll, pitch, yaw) for ``duration_s`` of vehicle time with ``thrust``, or with the
        altitude PID holding ``height_m`` when ``thrust`` is None."""
        wall_deadline = time.monotonic() + self.timeout_s + duration_s * 10
        self._receive()
        while math.isnan(self.now_s):
            self._receive()
            if time.monotonic() > wall_deadline:
                raise TimeoutError("no ATTITUDE from the vehicle")
        end_s = self.now_s + duration_s
        while self.now_s < end_s:
            if self.now_s >= self._next_send_s:
                if thrust is None:
                    error = height_m - self.z_up_m
                    self._integral = float(np.clip(self._integral + error * SETPOINT_PERIOD_S, -5.0, 5.0))
                    command = 0.5 + _ALT_KP * error + _ALT_KI * self._integral - _ALT_KD * self.vz_up_mps
                else:
                    command = thrust
                self._send(roll, pitch, yaw, command)
                self._next_send_s = self.now_s + SETPOINT_PERIOD_S - 1e-4
            self._receive()
            if time.monotonic() > wall_deadline:
                raise TimeoutError("the vehicle's clock stopped")

    def hover_thrust(self) -> float:
        """The altitude PID's current thrust at zero error and speed."""
        return 0.5 + _ALT_KI * self._integral

    def takeoff(self, yaw: float) -> None:
        """Stream level setpoints, OFFBOARD, arm, climb to the hover height."""
        self.fly(1.0, 0.0, 0.0, yaw, 0.0)
        for _ in range(20):
            self._command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 6)
            self._command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self.fly(0.5, 0.0, 0.0, yaw, 0.0)
            heartbeat = self.link.messages.get("HEARTBEAT")
            if heartbeat is not None and heartbeat.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                break
        else:
            raise RuntimeError("the vehicle did not arm in OFFBOARD")
        self.fly(SETTLE_S * 2, 0.0, 0.0, yaw, None)

    def _record_step(self, setpoint: tuple[float, float, float], axis: int, hold_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Fly ``setpoint`` (roll, pitch, yaw) for ``hold_s`` from now; the (times after now, angle
        of ``axis``) samples of the hold."""
        start_index = len(self.attitude_log)
        self._next_send_s = -math.inf
        t0 = self.now_s
        self.fly(hold_s, *setpoint, None)
        rows = np.array(self.attitude_log[start_index:])
        keep = rows[:, 0] - t0 <= hold_s
        return rows[keep, 0] - t0, rows[keep, 1 + axis]

    def attitude_step(self, axis: int, yaw: float) -> StepFigures:
        """``STEP_DEG`` in roll (axis 0) or pitch (1), or ``YAW_STEP_DEG`` in yaw (2), from level
        hover heading ``yaw``, held, and back: the figures are the mean of the step out and the
        step back (SIH's sensor noise on one peak sample is the largest spread of real PX4)."""
        self.fly(SETTLE_S, 0.0, 0.0, yaw, None)
        start = float(np.mean([row[1 + axis] for row in self.attitude_log[-20:]]))
        size, hold = (math.radians(YAW_STEP_DEG), YAW_HOLD_S) if axis == 2 else (math.radians(STEP_DEG), STEP_HOLD_S)
        level = (0.0, 0.0, yaw)
        target = [0.0, 0.0, yaw]
        target[axis] += size
        times_out, values_out = self._record_step((target[0], target[1], target[2]), axis, hold)
        times_back, values_back = self._record_step(level, axis, hold)
        if axis == 2:
            values_out = start + np.angle(np.exp(1j * (values_out - start)))
            values_back = start + np.angle(np.exp(1j * (values_back - start)))
        out = step_figures(times_out, values_out, start, target[axis], hold)
        back = step_figures(times_back, values_back, target[axis], start, hold)
        return StepFigures(*(0.5 * (a + b) for a, b in zip(astuple(out), astuple(back))))

    def thrust_step(self, yaw: float) -> float:
        """Climb in m over ``THRUST_HOLD_S`` at ``THRUST_STEP`` from a settled hover."""
        self.fly(SETTLE_S, 0.0, 0.0, yaw, None)
        self._next_send_s = -math.inf
        z0 = self.z_up_m
        self.fly(THRUST_HOLD_S, 0.0, 0.0, yaw, THRUST_STEP)
        climb = self.z_up_m - z0
        self.fly(SETTLE_S, 0.0, 0.0, yaw, None, height_m=self.z_up_m)
        return climb

    def land(self, timeout_s: float = 60.0) -> None:
        """NAV_LAND, then wait (vehicle time) until the vehicle reports ON_GROUND or disarms."""
        self._command(mavutil.mavlink.MAV_CMD_NAV_LAND)
        start = self.now_s
        while self.now_s - start < timeout_s:
            self._receive()
            heartbeat = self.link.messages.get("HEARTBEAT")
            if heartbeat is not None and not heartbeat.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                return

    def close(self) -> None:
        """Close the socket."""
        self.link.close()


def step_sequence(client: StepClient) -> InnerLoopFigures:
    """Take off, the roll, pitch, yaw and thrust steps, land: the sequence every autopilot flies."""
    client._receive()
    client.fly(0.1, 0.0, 0.0, 0.0, 0.0)
    yaw = float(client.euler[2])
    client.takeoff(yaw)
    roll = client.attitude_step(0, yaw)
    pitch = client.attitude_step(1, yaw)
    yaw_step = client.attitude_step(2, yaw)
    hover = client.hover_thrust()
    climb = client.thrust_step(yaw)
    client.land()
    return InnerLoopFigures(roll, pitch, yaw_step, climb, hover)


def measure(listen_port: int, host: str = "127.0.0.1") -> InnerLoopFigures:
    """Fly the whole sequence against the vehicle that sends to ``host:listen_port``."""
    client = StepClient(listen_port, host)
    try:
        return step_sequence(client)
    finally:
        client.close()


if __name__ == "__main__":
    import argparse
    import json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("port", type=int, help="UDP port the vehicle sends to (real PX4 instance i: 14540+i)")
    args = parser.parse_args()
    print(json.dumps(measure(args.port).as_dict(), indent=2))
