"""Telemetry messages of the simulated vehicles, built from one snapshot of the whole fleet.

:class:`FleetSnapshot` converts the simulated state into MAVLink's frames once per send batch,
vectorized (ENU → local NED about each vehicle's own origin, ENU/FLU → NED/FRD attitude, the
shared geodetic home), then every message builder only reads plain Python numbers from it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from functools import cached_property
from typing import Any, Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.frames import (
    GeodeticOrigin,
    attitude_quaternion_ned,
    enu_to_ned,
    euler_enu_to_ned,
    flu_to_frd,
    geodetic_from_enu,
)
from ftf_offboard.mavlink.px4 import MAV_TYPE_QUADROTOR
from ftf_offboard.sim.commander import Commander
from ftf_offboard.sim.firmware import KIND_POSITION, KIND_RATES

SENSORS_PRESENT = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
"""SYS_STATUS sensor bits: present, enabled and healthy. GYRO|ACCEL|MAG|GPS|PREARM_CHECK are the
ones MAVSDK's health checks read (reference §7.3)."""

BATTERY_CELL_MV = 4050
BATTERY_CELLS = 4
BATTERY_CURRENT_CA = 1000
"""A 4S battery at 16.2 V drawing 10 A, always full: the simulated vehicle never runs out."""

PX4_FLIGHT_SW_VERSION = (1 << 24) | (16 << 16) | (0 << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL
"""AUTOPILOT_VERSION.flight_sw_version of PX4 v1.16.0 (major<<24 | minor<<16 | patch<<8 | type)."""

CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)
"""What AUTOPILOT_VERSION advertises (no FENCE/RALLY, so ground stations skip those downloads)."""

_ATTITUDE_TARGET_RATES_IGNORED = 7
_ATTITUDE_TARGET_ATTITUDE_IGNORED = 128
_POSITION_TARGET_ALL_IGNORED = 0x0DFF


