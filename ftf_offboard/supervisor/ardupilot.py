"""ArduPilot Copter behind the autopilot seam (docs/ardupilot.md).

Measured on ArduCopter 4.7.0-dev SITL (``../shared/ardupilot-sitl``): HEARTBEAT type 2 (quad),
autopilot 3 (ARDUPILOTMEGA); the flight mode is ``custom_mode`` (STABILIZE 0, GUIDED 4,
LOITER 5, RTL 6, LAND 9, BRAKE 17, GUIDED_NOGPS 20), armed is base_mode's 0x80 bit.

- External control is GUIDED_NOGPS (20), entered by DO_SET_MODE(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
  20); it follows SET_ATTITUDE_TARGET's attitude quaternion and ``thrust``.
- ``thrust`` is a climb-rate demand (0.5 holds altitude) unless GUID_OPTIONS bit 3 (value 8) is
  set; then it is normalized collective thrust, as PX4's. The supervisor sets that bit (keeping
  the others) and reads it back before it flies; it never flies with the climb-rate meaning.
- MOT_THST_HOVER (learned in flight) is read and compared with the config's ``hover_thrust``.
- Nothing streams until asked: ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT are asked
  for at the control rate by SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM as a fallback.
- Landing is mode LAND (9); ArduPilot disarms itself after touchdown.
- No offboard-loss failsafe in GUIDED_NOGPS: GUID_TIMEOUT (3 s) after the last setpoint it
  levels and holds altitude, armed, still in GUIDED_NOGPS (docs/ardupilot.md, "Failsafes").
"""

from __future__ import annotations

import enum
import math

from ftf_offboard.supervisor.autopilot import (
    ATTITUDE_TARGET_IGNORE_BODY_RATES,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MSG_ATTITUDE,
    MSG_GLOBAL_POSITION_INT,
    MSG_LOCAL_POSITION_NED,
    CommandLong,
    FlightMode,
    VehicleMode,
    hover_thrust_warning,
)

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 0x80

GUID_OPTIONS_REAL_THRUST = 8
"""GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET's thrust is thrust, not a climb rate."""
CONNECT_TIMEOUT_S = 90.0
"""ArduPilot SITL's EKF uses GPS (first LOCAL_POSITION_NED) ≈ 41 s after a client connects;
a real vehicle with a cold GPS can take longer still, seconds."""


class CopterMode(enum.IntEnum):
    """ArduCopter's flight modes (custom_mode), as its Copter/mode.h numbers them."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    FLIP = 14
    AUTOTUNE = 15
    POSHOLD = 16
    BRAKE = 17
    THROW = 18
    AVOID_ADSB = 19
    GUIDED_NOGPS = 20
    SMART_RTL = 21
    FLOWHOLD = 22
    FOLLOW = 23
    ZIGZAG = 24
    SYSTEMID = 25
    AUTOROTATE = 26
    AUTO_RTL = 27
    TURTLE = 28


_FLIGHT_MODES: dict[CopterMode, FlightMode] = {
    CopterMode.GUIDED_NOGPS: FlightMode.EXTERNAL,
    CopterMode.LAND: FlightMode.LAND,
    CopterMode.LOITER: FlightMode.HOLD,
    CopterMode.POSHOLD: FlightMode.HOLD,
    CopterMode.BRAKE: FlightMode.HOLD,
    CopterMode.RTL: FlightMode.RETURN,
    CopterMode.SMART_RTL: FlightMode.RETURN,
    CopterMode.AUTO_RTL: FlightMode.RETURN,
    CopterMode.STABILIZE: FlightMode.MANUAL,
    CopterMode.ACRO: FlightMode.MANUAL,
    CopterMode.ALT_HOLD: FlightMode.MANUAL,
    CopterMode.SPORT: FlightMode.MANUAL,
    CopterMode.DRIFT: FlightMode.MANUAL,
    CopterMode.FLOWHOLD: FlightMode.MANUAL,
}


def _set_mode(mode: CopterMode) -> CommandLong:
    return CommandLong(MAV_CMD_DO_SET_MODE,
                       (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode), 0.0, 0.0, 0.0, 0.0, 0.0))


class ArduPilotAutopilot:
    """ArduPilot Copter: GUIDED_NOGPS, real normalized thrust (GUID_OPTIONS bit 3), mode LAND."""

    name = "ardupilot"
    connect_timeout_s = CONNECT_TIMEOUT_S
    streamed_messages = (MSG_LOCAL_POSITION_NED, MSG_ATTITUDE, MSG_GLOBAL_POSITION_INT)
    needed_stream_rates_hz: dict[int, float] = {}
    """ArduPilot streams nothing but HEARTBEAT until asked, so only what is needed comes
    already (unless REQUEST_DATA_STREAM's fallback had to ask for everything)."""
    data_stream_fallback = True
    parameters = ("GUID_OPTIONS", "MOT_THST_HOVER")

    def parameter_target(self, name: str, value: float) -> float | None:
        """GUID_OPTIONS must have bit 3 (the others kept); nothing else is changed."""
        if name == "GUID_OPTIONS" and math.isfinite(value) and not int(value) & GUID_OPTIONS_REAL_THRUST:
            return float(int(value) | GUID_OPTIONS_REAL_THRUST)
        return None

    def parameter_check(self, name: str, value: float, hover_thrust: float) -> str | None:
        """Warn when the config's hover_thrust is far from the vehicle's MOT_THST_HOVER."""
        return hover_thrust_warning(name, value, hover_thrust) if name == "MOT_THST_HOVER" else None

    def decode(self, base_mode: int, custom_mode: int) -> VehicleMode:
        """custom_mode is the Copter mode number; armed is MAV_MODE_FLAG_SAFETY_ARMED."""
        armed = bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        try:
            mode = CopterMode(custom_mode)
        except ValueError:
            return VehicleMode(FlightMode.OTHER, f"ArduCopter({custom_mode})", armed)
        return VehicleMode(_FLIGHT_MODES.get(mode, FlightMode.OTHER), mode.name, armed)

    def external_control_command(self, armed: bool) -> CommandLong:
        """DO_SET_MODE {p1 = CUSTOM_MODE_ENABLED, p2 = GUIDED_NOGPS}; armed or not alike."""
        return _set_mode(CopterMode.GUIDED_NOGPS)

    def arm_command(self) -> CommandLong:
        """COMPONENT_ARM_DISARM p1 = 1, p2 = 0 (ArduPilot runs its pre-arm checks and says
        why it refuses in a STATUSTEXT "PreArm: …")."""
        return CommandLong(MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))

    def land_command(self) -> CommandLong:
        """Mode LAND: descend where it is, disarm after touchdown."""
        return _set_mode(CopterMode.LAND)

    def return_command(self) -> CommandLong:
        """Mode RTL: climb to RTL_ALT, fly home, land, disarm."""
        return _set_mode(CopterMode.RTL)

    def attitude_target_thrust(self, thrust_normalized: float) -> tuple[int, float]:
        """With GUID_OPTIONS bit 3 (checked before flying) ``thrust`` is collective thrust 0..1."""
        return ATTITUDE_TARGET_IGNORE_BODY_RATES, thrust_normalized
