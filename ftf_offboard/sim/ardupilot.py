"""The built-in vehicle's ArduPilot personality: ArduCopter 4.7's modes, arming, GUIDED_NOGPS,
parameters and streams, as measured on the real ArduCopter 4.7.0-dev SITL (``../shared/ardupilot-sitl``,
docs/ardupilot.md, docs/sim.md).

- HEARTBEAT type 2, autopilot 3 (ARDUPILOTMEGA); the mode is ``custom_mode`` (STABILIZE 0,
  GUIDED 4, LOITER 5, RTL 6, LAND 9, BRAKE 17, GUIDED_NOGPS 20); boots in STABILIZE.
  base_mode/custom_mode/system_status as measured: 81/0/3 disarmed, 89/20/3 GUIDED_NOGPS
  disarmed, 217/20/3 armed on the ground, 209/20/4 flying, 217/9/4 in LAND, 89/9/3 landed and
  disarmed (the GUIDED flag, 8, is set in GUIDED_NOGPS only on the ground; in LAND always; in
  GUIDED, LOITER, RTL and BRAKE always, as ArduCopter's ``base_mode()`` lists them).
- DO_SET_MODE(1, mode) (one COMMAND_ACK) and SET_MODE switch modes; modes this vehicle does not
  fly are refused with MAV_RESULT_FAILED.
- Arming: refused (MAV_RESULT_FAILED) in LAND, RTL and BRAKE ("Arm: LAND mode not armable"), and
  with ARMING_CHECK ≠ 0 when the battery is below BATT_ARM_VOLT ("Arm: Battery 1 below minimum
  arming voltage", then "PreArm: …", as SITL prints them); accepted "Arming motors".
- GUIDED_NOGPS flies SET_ATTITUDE_TARGET: thrust is a climb-rate demand (0.5 holds altitude; up
  to WPNAV_SPEED_UP above, WPNAV_SPEED_DN below) unless GUID_OPTIONS bit 3 is set, then it is
  normalized thrust. Setpoints older than GUID_TIMEOUT: level (heading kept), hold altitude,
  still armed in GUIDED_NOGPS, nothing holding it horizontally; no failsafe.
- GCS failsafe (FS_GCS_ENABLE ≠ 0), on the HEARTBEATs of system MAV_GCS_SYSID, as ArduCopter's
  ``failsafe_gcs_check``: nothing until that system was heard once; FS_GCS_TIMEOUT without one
  sets the failsafe ("GCS Failsafe"); armed in the air it switches to RTL (FS_GCS_ENABLE 1, 2,
  3, 4, 6, 7: SmartRTL is not flown here) or LAND (5), unless it is landing with FS_OPTIONS bit 2
  or in a pilot-controlled mode (STABILIZE, LOITER) with FS_OPTIONS bit 4; armed on the ground it
  disarms ("GCS Failsafe - Disarming"). While it is set, arming is refused ("Arm: GCS failsafe
  on"); the next heartbeat clears it ("GCS Failsafe Cleared").
- LAND descends at WPNAV_SPEED_DN above LAND_ALT_LOW, LAND_SPEED below, and disarms 2.1 s after
  touchdown ("Disarming motors"); the mode stays LAND. RTL's landing disarms the same way
  (measured: 2.0 s after "SIM Hit ground"). Armed on the ground in any other mode it
  disarms after DISARM_DELAY.
- Nothing streams but HEARTBEAT until REQUEST_DATA_STREAM or SET_MESSAGE_INTERVAL asks.
- Parameters have ArduPilot's names, types and units, sent as plain floats (ArduPilot does not
  use PX4's bytewise INT32 encoding); the ones the simulation acts on write through to the
  internal (PX4-named) table the loops read.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.errors import UsageError
from ftf_offboard.laws.thrust import STANDARD_GRAVITY_MPS2
from ftf_offboard.mavlink.px4 import (
    FLAG_CUSTOM_MODE_ENABLED,
    FLAG_GUIDED_ENABLED,
    FLAG_MANUAL_INPUT_ENABLED,
    FLAG_SAFETY_ARMED,
    FLAG_STABILIZE_ENABLED,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    Px4Mode,
)
from ftf_offboard.sim.firmware import KIND_ATTITUDE, KIND_POSITION, Setpoints
from ftf_offboard.sim.navigator import Navigator
from ftf_offboard.sim.params import PARAM_TYPE_REAL32, ParameterTable, ParamSpec
from ftf_offboard.supervisor.ardupilot import CopterMode

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
FAILED = mavlink.MAV_RESULT_FAILED
SEVERITY_CRITICAL = mavlink.MAV_SEVERITY_CRITICAL
SEVERITY_INFO = mavlink.MAV_SEVERITY_INFO
SEVERITY_WARNING = mavlink.MAV_SEVERITY_WARNING

CLIMB_ACCEL_MPS2 = 1.0
"""How fast GUIDED_NOGPS's climb-rate demand may change (WPNAV_ACCEL_Z 100 cm/s²), m/s²."""
GUID_OPTIONS_THRUST = 8
"""GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET's thrust is normalized thrust, not a climb rate."""
LAND_DISARM_AFTER_TOUCHDOWN_S = 2.1
"""LAND: "SIM Hit ground" to "Disarming motors" on the real SITL, s."""
PREARM_BATTERY_TEXT = "Battery 1 below minimum arming voltage"
FORCE_DISARM_MAGIC = 21196
"""COMPONENT_ARM_DISARM param2 that disarms even in the air."""
FS_GCS_LAND = 5
"""FS_GCS_ENABLE's "always LAND"; every other non-zero value returns (RTL) here."""
FS_OPTION_CONTINUE_IF_LANDING = 4
FS_OPTION_CONTINUE_IF_PILOT_CONTROL = 16
PILOT_CONTROLLED_MODES = frozenset({CopterMode.STABILIZE, CopterMode.LOITER})
"""The flown modes that are not ``is_autopilot()`` in ArduCopter (FS_OPTIONS bit 4 keeps them)."""

