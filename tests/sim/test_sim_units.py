"""The simulator's pure parts: commander, parameters, stream schedule, clock, physics, firmware."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.errors import UsageError
from ftf_offboard.mavlink.px4 import Px4Mode
from ftf_offboard.model import QuadrotorParams
from ftf_offboard.sim.clock import LockstepGate, SimClock
from ftf_offboard.sim.commander import ACCEPTED, TEMPORARILY_REJECTED, Commander
from ftf_offboard.sim.firmware import PositionGains, Setpoints, position_control
from ftf_offboard.sim.params import ParameterTable, decode_param_value, encode_param_value, validate_overrides
from ftf_offboard.sim.physics import FleetDynamics, thrust_force
from ftf_offboard.sim.streams import ONBOARD_RATES_HZ, StreamSchedule
from ftf_offboard.sim.swarm import SwarmOptions


def _commander(**overrides: float) -> Commander:
    return Commander(ParameterTable(validate_overrides(overrides), system_id=1))


def test_commander_boots_in_hold_and_allows_offboard_while_disarmed() -> None:
    commander = _commander()
    assert commander.mode is Px4Mode.AUTO_LOITER and not commander.armed
    assert commander.base_mode(False) == 29 and commander.system_status(False) == mavlink.MAV_STATE_STANDBY
    assert commander.select_mode(Px4Mode.OFFBOARD, offboard_signal=False) == ACCEPTED
    assert commander.system_status(False) == mavlink.MAV_STATE_UNINIT
    assert commander.arm(0.0, offboard_signal=False, landed=True) == TEMPORARILY_REJECTED
    assert commander.arm(0.0, offboard_signal=True, landed=True) == ACCEPTED
    assert commander.base_mode(True) == 145


def test_commander_refuses_offboard_and_manual_modes_when_armed() -> None:
    commander = _commander()
    assert commander.arm(0.0, offboard_signal=False, landed=True) == ACCEPTED
    assert commander.select_mode(Px4Mode.OFFBOARD, offboard_signal=False) == TEMPORARILY_REJECTED
    assert commander.select_mode(Px4Mode.POSCTL, offboard_signal=True) == TEMPORARILY_REJECTED
    assert commander.mode is Px4Mode.AUTO_LOITER
    assert commander.disarm(landed=False, forced=False) == TEMPORARILY_REJECTED
    assert commander.disarm(landed=False, forced=True) == ACCEPTED


@pytest.mark.parametrize(
    "action, mode, armed",
    [(0, Px4Mode.POSCTL, True), (3, Px4Mode.AUTO_RTL, True), (4, Px4Mode.AUTO_LAND, True),
     (5, Px4Mode.AUTO_LOITER, True), (7, Px4Mode.OFFBOARD, False)],
)
def test_offboard_loss_action(action: int, mode: Px4Mode, armed: bool) -> None:
    commander = _commander(COM_OBL_RC_ACT=action)
    commander.select_mode(Px4Mode.OFFBOARD, offboard_signal=True)
    commander.arm(0.0, offboard_signal=True, landed=True)
    commander.update(1.0, offboard_signal=True, landed=False)
    commander.update(2.0, offboard_signal=False, landed=False)
    assert (commander.mode, commander.armed) == (mode, armed)
    assert ("Failsafe activated" in (text for _, text in commander.messages))
    assert commander.failsafe == armed


def test_auto_disarm_after_landing_and_without_takeoff() -> None:
    commander = _commander(COM_DISARM_LAND=2.0, COM_DISARM_PRFLT=5.0)
    commander.arm(0.0, offboard_signal=False, landed=True)
    commander.update(4.9, offboard_signal=False, landed=True)
    assert commander.armed
    commander.update(5.0, offboard_signal=False, landed=True)
    assert not commander.armed
    commander.arm(10.0, offboard_signal=False, landed=True)
    commander.update(11.0, offboard_signal=False, landed=False)
    commander.update(20.0, offboard_signal=False, landed=True)
    commander.update(21.9, offboard_signal=False, landed=True)
    assert commander.armed
    commander.update(22.0, offboard_signal=False, landed=True)
    assert not commander.armed and commander.messages[-1][1] == "Disarmed by landing"


def test_int32_parameters_travel_bytewise() -> None:
    wire = encode_param_value(1, mavlink.MAV_PARAM_TYPE_INT32)
    assert wire == struct.unpack("<f", struct.pack("<i", 1))[0]
    assert decode_param_value(wire, mavlink.MAV_PARAM_TYPE_INT32) == 1.0
    assert encode_param_value(0.5, mavlink.MAV_PARAM_TYPE_REAL32) == 0.5


def test_parameter_set_clamps_refuses_nan_and_keeps_the_system_id() -> None:
    table = ParameterTable({}, system_id=4)
    assert table["MAV_SYS_ID"] == 4
    table.set_from_wire("MPC_THR_HOVER", 5.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert table["MPC_THR_HOVER"] == 0.8
    table.set_from_wire("MPC_THR_HOVER", math.nan, mavlink.MAV_PARAM_TYPE_REAL32)
    assert table["MPC_THR_HOVER"] == 0.8
    table.set_from_wire("MAV_SYS_ID", encode_param_value(9, 6), 6)
    assert table["MAV_SYS_ID"] == 4
    assert table.set_from_wire("NO_SUCH_PARAM", 1.0, 9) is None
    names = [spec.name for spec, _ in table.items()]
    assert names == sorted(names)


def test_overrides_are_checked() -> None:
    with pytest.raises(UsageError, match="NOPE"):
        validate_overrides({"NOPE": 1.0})
    with pytest.raises(UsageError, match="MPC_THR_HOVER"):
        validate_overrides({"MPC_THR_HOVER": 0.95})


def test_stream_schedule_aligns_to_its_interval_and_obeys_set_interval() -> None:
    schedule = StreamSchedule(ONBOARD_RATES_HZ, now_us=0)
    assert schedule.set_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000, now_us=5_000)
    due = [t for t in range(0, 200_001, 1_000)
           if mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED in schedule.pop_due(t)]
    assert due == list(range(20_000, 200_001, 20_000))
    assert schedule.set_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1, now_us=200_000)
    assert mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED not in schedule.pop_due(400_000)
    assert schedule.interval_us(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED) == 0
    assert not schedule.set_interval(mavlink.MAVLINK_MSG_ID_COMMAND_LONG, 20_000, now_us=0)


def test_clock_follows_wall_times_speed_in_whole_steps() -> None:
    wall = [100.0]
    clock = SimClock(1000, speed=4.0, wall=lambda: wall[0])
    wall[0] += 0.0105
    assert clock.realtime_target_us(clock.step_us) == 42_000
    assert clock.realtime_target_us(20_000) == 40_000


def test_lockstep_gate_waits_for_each_streaming_vehicle_and_drops_the_silent() -> None:
    gate = LockstepGate(3, timeout_s=0.25)
    gate.mark_advanced(0.0)
    gate.on_setpoint(0)
    waited = gate.waited_for([0, 1])
    assert gate.missing(waited) == [1]
    gate.drop([1])
    assert gate.waited_for([0, 1]) == [0] and gate.missing([0]) == []
    gate.mark_advanced(0.1)
    assert gate.missing([0]) == [0]
    gate.on_setpoint(1)
    assert gate.waited_for([0, 1]) == [0, 1]


def test_lockstep_gate_wakes_its_loop_only_for_the_setpoint_that_ends_the_wait_or_changes_the_set() -> None:
    """Vehicles 0–2 stream, 3 is dropped: the loop waits for 0 and 2 (1 already delivered). A
    second setpoint from 1 and the first of 0 leave it asleep; 2's completes the period and
    wakes it; the dropped vehicle's return wakes it too. After an advance, any setpoint wakes."""
    gate = LockstepGate(4, timeout_s=0.25)
    gate.mark_advanced(0.0)
    assert gate.on_setpoint(1)  # no wait named yet
    gate.drop([3])
    waited = gate.waited_for([0, 1, 2, 3])
    missing = gate.missing(waited)
    assert waited == [0, 1, 2] and missing == [0, 2]
    gate.await_setpoints(waited, missing)
    assert not gate.on_setpoint(1)
    assert not gate.on_setpoint(0)
    assert gate.on_setpoint(2)
    assert gate.missing(waited) == []
    gate.await_setpoints(waited, [])
    assert gate.on_setpoint(3) and gate.waited_for([0, 1, 2, 3]) == [0, 1, 2, 3]
    gate.mark_advanced(0.02)
    assert gate.on_setpoint(0)


