"""The simulated vehicle's parameter table and PX4's on-the-wire value encoding.

Every parameter here changes the vehicle's behaviour (nothing is decorative), some only under
one inner-loop personality. The PX4 names keep PX4's meaning and default (PX4 v1.16.0
sihsim_quadx, read from the real binary); the ``MC_*`` attitude/rate gains, IMU_* filters and
``SIH_*`` airframe act in the ``px4`` personality; the ``FTF_*`` names carry the paper's
attitude-loop constants (law (27), observer (24), differentiator (30)) and ``SIM_TAU_MAX`` its
torque limit, acting in the ``paper`` personality; ``SIM_DIST_*`` (disturbance amplitudes) act in
both.

PX4 sends INT32 parameters **bytewise**: the int's four bytes travel in PARAM_VALUE's float field
(MAV_SYS_ID = 1 arrives as the float 1.4e-45). REAL32 parameters travel as floats. The table is
listed in index order = alphabetical order of names, as PX4 does.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.errors import UsageError
from ftf_offboard.laws import PAPER_TIME_CONSTANT_S, AttitudeGains, ObserverGains
from ftf_offboard.model import PAPER_DISTURBANCE_BOUND_NM

_ATTITUDE = AttitudeGains()
_OBSERVER = ObserverGains()

PARAM_TYPE_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
PARAM_TYPE_INT32 = mavlink.MAV_PARAM_TYPE_INT32
_INTEGER_TYPES = frozenset(
    {
        mavlink.MAV_PARAM_TYPE_UINT8,
        mavlink.MAV_PARAM_TYPE_INT8,
        mavlink.MAV_PARAM_TYPE_UINT16,
        mavlink.MAV_PARAM_TYPE_INT16,
        mavlink.MAV_PARAM_TYPE_UINT32,
        mavlink.MAV_PARAM_TYPE_INT32,
    }
)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its name, MAVLink type, default and the closed range a set is clamped to."""

    name: str
    param_type: int
    default: float
    minimum: float
    maximum: float
    description: str


def _real(name: str, default: float, minimum: float, maximum: float, description: str) -> ParamSpec:
    return ParamSpec(name, PARAM_TYPE_REAL32, default, minimum, maximum, description)


def _int(name: str, default: int, minimum: int, maximum: int, description: str) -> ParamSpec:
    return ParamSpec(name, PARAM_TYPE_INT32, float(default), float(minimum), float(maximum), description)