FLOWN_MODES = frozenset({CopterMode.STABILIZE, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL,
                         CopterMode.LAND, CopterMode.BRAKE, CopterMode.GUIDED_NOGPS})
"""The modes this vehicle flies; others are refused."""
NOT_ARMABLE = frozenset({CopterMode.LAND, CopterMode.RTL, CopterMode.BRAKE})
"""Modes ArduCopter refuses to arm in ("Arm: LAND mode not armable")."""
ALWAYS_GUIDED_FLAG = frozenset({CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL, CopterMode.BRAKE,
                                CopterMode.LAND})
"""Modes whose HEARTBEAT base_mode carries MAV_MODE_FLAG_GUIDED_ENABLED (LAND measured, the
others from ArduCopter's ``GCS_MAVLINK_Copter::base_mode``)."""
_PX4_EQUIVALENT = {
    CopterMode.GUIDED_NOGPS: Px4Mode.OFFBOARD,
    CopterMode.LAND: Px4Mode.AUTO_LAND,
    CopterMode.RTL: Px4Mode.AUTO_RTL,
    CopterMode.STABILIZE: Px4Mode.STABILIZED,
}
"""What the rest of the simulator (EXTENDED_SYS_STATE's landed state) reads as the mode."""

DEFAULT_RATES_HZ: dict[int, float] = {mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0}
"""ArduPilot streams nothing but HEARTBEAT (and STATUSTEXT, PARAM_VALUE, TIMESYNC answers)
until asked (measured)."""
DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT),
    mavlink.MAV_DATA_STREAM_POSITION: (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                       mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS),
}
"""REQUEST_DATA_STREAM groups → the messages of each this vehicle produces (ArduCopter's groups,
measured; MAV_DATA_STREAM_ALL is all of them)."""


def data_stream_messages(stream_id: int) -> tuple[int, ...]:
    """The messages REQUEST_DATA_STREAM(``stream_id``) starts or stops; () for a group we lack."""
    if stream_id == mavlink.MAV_DATA_STREAM_ALL:
        return tuple(m for group in DATA_STREAM_GROUPS.values() for m in group)
    return DATA_STREAM_GROUPS.get(stream_id, ())


# -- parameters -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WireParam:
    """One ArduPilot parameter: its spec and, if the simulation acts on it through the internal
    table, the internal name and the factor from ArduPilot's unit to the internal one."""

    spec: ParamSpec
    internal: str | None = None
    scale: float = 1.0


def _p(name: str, param_type: int, default: float, minimum: float, maximum: float, description: str,
       internal: str | None = None, scale: float = 1.0) -> WireParam:
    return WireParam(ParamSpec(name, param_type, default, minimum, maximum, description), internal, scale)