def test_ground_holds_a_vehicle_that_does_not_lift_and_releases_one_that_does() -> None:
    params = QuadrotorParams()
    dynamics = FleetDynamics([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]], params)
    hover = np.array([0.5, 0.5])
    thrust = thrust_force(np.array([0.4, 0.6]), params.mass, params.g, hover)
    for k in range(200):
        dynamics.step(thrust, np.zeros((2, 3)), k * 0.001, 0.001)
    z = dynamics.state.positions[:, 2]
    assert z[0] == 1.0 and dynamics.in_contact[0]
    assert z[1] == pytest.approx(0.5 * (0.2 * params.g) * 0.2**2, rel=0.05) and not dynamics.in_contact[1]


def test_thrust_at_hover_thrust_balances_gravity() -> None:
    params = QuadrotorParams()
    force = thrust_force(np.array([0.5, 1.0, 2.0]), params.mass, params.g, np.array([0.5, 0.5, 0.5]))
    assert force == pytest.approx([params.mass * params.g, 2 * params.mass * params.g, 2 * params.mass * params.g])


def test_position_loop_tilts_towards_a_northern_target_and_holds_altitude() -> None:
    params = QuadrotorParams()
    dynamics = FleetDynamics([[0.0, 0.0, 5.0]], params)
    setpoints = Setpoints(1)
    setpoints.set_position(0, (0.0, 3.0, 5.0))
    euler, thrust = position_control(dynamics.state, np.array([0]), setpoints, PositionGains(), params)
    roll, pitch, yaw = euler[0]
    assert pitch > 0.1 and abs(roll) < 1e-9, "ENU pitch > 0 at yaw 90° tips the thrust north"
    assert thrust[0] > 0.5 and yaw == pytest.approx(math.pi / 2)


