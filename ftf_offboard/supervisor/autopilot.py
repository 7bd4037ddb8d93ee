"""The autopilot seam: what differs between flight stacks, behind one small interface.

The supervisor speaks of modes in its own terms (:class:`FlightMode`) and asks an
:class:`Autopilot` to translate: decode a HEARTBEAT into a mode and an armed flag, encode the
commands it sends (switch to the external-control mode, arm, land) and say how the normalized
thrust of (23) travels in SET_ATTITUDE_TARGET.

:class:`Px4Autopilot` is PX4 (mavlink-px4-surface.md §3, §5, §12, §15): OFFBOARD by
DO_SET_MODE (main 6), collective thrust 0..1 in ``thrust``, landing by NAV_LAND.
:class:`~ftf_offboard.supervisor.ardupilot.ArduPilotAutopilot` is ArduPilot Copter: GUIDED_NOGPS
(mode 20) by DO_SET_MODE, the parameter GUID_OPTIONS |= 8 so that ``thrust`` is thrust rather
than a climb rate, landing by mode LAND (9); see docs/ardupilot.md.

Besides the translations, an adapter says what the connect phase needs: how long the vehicle
may take to be ready (``connect_timeout_s``), which messages to ask for at the control rate
(``streamed_messages``), which of its default streams to slow or stop when a config asks for only
the telemetry the formation reads (``needed_stream_rates_hz``, ``[control] telemetry_streams =
"needed"``), whether to fall back to REQUEST_DATA_STREAM (``data_stream_fallback``),
and which parameters to read, set and check (``parameters``, :meth:`parameter_target`,
:meth:`parameter_check`; :mod:`ftf_offboard.supervisor.parameters` runs that exchange).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Protocol

from ftf_offboard.mavlink import px4
from ftf_offboard.mavlink.px4 import Px4Mode

MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_GLOBAL_POSITION_INT = 33
MSG_GPS_RAW_INT = 24
MSG_ATTITUDE_QUATERNION = 31
MSG_VFR_HUD = 74
MSG_ATTITUDE_TARGET = 83
MSG_POSITION_TARGET_LOCAL_NED = 85
MSG_ALTITUDE = 141
MSG_SCALED_PRESSURE = 29
MSG_SERVO_OUTPUT_RAW = 36
MSG_HIGHRES_IMU = 105
MSG_DISTANCE_SENSOR = 132
MSG_ESTIMATOR_STATUS = 230
MSG_VIBRATION = 241
MSG_ODOMETRY = 331
NEEDED_GLOBAL_POSITION_RATE_HZ = 10.0
"""GLOBAL_POSITION_INT's rate, Hz, when only the needed telemetry is asked for: it places the
local origin before the flight and gives the MQTT states (10 Hz) their latitude and longitude."""

#: SET_ATTITUDE_TARGET.type_mask: the three body rates ignored, attitude and thrust used.
ATTITUDE_TARGET_IGNORE_BODY_RATES = 1 | 2 | 4

HOVER_THRUST_TOLERANCE = 0.05
"""A config hover_thrust further than this from the autopilot's own hover thrust (PX4
MPC_THR_HOVER, ArduPilot MOT_THST_HOVER) is warned about."""

_UNSET = math.nan
"""Unused COMMAND_LONG parameters, as MAVSDK sends them to PX4 (mavlink-px4-surface.md §4.1)."""


class FlightMode(enum.Enum):
    """A vehicle's mode as the supervisor reasons about it, whatever the autopilot."""

    EXTERNAL = "external"
    """Following our setpoints: PX4 OFFBOARD, ArduPilot GUIDED_NOGPS."""
    LAND = "land"
    HOLD = "hold"
    RETURN = "return"
    MANUAL = "manual"
    """A pilot's mode: manual, stabilized, altitude, position, acro."""
    OTHER = "other"


@dataclass(frozen=True)
class VehicleMode:
    """A decoded HEARTBEAT: the supervisor's mode, the autopilot's own name for it, armed."""

    mode: FlightMode
    label: str
    armed: bool


@dataclass(frozen=True)
class CommandLong:
    """A COMMAND_LONG to send: the MAV_CMD id and its seven parameters."""

    command: int
    params: tuple[float, float, float, float, float, float, float]