_INT8, _INT16, _INT32 = mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_INT32
_REAL = PARAM_TYPE_REAL32

WIRE_PARAMS: tuple[WireParam, ...] = tuple(sorted((
    _p("ANGLE_MAX", _INT16, 3000, 2000, 8000, "tilt limit of the position-holding modes, cdeg", "MPC_TILTMAX_AIR", 0.01),
    _p("ARMING_CHECK", _INT32, 1, 0, 0x7FFFFFFF, "pre-arm checks: 0 none, else the battery check (BATT_ARM_VOLT)"),
    _p("BATT_ARM_VOLT", _REAL, 0.0, 0.0, 100.0, "arming refused below this battery voltage, V (0: off)"),
    _p("DISARM_DELAY", _INT8, 10, 0, 127, "armed on the ground this long (s) outside LAND: disarm (0: off)"),
    _p("FS_GCS_ENABLE", _INT8, 0, 0, 7, "GCS failsafe on MAV_GCS_SYSID's heartbeats: 0 off, 5 LAND, else RTL"),
    _p("FS_GCS_TIMEOUT", _REAL, 5.0, 2.0, 120.0, "the GCS failsafe acts after this long without a heartbeat, s"),
    _p("FS_OPTIONS", _INT32, 16, 0, 0xFFFF, "bit 2 (4): a landing goes on; bit 4 (16): pilot-controlled modes go on"),
    _p("GUID_OPTIONS", _INT32, 0, 0, 0xFFFF, "bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust, not a climb rate"),
    _p("GUID_TIMEOUT", _REAL, 3.0, 0.1, 5.0, "GUIDED_NOGPS: setpoints older than this (s) level the vehicle and hold altitude",
       "COM_OF_LOSS_T"),
    _p("LAND_ALT_LOW", _INT16, 1000, 100, 10000, "LAND descends at WPNAV_SPEED_DN above this height, cm"),
    _p("LAND_SPEED", _INT16, 50, 30, 200, "LAND's final descent speed, cm/s", "MPC_LAND_SPEED", 0.01),
    _p("MAV_GCS_SYSID", _INT16, 255, 1, 255, "the ground station whose heartbeats the GCS failsafe watches"),
    _p("MAV_SYSID", _INT16, 1, 1, 255, "this vehicle's MAVLink system id (read-only here: set at start)"),
    _p("MOT_THST_HOVER", _REAL, 0.39, 0.2, 0.8, "hover thrust ArduPilot learned (reported as SITL reports it; "
       "the quad hovers at 0.369 with GUID_OPTIONS bit 3)"),
    _p("PSC_POSZ_P", _REAL, 1.0, 1.0, 1.5, "vertical position gain, 1/s", "MPC_Z_P"),
    _p("PSC_VELZ_P", _REAL, 5.0, 2.0, 8.0, "vertical velocity gain, 1/s", "MPC_Z_VEL_P_ACC"),
    _p("RTL_ALT", _INT32, 1500, 200, 15000, "RTL climbs to at least this height above home, cm", "RTL_RETURN_ALT", 0.01),
    _p("WPNAV_SPEED_DN", _REAL, 150.0, 50.0, 400.0, "climb-rate thrust 0 and LAND above LAND_ALT_LOW descend at this, cm/s",
       "MPC_Z_VEL_MAX_DN", 0.01),
    _p("WPNAV_SPEED_UP", _REAL, 250.0, 50.0, 800.0, "climb-rate thrust 1 climbs at this, cm/s", "MPC_Z_VEL_MAX_UP", 0.01),
), key=lambda p: p.spec.name))
"""ArduPilot's names, types, defaults and units (read from the real 4.7.0-dev SITL); listed in
alphabetical order."""
WIRE_BY_NAME: dict[str, WireParam] = {p.spec.name: p for p in WIRE_PARAMS}

INTERNAL_DEFAULTS: dict[str, float] = {"MPC_THR_HOVER": 0.369, "COM_DISARM_LAND": -1.0, "COM_DISARM_PRFLT": -1.0}
"""Internal-table values of the ArduPilot personality: its quad's hover thrust; PX4's disarm
timers off (the commander here has ArduPilot's)."""