_SPECS: tuple[ParamSpec, ...] = (
    _real("COM_DISARM_LAND", 2.0, -1.0, 20.0, "auto-disarm this many s after landing (≤ 0: off)"),
    _real("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "auto-disarm this many s after arming without takeoff (≤ 0: off)"),
    _real("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "offboard setpoints older than this (s) are lost"),
    _int("COM_OBL_RC_ACT", 0, 0, 7, "offboard-loss action: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
    _real("FTF_ATT_AD", _ATTITUDE.ad, 0.01, 100.0, "attitude law (27) rate gain a_d"),
    _real("FTF_ATT_AP", _ATTITUDE.ap, 0.01, 100.0, "attitude law (27) angle gain a_p"),
    _real("FTF_ATT_BETA1", _ATTITUDE.beta1, 0.05, 0.99, "attitude law (27) exponent β1 (0 < β1 < 1)"),
    _real("FTF_ATT_BETA1P", _ATTITUDE.beta1_prime, 1.01, 3.0, "attitude law (27) exponent β1' (> 1)"),
    _real("FTF_DIFF_TC", PAPER_TIME_CONSTANT_S, 0.002, 1.0, "differentiator (30) time constant Tc, s"),
    _real("FTF_OBS_ALPHA", _OBSERVER.alpha, 1.01, 3.0, "observer (24) exponent α (> 1)"),
    _real("FTF_OBS_RHO1", _OBSERVER.rho1, 0.01, 1000.0, "observer (24) gain ρ1"),
    _real("FTF_OBS_RHO2", _OBSERVER.rho2, 0.01, 1000.0, "observer (24) gain ρ2"),
    _real("FTF_OBS_RHO3", _OBSERVER.rho3, 0.01, 1000.0, "observer (24) gain ρ3 (must exceed |d(d/J)/dt| ≈ 1.364 rad/s³)"),
    _real("IMU_DGYRO_CUTOFF", 30.0, 1.0, 1000.0, "px4: low-pass on the rate derivative of the D term, Hz"),
    _real("IMU_GYRO_CUTOFF", 40.0, 1.0, 1000.0, "px4: low-pass on the gyro the rate controller reads, Hz"),
    _int("IMU_INTEG_RATE", 250, 100, 1000, "px4: IMU sample rate the attitude/rate controllers run at (one sample of actuator delay), Hz"),
    _real("LNDMC_TRIG_TIME", 1.0, 0.1, 10.0, "ground contact lasting this long (s) is a landing"),
    _real("MC_PITCHRATE_D", 0.003, 0.0, 0.1, "px4: pitch rate D gain, normalized torque per rad/s²"),
    _real("MC_PITCHRATE_I", 0.2, 0.0, 1.5, "px4: pitch rate I gain, normalized torque per rad"),
    _real("MC_PITCHRATE_K", 1.0, 0.01, 5.0, "px4: factor on the pitch rate P, I, D gains"),
    _real("MC_PITCHRATE_MAX", 220.0, 10.0, 1800.0, "pitch rate limit (px4: of the rate setpoint; paper: of Θ̇_d), deg/s"),
    _real("MC_PITCHRATE_P", 0.15, 0.01, 0.6, "px4: pitch rate P gain, normalized torque per rad/s"),
    _real("MC_PITCH_P", 6.5, 0.0, 12.0, "px4: pitch attitude P gain, 1/s"),
    _real("MC_PR_INT_LIM", 0.3, 0.0, 1.0, "px4: pitch rate integrator limit, normalized torque"),
    _real("MC_ROLLRATE_D", 0.003, 0.0, 0.1, "px4: roll rate D gain, normalized torque per rad/s²"),
    _real("MC_ROLLRATE_I", 0.2, 0.0, 1.5, "px4: roll rate I gain, normalized torque per rad"),
    _real("MC_ROLLRATE_K", 1.0, 0.01, 5.0, "px4: factor on the roll rate P, I, D gains"),
    _real("MC_ROLLRATE_MAX", 220.0, 10.0, 1800.0, "roll rate limit (px4: of the rate setpoint; paper: of Θ̇_d), deg/s"),
    _real("MC_ROLLRATE_P", 0.15, 0.01, 0.5, "px4: roll rate P gain, normalized torque per rad/s"),
    _real("MC_ROLL_P", 6.5, 0.0, 12.0, "px4: roll attitude P gain, 1/s"),
    _real("MC_RR_INT_LIM", 0.3, 0.0, 1.0, "px4: roll rate integrator limit, normalized torque"),
    _real("MC_YAWRATE_D", 0.0, 0.0, 0.1, "px4: yaw rate D gain, normalized torque per rad/s²"),
    _real("MC_YAWRATE_I", 0.1, 0.0, 1.5, "px4: yaw rate I gain, normalized torque per rad"),
    _real("MC_YAWRATE_K", 1.0, 0.01, 5.0, "px4: factor on the yaw rate P, I, D gains"),
    _real("MC_YAWRATE_MAX", 200.0, 10.0, 1800.0, "yaw rate limit (px4: of the rate setpoint; paper: of Θ̇_d), deg/s"),
    _real("MC_YAWRATE_P", 0.2, 0.0, 0.6, "px4: yaw rate P gain, normalized torque per rad/s"),
    _real("MC_YAW_P", 2.8, 0.0, 5.0, "px4: yaw attitude P gain, 1/s"),
    _real("MC_YAW_TQ_CUTOFF", 2.0, 0.0, 10.0, "px4: low-pass on the yaw torque, Hz"),
    _real("MC_YAW_WEIGHT", 0.4, 0.0, 1.0, "px4: weight of yaw against roll/pitch in the attitude error (0..1)"),
    _real("MC_YR_INT_LIM", 0.3, 0.0, 1.0, "px4: yaw rate integrator limit, normalized torque"),
    _int("MAV_SYS_ID", 1, 1, 254, "this vehicle's MAVLink system id (read-only here: set at start)"),
    _int("MAV_TYPE", 2, 2, 2, "MAV_TYPE reported in HEARTBEAT: 2 quadrotor"),
    _real("MIS_TAKEOFF_ALT", 2.5, 0.0, 100.0, "NAV_TAKEOFF climbs this high above home, m"),
    _real("MPC_LAND_SPEED", 0.7, 0.2, 3.0, "descent speed of Land, Return's landing and failsafe descents, m/s"),
    _real("MPC_THR_HOVER", 0.5, 0.1, 0.8, "paper: normalized thrust that hovers (thrust force = thrust·m·g / MPC_THR_HOVER); px4: unused, the hover thrust is SIH's m·g/(4·SIH_T_MAX), as PX4's hover-thrust estimator learns it"),
    _real("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "position controller's tilt limit, degrees"),
    _real("MPC_TKO_SPEED", 1.5, 0.6, 5.0, "takeoff climb speed, m/s"),
    _real("MPC_XY_P", 0.95, 0.0, 5.0, "position controller: horizontal position gain, 1/s"),
    _real("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "position controller: horizontal speed limit, m/s"),
    _real("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0, "position controller: horizontal velocity gain, 1/s"),
    _real("MPC_Z_P", 1.0, 0.1, 1.5, "position controller: vertical position gain, 1/s"),
    _real("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "position controller: descent speed limit, m/s"),
    _real("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "position controller: climb speed limit, m/s"),
    _real("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "position controller: vertical velocity gain, 1/s"),
    _real("RTL_RETURN_ALT", 30.0, 0.0, 150.0, "Return climbs to at least this height above home, m"),
    _real("SIH_IXX", 0.025, 1e-4, 10.0, "px4: roll inertia, kg·m²"),
    _real("SIH_IYY", 0.025, 1e-4, 10.0, "px4: pitch inertia, kg·m²"),
    _real("SIH_IZZ", 0.030, 1e-4, 10.0, "px4: yaw inertia, kg·m²"),
    _real("SIH_KDV", 1.0, 0.0, 10.0, "px4: linear drag, N per m/s"),
    _real("SIH_KDW", 0.025, 0.0, 10.0, "px4: angular damping, N·m per rad/s"),
    _real("SIH_L_PITCH", 0.2, 0.0, 10.0, "px4: pitch moment arm, m"),
    _real("SIH_L_ROLL", 0.2, 0.0, 10.0, "px4: roll moment arm, m"),
    _real("SIH_MASS", 1.0, 0.01, 50.0, "px4: vehicle mass, kg"),
    _real("SIH_Q_MAX", 0.1, 0.0, 10.0, "px4: reaction torque of one motor at full command, N·m"),
    _real("SIH_T_MAX", 5.0, 0.1, 100.0, "px4: thrust of one motor at full command, N"),
    _real("SIH_T_TAU", 0.05, 0.001, 1.0, "px4: motor time constant, s"),
    _real("SIM_DIST_PITCH", float(PAPER_DISTURBANCE_BOUND_NM[1]), 0.0, 1.0, "amplitude of the paper's pitch disturbance d_2, N·m"),
    _real("SIM_DIST_ROLL", float(PAPER_DISTURBANCE_BOUND_NM[0]), 0.0, 1.0, "amplitude of the paper's roll disturbance d_1, N·m"),
    _real("SIM_DIST_YAW", float(PAPER_DISTURBANCE_BOUND_NM[2]), 0.0, 1.0, "amplitude of the paper's yaw disturbance d_3, N·m"),
    _real("SIM_TAU_MAX", 2.0, 0.01, 100.0, "paper: limit on each control input τ of (3), N (τ3: N·m/c)"),
    _int("SYS_AUTOSTART", 10040, 0, 9999999, "airframe id reported (10040: PX4's sihsim_quadx)"),
)

PARAM_SPECS: tuple[ParamSpec, ...] = tuple(sorted(_SPECS, key=lambda spec: spec.name))
"""Every parameter, in index order (alphabetical, as PX4 lists them)."""

SPECS_BY_NAME: dict[str, ParamSpec] = {spec.name: spec for spec in PARAM_SPECS}

DISTURBANCE_AMPLITUDE_PARAMS = ("SIM_DIST_ROLL", "SIM_DIST_PITCH", "SIM_DIST_YAW")
"""The amplitude parameters of the paper's disturbances d_1, d_2, d_3, in axis order."""


def encode_param_value(value: float, param_type: int) -> float:
    """The float PARAM_VALUE.param_value carries for ``value``: INT32 bytewise, as PX4 sends it."""
    if param_type == PARAM_TYPE_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_param_value(wire_value: float, wire_type: int) -> float:
    """The value a PARAM_SET carries: integer types bytewise (PX4's encoding), floats as they are."""
    if wire_type in _INTEGER_TYPES:
        return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
    return float(wire_value)


def validate_overrides(overrides: Mapping[str, float]) -> dict[str, float]:
    """Check parameter overrides given by a person; raise UsageError naming the first bad one."""
    checked: dict[str, float] = {}
    for name, value in overrides.items():
        spec = SPECS_BY_NAME.get(name)
        if spec is None:
            raise UsageError(f"unknown parameter {name!r} (known: {', '.join(SPECS_BY_NAME)})")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise UsageError(f"parameter {name}={value!r} is not a number") from None
        if not (spec.minimum <= number <= spec.maximum):
            raise UsageError(f"parameter {name}={value} outside [{spec.minimum:g}, {spec.maximum:g}]")
        checked[name] = round(number) if spec.param_type == PARAM_TYPE_INT32 else number
    return checked


class ParameterTable:
    """One vehicle's parameters: read by name, set by PARAM_SET, kept for the run."""

    def __init__(self, overrides: Mapping[str, float], system_id: int) -> None:
        """Start from the defaults, then apply ``overrides`` (already validated) and the system id."""
        self._values: dict[str, float] = {spec.name: spec.default for spec in PARAM_SPECS}
        self._values.update(overrides)
        self._values["MAV_SYS_ID"] = float(system_id)
        self.revision = 0
        """Incremented by every accepted set, so dependants can refresh lazily."""

    def __len__(self) -> int:
        return len(PARAM_SPECS)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def index_of(self, name: str) -> int | None:
        """The index of ``name`` in the list, or None when there is no such parameter."""
        spec = SPECS_BY_NAME.get(name)
        return None if spec is None else PARAM_SPECS.index(spec)

    def spec_at(self, index: int) -> ParamSpec | None:
        """The parameter at ``index``, or None when out of range."""
        return PARAM_SPECS[index] if 0 <= index < len(PARAM_SPECS) else None

    def wire_value(self, spec: ParamSpec) -> float:
        """The value of ``spec`` as PARAM_VALUE carries it."""
        return encode_param_value(self._values[spec.name], spec.param_type)

    def set_from_wire(self, name: str, wire_value: float, wire_type: int) -> ParamSpec | None:
        """Apply a PARAM_SET; returns the parameter (to echo), or None for an unknown name.

        Non-finite values are refused (the value stays); others are clamped to the parameter's
        range, integers rounded. MAV_SYS_ID is fixed for the run.
        """
        spec = SPECS_BY_NAME.get(name)
        if spec is None:
            return None
        value = decode_param_value(wire_value, wire_type)
        if spec.name == "MAV_SYS_ID" or not math.isfinite(value):
            return spec
        value = min(max(value, spec.minimum), spec.maximum)
        if spec.param_type == PARAM_TYPE_INT32:
            value = float(round(value))
        if value != self._values[spec.name]:
            self._values[spec.name] = value
            self.revision += 1
        return spec

    def set(self, name: str, value: float) -> None:
        """Set ``name`` to ``value`` as it is (another personality's parameter table writes
        through here, in its own units converted); counts as a change."""
        if self._values[name] != value:
            self._values[name] = float(value)
            self.revision += 1

    def items(self) -> Iterable[tuple[ParamSpec, float]]:
        """Every (spec, value) pair in index order."""
        return ((spec, self._values[spec.name]) for spec in PARAM_SPECS)