class Autopilot(Protocol):
    """The translations one flight stack needs."""

    name: str
    connect_timeout_s: float
    """Longest wait from the link opening to heartbeat, position and origin, seconds."""
    streamed_messages: tuple[int, ...]
    """Message ids asked for with SET_MESSAGE_INTERVAL at the control rate while connecting."""
    needed_stream_rates_hz: dict[int, float]
    """With ``[control] telemetry_streams = "needed"``: the autopilot's default streams the
    supervisor reads too little of or not at all, each with the rate to ask for, Hz (0: stop)."""
    data_stream_fallback: bool
    """Also send REQUEST_DATA_STREAM when SET_MESSAGE_INTERVAL is refused or not obeyed."""
    parameters: tuple[str, ...]
    """Parameters read (and, where :meth:`parameter_target` says so, set) before the flight."""

    def parameter_target(self, name: str, value: float) -> float | None:
        """The value parameter ``name`` must have given that it has ``value`` (None: leave it)."""
        ...

    def parameter_check(self, name: str, value: float, hover_thrust: float) -> str | None:
        """A warning about parameter ``name`` having ``value`` for a vehicle whose config says
        ``hover_thrust`` (None: nothing to say)."""
        ...

    def decode(self, base_mode: int, custom_mode: int) -> VehicleMode:
        """The mode and armed state a HEARTBEAT from the autopilot component reports."""
        ...

    def external_control_command(self, armed: bool) -> CommandLong:
        """Switch to the mode that follows SET_ATTITUDE_TARGET."""
        ...

    def arm_command(self) -> CommandLong:
        """Arm the motors."""
        ...

    def land_command(self) -> CommandLong:
        """Land where the vehicle is, and disarm on the ground."""
        ...

    def return_command(self) -> CommandLong:
        """Return to the vehicle's own home (launch point), land there, disarm."""
        ...

    def attitude_target_thrust(self, thrust_normalized: float) -> tuple[int, float]:
        """(type_mask, thrust field) of a SET_ATTITUDE_TARGET carrying a collective thrust of
        ``thrust_normalized`` (0..1, hover at the vehicle's hover_thrust)."""
        ...


_PX4_FLIGHT_MODES: dict[Px4Mode, FlightMode] = {
    Px4Mode.OFFBOARD: FlightMode.EXTERNAL,
    Px4Mode.AUTO_LAND: FlightMode.LAND,
    Px4Mode.AUTO_PRECLAND: FlightMode.LAND,
    Px4Mode.AUTO_LOITER: FlightMode.HOLD,
    Px4Mode.AUTO_RTL: FlightMode.RETURN,
    Px4Mode.MANUAL: FlightMode.MANUAL,
    Px4Mode.STABILIZED: FlightMode.MANUAL,
    Px4Mode.ALTCTL: FlightMode.MANUAL,
    Px4Mode.POSCTL: FlightMode.MANUAL,
    Px4Mode.ACRO: FlightMode.MANUAL,
}


def hover_thrust_warning(parameter: str, value: float, hover_thrust: float) -> str | None:
    """The warning for a config ``hover_thrust`` more than :data:`HOVER_THRUST_TOLERANCE` from the
    autopilot's ``parameter`` (its own hover thrust, ``value``), or None."""
    if not math.isfinite(value) or abs(value - hover_thrust) <= HOVER_THRUST_TOLERANCE:
        return None
    return (f"{parameter} is {value:.3f} but the config's hover_thrust is {hover_thrust:.3f} "
            f"(more than {HOVER_THRUST_TOLERANCE:g} apart): the takeoff starts off by the difference "
            "until the disturbance observer absorbs it; set hover_thrust to the vehicle's")