def validate_wire_overrides(overrides: Mapping[str, float]) -> dict[str, float]:
    """Check ArduPilot-named overrides (``--param GUID_OPTIONS=8``); UsageError naming the first bad one."""
    checked: dict[str, float] = {}
    for name, value in overrides.items():
        wire = WIRE_BY_NAME[name]
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise UsageError(f"parameter {name}={value!r} is not a number") from None
        if not (wire.spec.minimum <= number <= wire.spec.maximum):
            raise UsageError(f"parameter {name}={value} outside [{wire.spec.minimum:g}, {wire.spec.maximum:g}]")
        checked[name] = number if wire.spec.param_type == _REAL else float(round(number))
    return checked


class ArduPilotParameters:
    """One vehicle's ArduPilot parameters on the wire; sets write through to ``internal``."""

    def __init__(self, internal: ParameterTable, overrides: Mapping[str, float]) -> None:
        self._internal = internal
        self._values = {p.spec.name: p.spec.default for p in WIRE_PARAMS}
        self._values["MAV_SYSID"] = internal["MAV_SYS_ID"]
        for name, value in overrides.items():
            self._values[name] = value
        for p in WIRE_PARAMS:
            self._write_through(p)
        self.revision = 0

    def _write_through(self, p: WireParam) -> None:
        if p.internal is not None:
            self._internal.set(p.internal, self._values[p.spec.name] * p.scale)

    def __len__(self) -> int:
        return len(WIRE_PARAMS)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def index_of(self, name: str) -> int | None:
        """The index of ``name``, or None when there is no such parameter."""
        p = WIRE_BY_NAME.get(name)
        return None if p is None else WIRE_PARAMS.index(p)

    def spec_at(self, index: int) -> ParamSpec | None:
        """The parameter at ``index``, or None when out of range."""
        return WIRE_PARAMS[index].spec if 0 <= index < len(WIRE_PARAMS) else None

    def wire_value(self, spec: ParamSpec) -> float:
        """PARAM_VALUE's float: the value itself, whatever the type (ArduPilot's encoding)."""
        return float(self._values[spec.name])

    def set_from_wire(self, name: str, wire_value: float, wire_type: int) -> ParamSpec | None:
        """A PARAM_SET: the value is the float sent (any type), clamped, integers rounded; NaN and
        MAV_SYSID leave the value as it was. Returns the spec to echo, None for an unknown name."""
        p = WIRE_BY_NAME.get(name)
        if p is None:
            return None
        value = float(wire_value)
        if name == "MAV_SYSID" or not math.isfinite(value):
            return p.spec
        value = min(max(value, p.spec.minimum), p.spec.maximum)
        if p.spec.param_type != _REAL:
            value = float(round(value))
        if value != self._values[name]:
            self._values[name] = value
            self._write_through(p)
            self.revision += 1
        return p.spec

    def items(self) -> Iterable[tuple[ParamSpec, float]]:
        """Every (spec, value) pair in index order."""
        return ((p.spec, self._values[p.spec.name]) for p in WIRE_PARAMS)


# -- modes and arming -------------------------------------------------------------------------------


