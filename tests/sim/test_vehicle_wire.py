"""The simulated vehicle seen by a pymavlink ground station over real UDP (lockstep where timed)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.mavlink.px4 import Px4Mode
from tests.sim.conftest import Client, fly_for, running_swarm, start_offboard

pytestmark = pytest.mark.timeout(60)

HOLD = Px4Mode.AUTO_LOITER.custom_mode
OFFBOARD = Px4Mode.OFFBOARD.custom_mode


def test_heartbeat_identity_and_requests() -> None:
    with running_swarm(system_id_base=7) as (_, port):
        client = Client(port, target_system=7)
        heartbeat = client.heartbeat()
        assert heartbeat.get_srcSystem() == 7 and heartbeat.get_srcComponent() == 1
        assert (heartbeat.type, heartbeat.autopilot) == (2, 12)
        assert (heartbeat.base_mode, heartbeat.custom_mode, heartbeat.system_status) == (29, HOLD, 3)
        assert client.command_acks(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == [0]
        version = client.wait("AUTOPILOT_VERSION")
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        assert version.flight_sw_version >> 16 == (1 << 8 | 16)
        assert client.command_acks(mavlink.MAV_CMD_REQUEST_MESSAGE, 60000) == [mavlink.MAV_RESULT_DENIED]
        assert client.command_acks(31999) == [mavlink.MAV_RESULT_UNSUPPORTED]
        assert client.command_acks(mavlink.MAV_CMD_REQUEST_MESSAGE, 242) == [0]
        home = client.wait("HOME_POSITION")
        assert abs(home.latitude - 473977420) <= 1 and abs(home.longitude - 85455940) <= 1
        client.close()


def test_offboard_needs_setpoints_when_armed() -> None:
    with running_swarm(lockstep=True) as (_, port):
        client = Client(port)
        client.heartbeat()
        # Disarmed, PX4 accepts OFFBOARD without setpoints but then refuses to arm (§15).
        assert client.command_acks(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0, count=2) == [0, 0]
        assert client.mode() == (1, OFFBOARD, mavlink.MAV_STATE_UNINIT)
        assert client.command_acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == [1]
        # Back to Hold, armed on the ground; OFFBOARD without a stream: ACCEPTED then REJECTED.
        assert client.command_acks(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3, count=2) == [0, 0]
        assert client.command_acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == [0]
        assert client.command_acks(mavlink.MAV_CMD_DO_SET_MODE, 129, 6, 0, count=2) == [0, 1]
        text = client.wait("STATUSTEXT")
        assert "Offboard" in text.text
        assert client.mode()[1] == HOLD
        client.set_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000)
        fly_for(client, 0.3, lambda: client.send_attitude(thrust=0.3))
        assert client.command_acks(mavlink.MAV_CMD_DO_SET_MODE, 129, 6, 0, count=2) == [0, 0]
        fly_for(client, 0.1, lambda: client.send_attitude(thrust=0.3))
        assert client.mode() == (145, OFFBOARD, mavlink.MAV_STATE_ACTIVE)
        client.close()


def test_climb_then_nose_down_pitch_moves_north() -> None:
    with running_swarm(lockstep=True) as (thread, port):
        client = Client(port)
        client.heartbeat()
        start_offboard(client, thrust=0.5)
        climbed = fly_for(client, 2.0, lambda: client.send_attitude(thrust=0.6))
        assert climbed.z < -2.0 and climbed.vz < -1.0
        pitch = math.radians(-10.0)
        moved = fly_for(client, 3.0, lambda: client.send_attitude(pitch=pitch, thrust=0.5))
        truth = thread.call(thread.swarm.true_positions_enu)[0]
        assert truth[1] == pytest.approx(moved.x, abs=0.05) and truth[2] == pytest.approx(-moved.z, abs=0.05)
        true_pitch_enu = thread.call(thread.swarm.true_euler_enu)[0][1]
        assert true_pitch_enu == pytest.approx(-pitch, abs=0.03), "FRD nose-down is FLU pitch > 0"
        assert moved.vx > 0.3, "nose down (negative FRD pitch) must accelerate north"
        assert abs(moved.vy) < 0.5 * moved.vx
        attitude = client.wait("ATTITUDE")
        assert attitude.pitch == pytest.approx(pitch, abs=0.03)
        assert abs(attitude.roll) < 0.03
        target = client.wait("ATTITUDE_TARGET")
        assert target.thrust == pytest.approx(0.5)
        assert target.q[2] == pytest.approx(math.sin(pitch / 2), abs=1e-4)
        client.close()


def test_offboard_loss_failsafe_then_descends_lands_and_disarms() -> None:
    timeout_s = 0.5
    params = {"COM_OF_LOSS_T": timeout_s, "MPC_LAND_SPEED": 1.5, "COM_DISARM_LAND": 0.5}
    with running_swarm(lockstep=True, speed=3.0, params=params) as (_, port):
        client = Client(port)
        client.heartbeat()
        start_offboard(client)
        last = fly_for(client, 1.5, lambda: client.send_attitude(thrust=0.58))
        assert last.z < -0.5
        last_setpoint_ms = last.time_boot_ms
        text = client.wait("STATUSTEXT", 10.0, lambda m: "Failsafe" in m.text)
        assert text.severity == mavlink.MAV_SEVERITY_CRITICAL
        after = client.wait("LOCAL_POSITION_NED")
        fired_after_s = (after.time_boot_ms - last_setpoint_ms) / 1000.0
        assert timeout_s <= fired_after_s <= timeout_s + 0.02 + 0.05
        assert client.mode() == (209, Px4Mode.POSCTL.custom_mode, mavlink.MAV_STATE_CRITICAL)
        client.wait("STATUSTEXT", 20.0, lambda m: m.text == "Landing detected")
        client.wait("STATUSTEXT", 10.0, lambda m: m.text == "Disarmed by landing")
        heartbeat = client.heartbeat()
        assert not heartbeat.base_mode & 128 and heartbeat.custom_mode == OFFBOARD
        client.close()


def test_land_command_then_auto_disarm() -> None:
    params = {"COM_DISARM_LAND": 1.0}
    with running_swarm(lockstep=True, speed=3.0, params=params) as (_, port):
        client = Client(port)
        client.heartbeat()
        start_offboard(client)
        fly_for(client, 1.2, lambda: client.send_attitude(thrust=0.6))
        assert client.command_acks(mavlink.MAV_CMD_NAV_LAND) == [0]
        assert client.mode()[1] == Px4Mode.AUTO_LAND.custom_mode
        client.wait("EXTENDED_SYS_STATE", 5.0, lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_LANDING)
        client.wait("EXTENDED_SYS_STATE", 30.0, lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND)
        client.wait("STATUSTEXT", 10.0, lambda m: m.text == "Disarmed by landing")
        assert not client.heartbeat().base_mode & 128
        client.close()


def test_takeoff_command_climbs_to_takeoff_altitude_and_holds() -> None:
    with running_swarm(lockstep=True, speed=3.0, params={"MIS_TAKEOFF_ALT": 1.5}) as (_, port):
        client = Client(port)
        client.heartbeat()
        assert client.command_acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == [0]
        assert client.command_acks(mavlink.MAV_CMD_NAV_TAKEOFF) == [0]
        client.wait("HEARTBEAT", 20.0, lambda m: m.custom_mode == HOLD and m.base_mode & 128)
        hold = client.wait("LOCAL_POSITION_NED", 10.0, lambda m: abs(m.vz) < 0.05)
        assert hold.z == pytest.approx(-1.5, abs=0.1)
        client.close()


@pytest.mark.parametrize(
    ("inner_loop", "name", "heavy", "normal"),
    [("paper", "MPC_THR_HOVER", 0.6, 0.5), ("px4", "SIH_T_MAX", 4.0, 5.0)],
    ids=["paper-MPC_THR_HOVER", "px4-SIH_T_MAX"],
)
def test_parameters_listed_read_set_and_they_change_the_flight(
    inner_loop: str, name: str, heavy: float, normal: float
) -> None:
    with running_swarm(lockstep=True, inner_loop=inner_loop) as (_, port):
        client = Client(port)
        client.heartbeat()
        client.mav.param_request_list_send(1, 1)
        values = {}
        while True:
            value = client.wait("PARAM_VALUE", 3.0)
            values[value.param_index] = value
            if len(values) == value.param_count:
                break
        by_name = {v.param_id: v for v in values.values()}
        assert by_name["MPC_THR_HOVER"].param_value == pytest.approx(0.5)
        assert by_name["SIH_T_MAX"].param_value == pytest.approx(5.0)
        sys_id = by_name["MAV_SYS_ID"]
        assert sys_id.param_type == mavlink.MAV_PARAM_TYPE_INT32
        assert sys_id.param_value == pytest.approx(1.401298464324817e-45)
        client.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
        assert client.wait("PARAM_VALUE", 3.0).param_value == pytest.approx(1.0)
        client.mav.param_set_send(1, 1, name.encode(), heavy, mavlink.MAV_PARAM_TYPE_REAL32)
        echo = client.wait("PARAM_VALUE", 3.0, lambda m: m.param_id == name)
        assert echo.param_value == pytest.approx(heavy)
        start_offboard(client, thrust=0.55)
        grounded = fly_for(client, 1.0, lambda: client.send_attitude(thrust=0.55))
        assert grounded.z == pytest.approx(0.0, abs=1e-6), f"0.55 is below the hover thrust {name}={heavy} gives"
        client.mav.param_set_send(1, 1, name.encode(), normal, mavlink.MAV_PARAM_TYPE_REAL32)
        climbing = fly_for(client, 1.0, lambda: client.send_attitude(thrust=0.55))
        assert climbing.z < -0.2
        client.close()


def test_message_interval_timesync_ping_and_mission_list() -> None:
    with running_swarm(lockstep=True) as (_, port):
        client = Client(port)
        client.heartbeat()
        client.set_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000)
        client.set_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000)
        assert client.command_acks(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 32) == [0]
        assert client.wait("MESSAGE_INTERVAL").interval_us == 20_000
        stamps: list[int] = []
        while len(stamps) < 20:
            message = client.wait("ATTITUDE", 3.0)
            stamps.append(message.time_boot_ms)
        gaps = {b - a for a, b in zip(stamps, stamps[1:])}
        assert gaps == {20}
        client.mav.timesync_send(0, 123456789)
        reply = client.wait("TIMESYNC", 3.0, lambda m: m.ts1 == 123456789)
        assert reply.tc1 > 0
        client.mav.ping_send(42_000, 17, 0, 0)
        pong = client.wait("PING", 3.0, lambda m: m.seq == 17)
        assert (pong.time_usec, pong.target_system, pong.target_component) == (42_000, 245, 190)
        client.mav.mission_request_list_send(1, 1, 0)
        assert client.wait("MISSION_COUNT", 3.0).count == 0
        client.close()


def _lockstep_climb() -> list[tuple[int, float, float, float]]:
    # Without disturbances the flight depends only on the setpoints, not on when (in simulated
    # time) the stream happened to start after boot.
    with running_swarm(lockstep=True, disturbances=False) as (_, port):
        client = Client(port)
        client.heartbeat()
        start_offboard(client)
        track = []
        for period in range(60):
            thrust = 0.62 if period < 40 else 0.5
            message = fly_for(client, 0.02, lambda: client.send_attitude(roll=0.05, thrust=thrust))
            track.append((message.time_boot_ms, message.x, message.y, message.z))
        client.close()
        start_ms = track[0][0]
        return [(t - start_ms, x, y, z) for t, x, y, z in track]


def test_lockstep_runs_are_identical_whatever_the_timing() -> None:
    first = _lockstep_climb()
    second = _lockstep_climb()
    assert [t for t, *_ in first] == [t for t, *_ in second]
    assert [t2 - t1 for (t1, *_), (t2, *_) in zip(first, first[1:])] == [20] * (len(first) - 1)
    assert first == second
    assert first[-1][3] < -0.5


def test_lockstep_holds_time_while_a_streaming_client_is_briefly_silent() -> None:
    import time

    with running_swarm(lockstep=True) as (_, port):
        client = Client(port)
        client.heartbeat()
        start_offboard(client)
        before = fly_for(client, 0.1, lambda: client.send_attitude(thrust=0.5))
        time.sleep(0.15)
        after = fly_for(client, 0.02, lambda: client.send_attitude(thrust=0.5))
        assert after.time_boot_ms - before.time_boot_ms == 20
        assert client.heartbeat().custom_mode == OFFBOARD
        client.close()


def test_position_setpoints_take_off_hold_and_move_north() -> None:
    with running_swarm(lockstep=True, initial_positions_enu=[[3.0, 4.0, 0.0]]) as (thread, port):
        client = Client(port)
        client.heartbeat()
        client.set_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000)
        fly_for(client, 0.2, lambda: client.send_position(0.0, 0.0, -2.0))
        assert client.command_acks(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0, count=2) == [0, 0]
        assert client.command_acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == [0]
        hover = fly_for(client, 4.0, lambda: client.send_position(0.0, 0.0, -2.0))
        assert hover.z == pytest.approx(-2.0, abs=0.1) and abs(hover.vz) < 0.1
        moved = fly_for(client, 5.0, lambda: client.send_position(1.0, 0.0, -2.0, yaw=0.0))
        assert moved.x == pytest.approx(1.0, abs=0.15) and moved.y == pytest.approx(0.0, abs=0.15)
        assert moved.z == pytest.approx(-2.0, abs=0.15)
        truth = thread.call(thread.swarm.true_positions_enu)[0]
        assert truth == pytest.approx([3.0 + moved.y, 4.0 + moved.x, -moved.z], abs=0.05)
        target = client.wait("POSITION_TARGET_LOCAL_NED")
        assert (target.x, target.y, target.z) == pytest.approx((1.0, 0.0, -2.0), abs=1e-4)
        client.close()


def test_set_mode_message_switches_modes_like_qgroundcontrol() -> None:
    with running_swarm() as (_, port):
        client = Client(port)
        client.heartbeat()
        client.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Px4Mode.AUTO_LAND.custom_mode)
        client.wait("HEARTBEAT", 3.0, lambda m: m.custom_mode == Px4Mode.AUTO_LAND.custom_mode)
        client.mav.set_mode_send(2, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD)
        client.mav.set_mode_send(1, 0, OFFBOARD)
        for _ in range(2):
            assert client.heartbeat().custom_mode == Px4Mode.AUTO_LAND.custom_mode, "other system / no custom bit"
        client.close()


def test_a_long_statustext_is_chunked_and_a_multiple_of_50_ends_with_an_empty_chunk() -> None:
    with running_swarm() as (thread, port):
        client = Client(port)
        client.heartbeat()

        def say(text: str) -> None:
            vehicle = thread.swarm.vehicles[0]
            vehicle.commander.messages.append((mavlink.MAV_SEVERITY_INFO, text))
            vehicle.send_due(thread.swarm.clock.now_us)

        for text, expected in (("y" * 100, ["y" * 50, "y" * 50, ""]), ("z" * 70, ["z" * 50, "z" * 20])):
            thread.call(lambda text=text: say(text))
            chunks = [client.wait("STATUSTEXT") for _ in expected]
            assert [c.text for c in chunks] == expected
            assert len({c.id for c in chunks}) == 1 and chunks[0].id != 0
            assert [c.chunk_seq for c in chunks] == list(range(len(expected)))
        client.close()