class FleetSnapshot:
    """The fleet at one simulated instant, in MAVLink's units and frames, as Python lists (and,
    as ``*_array``, the same as ``(n, …)`` numpy arrays for the fleet packers of :mod:`~ftf_offboard.sim.wire`).

    Per vehicle: ``position_ned`` (local, m), ``velocity_ned`` (m/s), ``euler_ned`` (rad),
    ``rates_frd`` (rad/s), ``quaternion`` (w, x, y, z), ``lat_e7``/``lon_e7``, ``alt_m`` AMSL,
    ``relative_alt_m``, ``heading_cdeg``, ``target_quaternion``/``target_thrust`` (what the
    attitude loop is asked to fly) and ``target_position_ned``. Each is converted (vectorized
    over the fleet) when first read, so a batch that sends only the high-rate streams never
    pays for the 10 Hz ones; the state is copied at capture, so later physics steps cannot
    change it.
    """

    def __init__(self, now_us: int, positions_enu: np.ndarray, velocities_enu: np.ndarray, euler_enu: np.ndarray,
                 rates_flu: np.ndarray, origins_enu: np.ndarray, home: GeodeticOrigin, target_euler_enu: np.ndarray,
                 target_thrust: np.ndarray, target_position_enu: np.ndarray, target_kind: np.ndarray) -> None:
        self.time_boot_ms = now_us // 1000
        self.time_usec = now_us
        self._positions_enu = np.array(positions_enu, dtype=float)
        self._velocities_enu = np.array(velocities_enu, dtype=float)
        self._euler_enu = np.array(euler_enu, dtype=float)
        self._rates_flu = np.array(rates_flu, dtype=float)
        self._origins_enu = origins_enu
        self._home = home
        self._target_euler_enu = np.array(target_euler_enu, dtype=float)
        self._target_thrust = np.array(target_thrust, dtype=float)
        self._target_position_enu = np.array(target_position_enu, dtype=float)
        self._target_kind = np.array(target_kind)

    @cached_property
    def position_ned_array(self) -> np.ndarray:
        """``(n, 3)`` local NED positions, m (the vectorized packers read the arrays)."""
        return enu_to_ned(self._positions_enu - self._origins_enu)

    @cached_property
    def position_ned(self) -> list[list[float]]:
        return self.position_ned_array.tolist()

    @cached_property
    def velocity_ned_array(self) -> np.ndarray:
        return enu_to_ned(self._velocities_enu)

    @cached_property
    def velocity_ned(self) -> list[list[float]]:
        return self.velocity_ned_array.tolist()

    @cached_property
    def euler_ned_array(self) -> np.ndarray:
        return euler_enu_to_ned(self._euler_enu)

    @cached_property
    def euler_ned(self) -> list[list[float]]:
        return self.euler_ned_array.tolist()

    @cached_property
    def rates_frd_array(self) -> np.ndarray:
        return flu_to_frd(self._rates_flu)

    @cached_property
    def rates_frd(self) -> list[list[float]]:
        return self.rates_frd_array.tolist()

    @cached_property
    def quaternion_array(self) -> np.ndarray:
        return attitude_quaternion_ned(self._euler_enu)

    @cached_property
    def quaternion(self) -> list[list[float]]:
        return self.quaternion_array.tolist()

    @cached_property
    def _geodetic(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return geodetic_from_enu(self._positions_enu, self._home)

    @cached_property
    def lat_e7_array(self) -> np.ndarray:
        return np.nan_to_num(np.round(self._geodetic[0] * 1e7)).astype(np.int64)

    @cached_property
    def lat_e7(self) -> list[int]:
        return self.lat_e7_array.tolist()

    @cached_property
    def lon_e7_array(self) -> np.ndarray:
        return np.nan_to_num(np.round(self._geodetic[1] * 1e7)).astype(np.int64)

    @cached_property
    def lon_e7(self) -> list[int]:
        return self.lon_e7_array.tolist()

    @cached_property
    def alt_m_array(self) -> np.ndarray:
        return self._geodetic[2]

    @cached_property
    def alt_m(self) -> list[float]:
        return self.alt_m_array.tolist()

    @cached_property
    def relative_alt_m_array(self) -> np.ndarray:
        return self._positions_enu[:, 2] - self._origins_enu[:, 2]

    @cached_property
    def relative_alt_m(self) -> list[float]:
        return self.relative_alt_m_array.tolist()

    @cached_property
    def heading_cdeg_array(self) -> np.ndarray:
        heading_deg = np.mod(np.degrees(self.euler_ned_array[:, 2]), 360.0)
        return np.nan_to_num(np.round(heading_deg * 100.0)).astype(np.int64) % 36000

    @cached_property
    def heading_cdeg(self) -> list[int]:
        return self.heading_cdeg_array.tolist()

    @cached_property
    def target_quaternion_array(self) -> np.ndarray:
        return attitude_quaternion_ned(self._target_euler_enu)

    @cached_property
    def target_quaternion(self) -> list[list[float]]:
        return self.target_quaternion_array.tolist()

    @cached_property
    def target_thrust_array(self) -> np.ndarray:
        return np.clip(self._target_thrust, 0.0, 1.0)

    @cached_property
    def target_thrust(self) -> list[float]:
        return self.target_thrust_array.tolist()

    @cached_property
    def target_position_ned_array(self) -> np.ndarray:
        return enu_to_ned(self._target_position_enu - self._origins_enu)

    @cached_property
    def target_position_ned(self) -> list[list[float]]:
        return self.target_position_ned_array.tolist()

    @cached_property
    def target_kind_array(self) -> np.ndarray:
        return self._target_kind

    @cached_property
    def target_kind(self) -> list[int]:
        return self._target_kind.tolist()


def capture_snapshot(
    now_us: int,
    positions_enu: np.ndarray,
    velocities_enu: np.ndarray,
    euler_enu: np.ndarray,
    rates_flu: np.ndarray,
    origins_enu: np.ndarray,
    home: GeodeticOrigin,
    target_euler_enu: np.ndarray,
    target_thrust: np.ndarray,
    target_position_enu: np.ndarray,
    target_kind: np.ndarray,
) -> FleetSnapshot:
    """The fleet's state (world ENU/FLU arrays) as a :class:`FleetSnapshot`."""
    return FleetSnapshot(now_us, positions_enu, velocities_enu, euler_enu, rates_flu, origins_enu, home,
                         target_euler_enu, target_thrust, target_position_enu, target_kind)


class TelemetrySource(Protocol):
    """What the builders read of one vehicle besides the snapshot (a
    :class:`~ftf_offboard.sim.vehicle.Vehicle`; a protocol so this module does not import it)."""

    index: int
    system_id: int
    commander: Commander
    home_geodetic: tuple[int, int, int]

    def offboard_signal(self) -> bool: ...

    def offboard_attitude_fresh(self) -> bool: ...

    def landed_state(self) -> int: ...

    def applied_thrust(self) -> float: ...


Builder = Callable[[TelemetrySource, FleetSnapshot], Any]

_INT16 = (-(2**15), 2**15 - 1)
_UINT16 = (0, 2**16 - 1)
_INT32 = (-(2**31), 2**31 - 1)


def _wire_int(value: float, bounds: tuple[int, int]) -> int:
    """``round(value)`` clamped into an integer field's range (NaN → 0), so no state, however
    odd, can make a message unpackable and stop the telemetry."""
    if not math.isfinite(value):
        return 0 if math.isnan(value) else (bounds[1] if value > 0 else bounds[0])
    return min(max(round(value), bounds[0]), bounds[1])


def wire_int_array(values: np.ndarray, bounds: tuple[int, int]) -> np.ndarray:
    """:func:`_wire_int` of every element (``round`` is half-to-even in both)."""
    clipped = np.clip(np.round(values), bounds[0], bounds[1])
    return np.where(np.isnan(clipped), 0.0, clipped).astype(np.int64)


def heartbeat(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """HEARTBEAT: quadrotor; autopilot, base_mode/custom_mode/system_status from the commander."""
    commander = vehicle.commander
    signal = vehicle.offboard_signal()
    return mavlink.MAVLink_heartbeat_message(
        MAV_TYPE_QUADROTOR, commander.AUTOPILOT, commander.base_mode(vehicle.offboard_attitude_fresh()),
        commander.custom_mode, commander.system_status(signal), 3,
    )


def sys_status(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """SYS_STATUS with every simulated sensor present, enabled and healthy, and a full battery."""
    return mavlink.MAVLink_sys_status_message(
        SENSORS_PRESENT, SENSORS_PRESENT, SENSORS_PRESENT, 200, BATTERY_CELL_MV * BATTERY_CELLS,
        BATTERY_CURRENT_CA, 100, 0, 0, 0, 0, 0, 0, 0, 0, 0,
    )


def attitude(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """ATTITUDE: NED/FRD Euler angles and body rates."""
    i = vehicle.index
    roll, pitch, yaw = snap.euler_ned[i]
    p, q, r = snap.rates_frd[i]
    return mavlink.MAVLink_attitude_message(snap.time_boot_ms, roll, pitch, yaw, p, q, r)


def attitude_quaternion(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """ATTITUDE_QUATERNION: q (w, x, y, z) body FRD → NED."""
    i = vehicle.index
    w, x, y, z = snap.quaternion[i]
    p, q, r = snap.rates_frd[i]
    return mavlink.MAVLink_attitude_quaternion_message(snap.time_boot_ms, w, x, y, z, p, q, r, [0.0] * 4)


def local_position_ned(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """LOCAL_POSITION_NED about the vehicle's own origin (its start point, like PX4's EKF origin)."""
    i = vehicle.index
    x, y, z = snap.position_ned[i]
    vx, vy, vz = snap.velocity_ned[i]
    return mavlink.MAVLink_local_position_ned_message(snap.time_boot_ms, x, y, z, vx, vy, vz)


def global_position_int(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """GLOBAL_POSITION_INT from the shared geodetic home."""
    i = vehicle.index
    vx, vy, vz = snap.velocity_ned[i]
    return mavlink.MAVLink_global_position_int_message(
        snap.time_boot_ms, snap.lat_e7[i], snap.lon_e7[i], _wire_int(snap.alt_m[i] * 1000.0, _INT32),
        _wire_int(snap.relative_alt_m[i] * 1000.0, _INT32), _wire_int(vx * 100.0, _INT16),
        _wire_int(vy * 100.0, _INT16), _wire_int(vz * 100.0, _INT16),
        snap.heading_cdeg[i],
    )


def gps_raw_int(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """GPS_RAW_INT: a 3D fix with ten satellites at the true position."""
    i = vehicle.index
    vx, vy, _ = snap.velocity_ned[i]
    ground_speed_cms = _wire_int(math.hypot(vx, vy) * 100.0, _UINT16)
    course_cdeg = _wire_int(math.degrees(math.atan2(vy, vx)) % 360.0 * 100.0, _UINT16) % 36000
    alt_mm = _wire_int(snap.alt_m[i] * 1000.0, _INT32)
    return mavlink.MAVLink_gps_raw_int_message(
        snap.time_usec, mavlink.GPS_FIX_TYPE_3D_FIX, snap.lat_e7[i], snap.lon_e7[i], alt_mm,
        80, 120, ground_speed_cms, course_cdeg, 10, alt_mm, 500, 800, 100, 0, 0,
    )


def home_position(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """HOME_POSITION: the vehicle's start point (local origin), geodetic from the shared home."""
    lat_e7, lon_e7, alt_mm = vehicle.home_geodetic
    return mavlink.MAVLink_home_position_message(
        lat_e7, lon_e7, alt_mm, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, snap.time_usec
    )


def extended_sys_state(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """EXTENDED_SYS_STATE: multicopter, landed state from the land detector and the mode."""
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, vehicle.landed_state())


def vfr_hud(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """VFR_HUD: speeds, heading (deg), throttle (%), altitude AMSL and climb rate."""
    i = vehicle.index
    vx, vy, vz = snap.velocity_ned[i]
    speed = math.hypot(vx, vy)
    throttle = _wire_int(100.0 * vehicle.applied_thrust(), _UINT16) if vehicle.commander.armed else 0
    return mavlink.MAVLink_vfr_hud_message(speed, speed, snap.heading_cdeg[i] // 100, throttle, snap.alt_m[i], -vz)


def battery_status(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """BATTERY_STATUS: the always-full 4S battery."""
    cells = [BATTERY_CELL_MV] * BATTERY_CELLS + [65535] * (10 - BATTERY_CELLS)
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells, BATTERY_CURRENT_CA,
        -1, -1, 100, 0, mavlink.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0,
    )


def attitude_target(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """ATTITUDE_TARGET: the attitude and thrust the attitude loop is flying to."""
    i = vehicle.index
    mask = _ATTITUDE_TARGET_ATTITUDE_IGNORED if snap.target_kind[i] == KIND_RATES else _ATTITUDE_TARGET_RATES_IGNORED
    return mavlink.MAVLink_attitude_target_message(
        snap.time_boot_ms, mask, snap.target_quaternion[i], 0.0, 0.0, 0.0, snap.target_thrust[i]
    )


def position_target_local_ned(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """POSITION_TARGET_LOCAL_NED: the position loop's target (all ignored when it is not used)."""
    i = vehicle.index
    nan = math.nan
    if snap.target_kind[i] == KIND_POSITION:
        x, y, z = snap.target_position_ned[i]
        mask = 0x0DF8
    else:
        x = y = z = nan
        mask = _POSITION_TARGET_ALL_IGNORED
    return mavlink.MAVLink_position_target_local_ned_message(
        snap.time_boot_ms, mavlink.MAV_FRAME_LOCAL_NED, mask, x, y, z, nan, nan, nan, nan, nan, nan, nan, nan
    )


def altitude(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """ALTITUDE: AMSL, local (up) and relative to home, clearance above the vehicle's ground."""
    i = vehicle.index
    amsl = snap.alt_m[i]
    local_up = -snap.position_ned[i][2]
    return mavlink.MAVLink_altitude_message(
        snap.time_usec, amsl, amsl, local_up, snap.relative_alt_m[i], math.nan, local_up
    )


def system_time(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """SYSTEM_TIME: wall-clock UNIX time and simulated boot time."""
    return mavlink.MAVLink_system_time_message(int(time.time() * 1e6), snap.time_boot_ms)


def autopilot_version(vehicle: TelemetrySource, snap: FleetSnapshot) -> Any:
    """AUTOPILOT_VERSION: PX4 v1.16.0, capabilities as PX4's, uid = system id."""
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, PX4_FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, vehicle.system_id, [0] * 18
    )


BUILDERS: dict[int, Builder] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: attitude_target,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: altitude,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}
"""Every message the vehicle can produce (periodically or on REQUEST_MESSAGE), by id."""