class ArduCopterCommander:
    """ArduCopter's mode and arming state machine (no I/O; MAV_RESULT codes and STATUSTEXT lines).

    Attributes:
        copter_mode: the ArduCopter mode flown and reported.
        armed, mode_revision, messages: as :class:`~ftf_offboard.sim.commander.Commander`'s.
        guided_stale: no setpoint for GUID_TIMEOUT (GUIDED_NOGPS levels and holds altitude).
        gcs_failsafe: the GCS failsafe is set (module docstring).
    """

    AUTOPILOT = MAV_AUTOPILOT_ARDUPILOTMEGA
    DOUBLE_MODE_ACK = False
    """ArduPilot answers DO_SET_MODE once."""
    terminated = False
    """No flight termination here (the fleet keeps the motors of a terminated vehicle off)."""

    def __init__(self, wire: ArduPilotParameters, internal: ParameterTable, battery_voltage_v: float) -> None:
        self._wire = wire
        self._internal = internal
        self._battery_v = battery_voltage_v
        self.copter_mode = CopterMode.STABILIZE
        self.armed = False
        self.mode_revision = 0
        self.messages: list[tuple[int, str]] = []
        self.guided_stale = True
        self._landed = True
        self._landed_at_s = 0.0
        self._was_landed = True
        self.gcs_failsafe = False
        self._gcs_seen_s: float | None = None

    @property
    def mode(self) -> Px4Mode:
        """The PX4 mode that flies alike (for the landed state of EXTENDED_SYS_STATE)."""
        return _PX4_EQUIVALENT.get(self.copter_mode, Px4Mode.AUTO_LOITER)

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode: the Copter mode number."""
        return int(self.copter_mode)

    def base_mode(self, offboard_attitude: bool) -> int:
        """HEARTBEAT.base_mode as measured (module docstring)."""
        flags = FLAG_CUSTOM_MODE_ENABLED | FLAG_STABILIZE_ENABLED | FLAG_MANUAL_INPUT_ENABLED
        mode = self.copter_mode
        if mode in ALWAYS_GUIDED_FLAG or (mode is CopterMode.GUIDED_NOGPS and self._landed):
            flags |= FLAG_GUIDED_ENABLED
        return flags | (FLAG_SAFETY_ARMED if self.armed else 0)

    def system_status(self, offboard_signal: bool) -> int:
        """STANDBY on the ground, ACTIVE armed in the air (measured)."""
        return mavlink.MAV_STATE_ACTIVE if self.armed and not self._landed else mavlink.MAV_STATE_STANDBY

    @staticmethod
    def mode_from_do_set_mode(custom_mode: int, custom_sub_mode: int) -> CopterMode | None:
        """DO_SET_MODE's param2 is the Copter mode number (param3 unused)."""
        try:
            return CopterMode(custom_mode)
        except ValueError:
            return None

    @staticmethod
    def mode_from_custom_mode(custom_mode: int) -> CopterMode | None:
        """SET_MODE's custom_mode is the Copter mode number."""
        return ArduCopterCommander.mode_from_do_set_mode(custom_mode, 0)

    def _enter(self, mode: CopterMode) -> None:
        if mode is not self.copter_mode:
            self.copter_mode = mode
            self.mode_revision += 1

    def select_mode(self, mode: CopterMode, offboard_signal: bool) -> int:
        """DO_SET_MODE / SET_MODE: a mode this vehicle flies is entered, armed or not."""
        if mode not in FLOWN_MODES:
            return FAILED
        self._enter(mode)
        return ACCEPTED

    def command_mode(self, mode: Px4Mode) -> int:
        """NAV_LAND → LAND, NAV_RETURN_TO_LAUNCH → RTL; NAV_TAKEOFF is not flown (FAILED)."""
        copter = {Px4Mode.AUTO_LAND: CopterMode.LAND, Px4Mode.AUTO_RTL: CopterMode.RTL}.get(mode)
        if copter is None:
            return FAILED
        self._enter(copter)
        return ACCEPTED

    def _refuse_arm(self, reason: str, prearm: bool) -> int:
        self.messages.append((SEVERITY_CRITICAL, f"Arm: {reason}"))
        if prearm:
            self.messages.append((SEVERITY_CRITICAL, f"PreArm: {reason}"))
        return FAILED

    def arm(self, now_s: float, offboard_signal: bool, landed: bool) -> int:
        """COMPONENT_ARM_DISARM(1): the mode's and (ARMING_CHECK ≠ 0) the battery's checks."""
        if self.armed:
            return ACCEPTED
        if self.copter_mode in NOT_ARMABLE:
            return self._refuse_arm(f"{self.copter_mode.name} mode not armable", prearm=False)
        if self.gcs_failsafe:
            return self._refuse_arm("GCS failsafe on", prearm=False)
        if self._wire["ARMING_CHECK"] != 0 and self._battery_v < self._wire["BATT_ARM_VOLT"]:
            return self._refuse_arm(PREARM_BATTERY_TEXT, prearm=True)
        self.armed = True
        self._landed_at_s = now_s
        self.messages.append((SEVERITY_INFO, "Arming motors"))
        return ACCEPTED

    def disarm(self, landed: bool, forced: bool, reason: str = "Disarming motors") -> int:
        """COMPONENT_ARM_DISARM(0): on the ground, or anywhere with param2 = 21196."""
        if not self.armed:
            return ACCEPTED
        if not landed and not forced:
            return FAILED
        self.armed = False
        self.messages.append((SEVERITY_INFO, reason))
        return ACCEPTED

    def heard(self, system_id: int, now_s: float) -> None:
        """A HEARTBEAT from ``system_id``: the GCS failsafe's, when it is MAV_GCS_SYSID."""
        if system_id == self._wire["MAV_GCS_SYSID"]:
            self._gcs_seen_s = now_s

    def _check_gcs_failsafe(self, now_s: float, landed: bool) -> None:
        """ArduCopter's ``failsafe_gcs_check`` and ``failsafe_gcs_on_event`` (module docstring)."""
        setting = self._wire["FS_GCS_ENABLE"]
        if setting == 0 or self._gcs_seen_s is None:
            return
        silent = now_s - self._gcs_seen_s > self._wire["FS_GCS_TIMEOUT"]
        if self.gcs_failsafe and not silent:
            self.gcs_failsafe = False
            self.messages.append((SEVERITY_WARNING, "GCS Failsafe Cleared"))
        if self.gcs_failsafe or not silent:
            return
        self.gcs_failsafe = True
        options = int(self._wire["FS_OPTIONS"])
        if not self.armed:
            self.messages.append((SEVERITY_WARNING, "GCS Failsafe"))
        elif landed:
            self.messages.append((SEVERITY_WARNING, "GCS Failsafe - Disarming"))
            self.disarm(landed=True, forced=False)
        elif self.copter_mode is CopterMode.LAND and options & FS_OPTION_CONTINUE_IF_LANDING:
            self.messages.append((SEVERITY_WARNING, "GCS Failsafe - Continuing Landing"))
        elif self.copter_mode in PILOT_CONTROLLED_MODES and options & FS_OPTION_CONTINUE_IF_PILOT_CONTROL:
            self.messages.append((SEVERITY_WARNING, "GCS Failsafe - Continuing Pilot Control"))
        else:
            self.messages.append((SEVERITY_WARNING, "GCS Failsafe"))
            self._enter(CopterMode.LAND if setting == FS_GCS_LAND else CopterMode.RTL)

    def update(self, now_s: float, offboard_signal: bool, landed: bool) -> None:
        """Advance to ``now_s``: GUID_TIMEOUT (``offboard_signal`` is fresh within it), the GCS
        failsafe, LAND's and DISARM_DELAY's disarms."""
        self.guided_stale = not offboard_signal
        if landed and not self._was_landed:
            self._landed_at_s = now_s
        self._was_landed = self._landed = landed
        self._check_gcs_failsafe(now_s, landed)
        if not (self.armed and landed):
            return
        on_ground_s = now_s - self._landed_at_s
        if self.copter_mode in (CopterMode.LAND, CopterMode.RTL):      # RTL ends in a landing
            if on_ground_s >= LAND_DISARM_AFTER_TOUCHDOWN_S - self._internal["LNDMC_TRIG_TIME"]:
                self.disarm(landed=True, forced=False)
            return
        delay = self._wire["DISARM_DELAY"]
        if delay > 0 and on_ground_s >= delay:
            self.disarm(landed=True, forced=False)