def test_swarm_options_reject_bad_values() -> None:
    with pytest.raises(UsageError, match="count"):
        SwarmOptions(count=0).validated()
    with pytest.raises(UsageError, match="lockstep period"):
        SwarmOptions(lockstep_period_s=0.0125).validated()
    with pytest.raises(UsageError, match="initial positions"):
        SwarmOptions(count=2, initial_positions_enu=[[0, 0, 0]]).validated()
    positions, overrides = SwarmOptions(count=2, disturbances=False).validated()
    assert positions.shape == (2, 3) and overrides["SIM_DIST_ROLL"] == 0.0
    with pytest.raises(UsageError, match="count must be 1–254"):
        SwarmOptions(count=300).validated()
    with pytest.raises(UsageError, match="exclude each other"):
        SwarmOptions(count=2, vehicles_per_target_port=1, single_target_port=True).validated()
    with pytest.raises(UsageError, match="vehicles per target port must be 1–254"):
        SwarmOptions(count=2, vehicles_per_target_port=255).validated()
    with pytest.raises(UsageError, match=r"system ids 100\.\.299"):
        SwarmOptions(count=300, vehicles_per_target_port=200, system_id_base=100).validated()


def test_vehicles_share_target_ports_by_k_with_system_ids_modulo_k() -> None:
    options = SwarmOptions(count=450, target_base_port=20000, vehicles_per_target_port=200, system_id_base=3)
    positions, _ = options.validated()
    assert positions.shape == (450, 3)
    assert [options.target_port(i) for i in (0, 199, 200, 399, 400, 449)] == [20000, 20000, 20001, 20001, 20002, 20002]
    assert [options.system_id(i) for i in (0, 199, 200, 449)] == [3, 202, 3, 52]
    unshared = SwarmOptions(count=3, target_base_port=20000)
    assert [unshared.target_port(i) for i in range(3)] == [20000, 20001, 20002]
    assert [unshared.system_id(i) for i in range(3)] == [1, 2, 3]


def test_return_climbs_flies_home_lands_and_disarms() -> None:
    from ftf_offboard.sim.fleet import Fleet

    clock = SimClock(1000, speed=1.0)
    overrides = validate_overrides({"RTL_RETURN_ALT": 2.0, "MPC_LAND_SPEED": 1.5, "COM_DISARM_LAND": 0.5,
                                    "LNDMC_TRIG_TIME": 0.3, "MIS_TAKEOFF_ALT": 1.0})
    fleet = Fleet(np.array([[1.0, 1.0, 0.0]]), [1], overrides, clock)
    commander = fleet.commanders[0]
    assert commander.arm(0.0, offboard_signal=False, landed=True) == ACCEPTED
    commander.command_mode(Px4Mode.AUTO_TAKEOFF)
    fleet.advance_to(3_000_000)
    assert commander.mode is Px4Mode.AUTO_LOITER
    fleet.dynamics.state.positions[0, :2] += (2.0, -1.5)
    commander.command_mode(Px4Mode.AUTO_RTL)
    highest = 0.0
    for _ in range(40):
        fleet.advance_to(clock.now_us + 500_000)
        highest = max(highest, fleet.dynamics.state.positions[0, 2])
        if not commander.armed:
            break
    assert not commander.armed, "landed at home and disarmed"
    assert highest == pytest.approx(2.0, abs=0.15)
    assert fleet.dynamics.state.positions[0] == pytest.approx([1.0, 1.0, 0.0], abs=0.3)