class Px4Autopilot:
    """PX4 multicopter: OFFBOARD mode, normalized collective thrust, NAV_LAND."""

    name = "px4"
    connect_timeout_s = 30.0
    streamed_messages = (MSG_LOCAL_POSITION_NED, MSG_ATTITUDE)
    """GLOBAL_POSITION_INT comes by default (it places the local origin)."""
    needed_stream_rates_hz = {
        MSG_GLOBAL_POSITION_INT: NEEDED_GLOBAL_POSITION_RATE_HZ,
        MSG_ATTITUDE_QUATERNION: 0.0, MSG_GPS_RAW_INT: 0.0, MSG_VFR_HUD: 0.0, MSG_ATTITUDE_TARGET: 0.0,
        MSG_POSITION_TARGET_LOCAL_NED: 0.0, MSG_ALTITUDE: 0.0, MSG_HIGHRES_IMU: 0.0, MSG_ODOMETRY: 0.0,
        MSG_DISTANCE_SENSOR: 0.0, MSG_SERVO_OUTPUT_RAW: 0.0, MSG_SCALED_PRESSURE: 0.0, MSG_ESTIMATOR_STATUS: 0.0,
        MSG_VIBRATION: 0.0,
    }
    """The formation reads ATTITUDE, LOCAL_POSITION_NED, HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE
    and GLOBAL_POSITION_INT. Real PX4 v1.16 SIH measured on its onboard link with ATTITUDE and
    LOCAL_POSITION_NED at 50 Hz (2026-12-23): 382 messages a second, of which these thirteen
    others (ATTITUDE_QUATERNION and HIGHRES_IMU 50 Hz, ODOMETRY 30 Hz, six more at 10 Hz, three
    at 1 Hz or less) are stopped here and GLOBAL_POSITION_INT slowed from 50 to 10 Hz, which
    leaves 139. Kept: what
    little the supervisor, a ground station's view of the fleet or PX4 itself relies on
    (HOME_POSITION, BATTERY_STATUS, SYSTEM_TIME, TIMESYNC, PING, OPEN_DRONE_ID_*, ...). The
    built-in vehicle streams the first six and answers UNSUPPORTED for the others, which it does
    not produce."""
    data_stream_fallback = False
    parameters: tuple[str, ...] = ("MPC_THR_HOVER",)
    """MPC_THR_HOVER: the hover thrust PX4's own position controller starts from."""

    def parameter_target(self, name: str, value: float) -> float | None:
        """PX4 needs no parameter changed."""
        return None

    def parameter_check(self, name: str, value: float, hover_thrust: float) -> str | None:
        """Warn when the config's hover_thrust is far from the vehicle's MPC_THR_HOVER."""
        return hover_thrust_warning("MPC_THR_HOVER", value, hover_thrust)

    def decode(self, base_mode: int, custom_mode: int) -> VehicleMode:
        """Decode PX4's custom_mode union (main << 16 | sub << 24) and SAFETY_ARMED."""
        px4_mode = Px4Mode.from_custom_mode(custom_mode)
        armed = px4.is_armed(base_mode)
        if px4_mode is None:
            main, sub = px4.decode_px4_custom_mode(custom_mode)
            return VehicleMode(FlightMode.OTHER, f"PX4({main}.{sub})", armed)
        return VehicleMode(_PX4_FLIGHT_MODES.get(px4_mode, FlightMode.OTHER), px4_mode.label, armed)

    def external_control_command(self, armed: bool) -> CommandLong:
        """DO_SET_MODE {p1 = CUSTOM_MODE_ENABLED (|SAFETY_ARMED), p2 = OFFBOARD, p3 = 0}."""
        base = px4.FLAG_CUSTOM_MODE_ENABLED | (px4.FLAG_SAFETY_ARMED if armed else 0)
        mode = Px4Mode.OFFBOARD
        return CommandLong(MAV_CMD_DO_SET_MODE,
                           (float(base), float(mode.main_mode), float(mode.sub_mode),
                            _UNSET, _UNSET, _UNSET, _UNSET))

    def arm_command(self) -> CommandLong:
        """COMPONENT_ARM_DISARM p1 = 1 (PX4 runs its arming checks)."""
        return CommandLong(MAV_CMD_COMPONENT_ARM_DISARM,
                           (1.0, _UNSET, _UNSET, _UNSET, _UNSET, _UNSET, _UNSET))

    def land_command(self) -> CommandLong:
        """NAV_LAND with every parameter unset: land here (AUTO.LAND), disarm on touchdown."""
        return CommandLong(MAV_CMD_NAV_LAND, (_UNSET,) * 7)

    def return_command(self) -> CommandLong:
        """NAV_RETURN_TO_LAUNCH (AUTO.RTL): climb to RTL_RETURN_ALT, fly home, land, disarm."""
        return CommandLong(MAV_CMD_NAV_RETURN_TO_LAUNCH, (0.0,) * 7)

    def attitude_target_thrust(self, thrust_normalized: float) -> tuple[int, float]:
        """PX4 reads ``thrust`` as collective thrust 0..1 along body −z (FRD)."""
        return ATTITUDE_TARGET_IGNORE_BODY_RATES, thrust_normalized


def _adapters() -> dict[str, type]:
    from ftf_offboard.supervisor.ardupilot import ArduPilotAutopilot

    return {"px4": Px4Autopilot, "ardupilot": ArduPilotAutopilot}


AUTOPILOTS = ("px4", "ardupilot")
"""Adapters by the name a config's ``autopilot`` field uses."""


def autopilot_named(name: str) -> Autopilot:
    """The adapter for ``name``; a ValueError lists the known ones."""
    try:
        return _adapters()[name]()  # type: ignore[no-any-return]
    except KeyError:
        raise ValueError(f"unknown autopilot {name!r}; known: {', '.join(AUTOPILOTS)}") from None