# -- what each mode flies ---------------------------------------------------------------------------


class ArduCopterNavigator(Navigator):
    """What each ArduCopter mode flies (one vehicle's row of setpoints).

    ``velocity`` reads the vehicle's velocity (world ENU) for GUIDED_NOGPS's climb-rate
    controller; ``outer_period_s`` is how often :meth:`update` runs.
    """

    def __init__(self, row: int, home_enu: np.ndarray, params: ParameterTable, wire: ArduPilotParameters,
                 velocity: Callable[[], np.ndarray], outer_period_s: float) -> None:
        super().__init__(row, home_enu, params)
        self._wire = wire
        self._velocity = velocity
        self._dt_s = outer_period_s
        self._hold_z: float | None = None
        self._climb_target_z: float | None = None
        self._climb_demand_mps = 0.0

    def update(self, commander: ArduCopterCommander, setpoints: Setpoints,  # type: ignore[override]
               position: np.ndarray, euler: np.ndarray, landed: bool) -> None:
        """Write this vehicle's setpoint row for the commander's mode and state."""
        row, params = self.row, self._params
        if commander.mode_revision != self._revision:
            self._revision = commander.mode_revision
            self._anchor = np.array(position, dtype=float)
            self._phase = 0
            self._hold_z = self._climb_target_z = None
        if not commander.armed:
            setpoints.set_idle(row)
            self._hold_z = self._climb_target_z = None
            return
        mode = commander.copter_mode
        climb, descent = params["MPC_Z_VEL_MAX_UP"], params["MPC_Z_VEL_MAX_DN"]
        if mode is CopterMode.GUIDED_NOGPS:
            self._guided_nogps(commander, setpoints, position, euler, landed)
            return
        if mode is CopterMode.GUIDED and self.offboard is not None and self.offboard.kind == KIND_POSITION:
            self._apply_offboard(setpoints, euler, climb, descent)
            return
        if landed and not (mode is CopterMode.RTL and self._phase < 2):
            setpoints.set_idle(row)
            return
        if mode is CopterMode.LAND:
            height = position[2] - self.home_enu[2]
            speed = descent if height > self._wire["LAND_ALT_LOW"] / 100.0 else params["MPC_LAND_SPEED"]
            setpoints.set_position(row, (self._anchor[0], self._anchor[1], math.nan), velocity=(0.0, 0.0, -speed),
                                   climb_limit_mps=speed, descent_limit_mps=speed)
        elif mode is CopterMode.RTL:
            self._return(setpoints, position, climb, descent)
        elif mode is CopterMode.STABILIZE:
            setpoints.set_idle(row)
        else:
            setpoints.set_position(row, tuple(self._anchor), climb_limit_mps=climb, descent_limit_mps=descent)

    def _guided_nogps(self, commander: ArduCopterCommander, setpoints: Setpoints, position: np.ndarray,
                      euler: np.ndarray, landed: bool) -> None:
        row, sp = self.row, self.offboard
        if commander.guided_stale or sp is None:
            self._climb_target_z = None
            if landed:
                setpoints.set_idle(row)
                return
            if self._hold_z is None:
                self._hold_z = float(position[2])
            setpoints.set_position(row, (math.nan, math.nan, self._hold_z),
                                   climb_limit_mps=self._params["MPC_Z_VEL_MAX_UP"],
                                   descent_limit_mps=self._params["MPC_Z_VEL_MAX_DN"])
            return
        self._hold_z = None
        if int(self._wire["GUID_OPTIONS"]) & GUID_OPTIONS_THRUST:
            self._climb_target_z = None
            self._apply_offboard(setpoints, euler, 0.0, 0.0)
            return
        thrust = self._climb_rate_thrust(sp.thrust, sp.attitude, position, landed)
        if sp.kind == KIND_ATTITUDE:
            setpoints.set_attitude(row, sp.attitude, thrust)
        else:
            setpoints.set_rates(row, sp.body_rates_flu, thrust, euler)

    def _climb_rate_thrust(self, demand: float, attitude: np.ndarray, position: np.ndarray, landed: bool) -> float:
        """Thrust for the climb-rate meaning of ``demand`` (0.5 holds, 1 climbs at WPNAV_SPEED_UP,
        0 descends at WPNAV_SPEED_DN): the demand changes at most CLIMB_ACCEL_MPS2 (ArduPilot's
        WPNAV_ACCEL_Z) and is integrated into an altitude target flown by the
        PSC_POSZ_P / PSC_VELZ_P cascade, hover-thrust fed forward with the tilt compensated."""
        demand = min(max(demand, 0.0), 1.0)
        if demand >= 0.5:
            rate = (demand - 0.5) * 2.0 * self._wire["WPNAV_SPEED_UP"] / 100.0
        else:
            rate = -(0.5 - demand) * 2.0 * self._wire["WPNAV_SPEED_DN"] / 100.0
        if landed and rate <= 0.0:
            self._climb_target_z = None
            self._climb_demand_mps = 0.0
            return 0.0
        if self._climb_target_z is None:
            self._climb_target_z = float(position[2])
            self._climb_demand_mps = 0.0
        step = CLIMB_ACCEL_MPS2 * self._dt_s
        self._climb_demand_mps += min(max(rate - self._climb_demand_mps, -step), step)
        self._climb_target_z += self._climb_demand_mps * self._dt_s
        params = self._params
        velocity_target = self._climb_demand_mps + params["MPC_Z_P"] * (self._climb_target_z - position[2])
        accel = params["MPC_Z_VEL_P_ACC"] * (velocity_target - float(self._velocity()[2]))
        hover = params["MPC_THR_HOVER"]
        tilt = max(math.cos(attitude[0]) * math.cos(attitude[1]), 0.5)
        return min(max(hover * (1.0 + accel / STANDARD_GRAVITY_MPS2) / tilt, 0.0), 1.0)
