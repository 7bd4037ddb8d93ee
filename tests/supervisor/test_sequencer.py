"""The sequencer's safety rules, each against a Sequencer fed with a FleetState: the geofence
and the other safety limits, the staleness watchdog, pilot-takeover detection, and that forged
frames from another address reach none of them. Synthetic telemetry goes through
``FleetState.handle`` as the links deliver it; the links are real endpoints on free ports, so
the sequencer's commands are real (unaddressed) sends; the spoofing test is over real UDP."""

from __future__ import annotations

import asyncio
import math
import socket
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from e2e_flights import write_config
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.config import FlightConfig, load_config
from ftf_offboard.mavlink.px4 import Px4Mode, px4_base_mode
from ftf_offboard.ports import LOOPBACK, free_udp_port_block
from ftf_offboard.supervisor.autopilot import Px4Autopilot
from ftf_offboard.supervisor.clock import VehicleClock
from ftf_offboard.supervisor.link_quality import LinkQualityMonitor, policy_of
from ftf_offboard.supervisor.links import SUPERVISOR_SYSTEM_ID, Links
from ftf_offboard.supervisor.sequencer import (
    EndGate,
    Phase,
    Role,
    Sequencer,
    land_when_at_rest,
)
from ftf_offboard.supervisor.state import FleetState

T0_MS = 10_000
"""Vehicle time of the first sample; the vehicle clock reads 0 there."""
SLOTS_ENU = np.array([[0.0, 6.0, 5.0], [-0.87, 4.5, 5.0], [0.87, 4.5, 5.0]])
"""Where the vehicles hover in the formation frame (inside the Section 4 geofence)."""


def _config(tmp_path: Path, base_port: int) -> FlightConfig:
    return load_config(write_config(tmp_path, base_port, duration_s=30.0))


class Fleet:
    """Three synthetic PX4 vehicles talking to a FleetState, the way the links deliver frames."""

    def __init__(self, config: FlightConfig, links: Links | None = None) -> None:
        self.config = config
        self.state = FleetState([Px4Autopilot() for _ in range(3)], VehicleClock(3), config.origin,
                                [(0.0, 0.0, 0.0)] * 3)
        self.links = links
        self.time_ms = [T0_MS] * 3
        self.positions = SLOTS_ENU.copy()
        self.velocities = np.zeros((3, 3))
        self.euler_ned = np.tile([0.0, 0.0, math.pi / 2], (3, 1))  # level, facing East (ψ_d = 0 ENU)

    def heartbeat(self, vehicle: int, mode: Px4Mode = Px4Mode.OFFBOARD, armed: bool = True) -> None:
        message = mavlink.MAVLink_heartbeat_message(2, 12, px4_base_mode(mode, armed), mode.custom_mode, 4, 3)
        self.state.handle(vehicle, message, 1)

    def sample(self, vehicle: int, at_s: float | None = None) -> None:
        """LOCAL_POSITION_NED and ATTITUDE of ``vehicle`` at clock time ``at_s`` (vehicle time
        T0 + at_s), from the fleet's arrays."""
        if at_s is not None:
            self.time_ms[vehicle] = T0_MS + round(at_s * 1000)
        x, y, z = self.positions[vehicle]
        vx, vy, vz = self.velocities[vehicle]
        t = self.time_ms[vehicle]
        self.state.handle(vehicle, mavlink.MAVLink_local_position_ned_message(t, y, x, -z, vy, vx, -vz), 1)
        roll, pitch, yaw = self.euler_ned[vehicle]
        self.state.handle(vehicle, mavlink.MAVLink_attitude_message(t, roll, pitch, yaw, 0.0, 0.0, 0.0), 1)

    def hover_thrust(self, vehicle: int, value: float = 0.5) -> None:
        """PARAM_VALUE MPC_THR_HOVER, which the connect phase reads from every PX4."""
        message = mavlink.MAVLink_param_value_message(b"MPC_THR_HOVER", value, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0)
        self.state.handle(vehicle, message, 1)

    def all(self, at_s: float, mode: Px4Mode = Px4Mode.OFFBOARD) -> None:
        for i in range(3):
            self.heartbeat(i, mode)
            self.hover_thrust(i)
            self.sample(i, at_s)


def _flying(fleet: Fleet, links: Links, phase: Phase = Phase.FORMATION,
            end_gate: EndGate = land_when_at_rest, velocities: Callable[[], np.ndarray] | None = None,
            stream_while_landing: bool = False) -> Sequencer:
    """A sequencer past connect/OFFBOARD/arm, every vehicle commanded and seen in OFFBOARD."""
    fleet.all(0.0)
    sequencer = Sequencer(fleet.config, fleet.state, links, end_gate=end_gate, velocities=velocities,
                          stream_while_landing=stream_while_landing)
    sequencer.step(0.0)  # connect: every vehicle is ready
    assert sequencer.phase is Phase.STREAM
    for track in sequencer.tracks:
        track.seen_external = True
    if phase is Phase.TAKEOFF:
        sequencer._start_takeoff(0.0)
    else:
        sequencer._start_formation(0.0, 0.0)
    assert sequencer.phase is phase
    return sequencer


def _with_links(config: FlightConfig, body: Callable[[Links], Awaitable[Any]]) -> Any:
    async def scenario() -> Any:
        fleet_state = FleetState([Px4Autopilot() for _ in range(3)], VehicleClock(3), None, [None] * 3)
        links = await Links.open(config.vehicles, fleet_state)
        try:
            return await body(links)
        finally:
            links.close()

    return asyncio.run(scenario())


def _run(tmp_path: Path, check: Callable[[Fleet, Links], None]) -> None:
    config = _config(tmp_path, free_udp_port_block(3))

    async def body(links: Links) -> None:
        check(Fleet(config, links), links)

    _with_links(config, body)


def _roles(sequencer: Sequencer) -> list[str]:
    return [t.role.value for t in sequencer.tracks]


# -- geofence and the other safety limits ------------------------------------------------------


def test_inside_every_limit_the_formation_flies_on(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        fleet.all(0.1)
        plan = sequencer.step(0.1)
        assert sequencer.phase is Phase.FORMATION and not sequencer.record.failure
        assert plan.vehicles.tolist() == [0, 1, 2]

    _run(tmp_path, check)


def test_leaving_the_geofence_lands_the_whole_formation(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        fleet.positions[1, 0] = 31.0  # the fence is x in [-30, 30]; 31 m in 0.3 s is plausible
        fleet.all(0.3)
        plan = sequencer.step(0.3)
        assert sequencer.record.failure == "safety: uav2 left the geofence"
        assert sequencer.phase is Phase.LAND and plan.vehicles.size == 0
        assert _roles(sequencer) == ["landing"] * 3

    _run(tmp_path, check)


def test_the_geofence_holds_during_the_takeoff_too(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links, Phase.TAKEOFF)
        fleet.positions[2, 2] = 20.5  # the ceiling is 20 m
        fleet.all(0.1)
        sequencer.step(0.1)
        assert sequencer.record.failure == "safety: uav3 left the geofence"

    _run(tmp_path, check)


def test_too_fast_or_too_tilted_lands_the_formation(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        fleet.velocities[0] = (12.5, 0.0, 0.0)
        fleet.all(0.1)
        sequencer.step(0.1)
        assert sequencer.record.failure == "safety: uav1 faster than 12 m/s"

    _run(tmp_path, check)

    def tilted(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        fleet.euler_ned[2, 0] = math.radians(61.0)
        fleet.all(0.1)
        sequencer.step(0.1)
        assert sequencer.record.failure == "safety: uav3 tilted beyond 60°"

    _run(tmp_path, tilted)


def test_the_minimum_altitude_applies_in_the_formation_not_on_the_way_up(tmp_path: Path) -> None:
    def in_formation(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        fleet.positions[1, 2] = 0.2  # min_altitude_m = 0.3
        fleet.all(0.1)
        sequencer.step(0.1)
        assert sequencer.record.failure == "safety: uav2 below 0.3 m"

    _run(tmp_path, in_formation)

    def taking_off(fleet: Fleet, links: Links) -> None:
        fleet.positions[:, 2] = 0.0
        sequencer = _flying(fleet, links, Phase.TAKEOFF)
        fleet.all(0.1)
        sequencer.step(0.1)
        assert not sequencer.record.failure and sequencer.phase is Phase.TAKEOFF

    _run(tmp_path, taking_off)


# -- staleness -----------------------------------------------------------------------------------


def test_a_vehicle_whose_telemetry_goes_stale_leaves_the_formation_as_lost(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        for i in (0, 2):
            fleet.sample(i, 0.45)
        sequencer.step(0.45)
        assert _roles(sequencer) == ["commanded"] * 3  # 0.45 s old: within the 0.5 s timeout
        for i in (0, 2):
            fleet.sample(i, 0.55)
        plan = sequencer.step(0.55)
        assert _roles(sequencer) == ["commanded", "lost", "commanded"]
        assert sequencer.tracks[1].reason.startswith("telemetry 0.55 s old")
        assert 1 not in plan.vehicles.tolist() and sequencer.phase is Phase.FORMATION

    _run(tmp_path, check)


def test_a_first_sample_that_waited_in_a_queue_is_lined_up_not_landed_as_old_telemetry(tmp_path: Path) -> None:
    # The vehicles share one time. uav1's first sample is mapped to clock 0 when it arrives,
    # while the others' first samples, read at clock 0 too, had waited 0.28 s in their sockets'
    # queues: each later sample of uav1 reads 0.28 s older than the others' until the
    # pre-stream lines the clock up (seen on a loaded machine, where the link-age rule left
    # uav1 on the ground). Once lined up, telemetry that really is old is still landed.
    late_s = 0.28

    def check(fleet: Fleet, links: Links) -> None:
        config = fleet.config
        monitor = LinkQualityMonitor(links.sequences(), [v.name for v in config.vehicles], policy_of(config.failsafe))
        for i in range(3):
            fleet.heartbeat(i, Px4Mode.AUTO_LOITER, armed=False)
            fleet.hover_thrust(i)
        fleet.sample(1, 0.0)
        fleet.sample(2, 0.0)
        fleet.sample(0, late_s)
        sequencer = Sequencer(config, fleet.state, links)

        def tick(t: float, uav1_delay_s: float) -> None:
            fleet.sample(1, t)
            fleet.sample(2, t)
            fleet.sample(0, t - uav1_delay_s)
            monitor.apply(t, fleet.state.link_age_s(t), sequencer)
            sequencer.step(t)

        for k in range(15, 140):  # from 0.3 s: uav1's samples are newer than its first
            tick(0.02 * k, 0.0)
        assert sequencer.phase not in (Phase.CONNECT, Phase.STREAM), sequencer.record.events
        assert _roles(sequencer) == ["commanded"] * 3, sequencer.record.events
        assert any(e.endswith("vehicle clock: lined up the vehicles late by every pre-stream tick (uav1 0.28 s)")
                   for e in sequencer.record.events), sequencer.record.events
        assert not any("link quality" in e for e in sequencer.record.events), sequencer.record.events
        assert monitor.summary()["vehicles"]["uav1"]["worst_window_mean_age_s"] < 0.03
        for k in range(140, 200):
            tick(0.02 * k, 0.3)
        assert sequencer.tracks[0].role.value == "idle"
        assert sequencer.tracks[0].reason.startswith("link quality: link telemetry 0.25 s old on average"), sequencer.tracks[0].reason

    _run(tmp_path, check)


def test_a_vehicle_sending_only_nan_telemetry_goes_stale_and_is_lost(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        for k in range(1, 8):
            t = 0.1 * k
            fleet.positions[1] = np.nan
            fleet.all(t)
            sequencer.step(t)
        assert _roles(sequencer) == ["commanded", "lost", "commanded"]
        assert fleet.state.rejected_counts()[1] == {"non_finite": 7}
        # lost at 0.6 s, after 6 rejected samples: the reason says why it went stale
        assert sequencer.tracks[1].reason == "telemetry 0.60 s old (> 0.5 s); 6 implausible samples rejected (non finite 6)"
        assert np.all(np.isfinite(fleet.state.positions_enu()))
        assert any("uav2: LOCAL_POSITION_NED rejected (non finite)" in e for e in sequencer.record.events)

    _run(tmp_path, check)


def test_a_landing_vehicle_that_goes_silent_is_lost(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        sequencer.request_stop("test")
        fleet.all(0.1)
        sequencer.step(0.1)  # NAV_LAND sent
        fleet.all(0.2, Px4Mode.AUTO_LAND)
        sequencer.step(0.2)
        assert _roles(sequencer) == ["landing"] * 3
        fleet.sample(0, 0.8)
        fleet.sample(1, 0.8)
        sequencer.step(0.8)
        assert _roles(sequencer) == ["landing", "landing", "lost"]

    _run(tmp_path, check)


# -- pilot takeover ------------------------------------------------------------------------------


def test_a_mode_change_not_by_us_makes_the_vehicle_a_pilot_never_commanded_again(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        fleet.all(0.1)
        fleet.heartbeat(1, Px4Mode.POSCTL)
        plan = sequencer.step(0.1)
        assert _roles(sequencer) == ["commanded", "pilot", "commanded"]
        assert "mode changed to POSCTL" in sequencer.tracks[1].reason
        assert 1 not in plan.vehicles.tolist()
        sequencer.request_stop("end")
        fleet.all(0.2)
        sequencer.step(0.2)
        assert _roles(sequencer) == ["landing", "pilot", "landing"]  # not even landed by us

    _run(tmp_path, check)


def test_before_offboard_was_ever_seen_another_mode_is_not_a_takeover(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        fleet.all(0.0, Px4Mode.POSCTL)
        sequencer = Sequencer(fleet.config, fleet.state, links)
        sequencer.step(0.0)
        fleet.all(0.3, Px4Mode.POSCTL)
        sequencer.step(0.3)
        assert _roles(sequencer) == ["commanded"] * 3

    _run(tmp_path, check)


def test_while_landing_a_mode_other_than_land_is_a_pilot(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        sequencer.request_stop("test")
        fleet.all(0.1)
        sequencer.step(0.1)  # NAV_LAND sent
        fleet.all(0.2, Px4Mode.AUTO_LAND)
        fleet.heartbeat(0, Px4Mode.POSCTL)
        fleet.heartbeat(2, Px4Mode.AUTO_LAND, armed=False)
        sequencer.step(0.2)
        assert _roles(sequencer) == ["pilot", "landing", "landed"]

    _run(tmp_path, check)


@pytest.mark.parametrize("stream_while_landing", [False, True])
def test_on_the_vehicle_clock_the_landing_streams_idle_setpoints_to_the_landing_and_landed_only(
        tmp_path: Path, stream_while_landing: bool) -> None:
    """A lockstep simulator advances on setpoints: on the vehicles' clock the landing keeps
    streaming (the idle level setpoint, which PX4 ignores outside OFFBOARD) to every vehicle
    landing or landed, never to a pilot's; on the wall clock it streams nothing."""
    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links, stream_while_landing=stream_while_landing)
        sequencer.request_stop("test")
        fleet.all(0.1)
        plan = sequencer.step(0.1)  # NAV_LAND sent
        assert sequencer.phase is Phase.LAND
        assert plan.vehicles.tolist() == ([0, 1, 2] if stream_while_landing else [])
        assert plan.formation is None and plan.leader is None
        fleet.all(0.2, Px4Mode.AUTO_LAND)
        fleet.heartbeat(0, Px4Mode.POSCTL)
        fleet.heartbeat(2, Px4Mode.AUTO_LAND, armed=False)
        plan = sequencer.step(0.2)
        assert _roles(sequencer) == ["pilot", "landing", "landed"]
        assert plan.vehicles.tolist() == ([1, 2] if stream_while_landing else [])

    _run(tmp_path, check)


# -- forged frames over real UDP -----------------------------------------------------------------


def test_forged_frames_from_another_address_change_nothing(tmp_path: Path) -> None:
    """A spoofed HEARTBEAT with a foreign mode does not make uav2 a pilot, and a spoofed
    LOCAL_POSITION_NED 1 km away does not trip the geofence: both come from an address that
    is not uav2's and are dropped and counted."""
    base = free_udp_port_block(3)
    config = _config(tmp_path, base)

    async def body(links: Links) -> None:
        fleet = Fleet(config, links)
        links._state = fleet.state  # the links deliver into this fleet's cache
        loop = asyncio.get_running_loop()
        vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        vehicle.bind((LOOPBACK, 0))
        spoofer.bind((LOOPBACK, 0))
        codec = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
        codec.robust_parsing = True
        target = (LOOPBACK, base + 1)

        def frame(message: Any) -> bytes:
            return message.pack(codec)

        async def settle() -> None:
            for _ in range(50):
                await asyncio.sleep(0.01)

        try:
            offboard = px4_base_mode(Px4Mode.OFFBOARD, True)
            vehicle.sendto(frame(mavlink.MAVLink_heartbeat_message(2, 12, offboard, Px4Mode.OFFBOARD.custom_mode, 4, 3)), target)
            await settle()
            fleet.all(0.0)  # uav1 and uav3 synthetic; uav2 heard over UDP too
            sequencer = _flying(fleet, links)
            posctl = px4_base_mode(Px4Mode.POSCTL, True)
            for k in range(5):
                spoofer.sendto(frame(mavlink.MAVLink_heartbeat_message(2, 12, posctl, Px4Mode.POSCTL.custom_mode, 4, 3)), target)
                spoofer.sendto(frame(mavlink.MAVLink_local_position_ned_message(T0_MS + 100 + k, 1000.0, 1000.0, -5.0, 0, 0, 0)), target)
            await settle()
            fleet.all(0.1)
            sequencer.step(0.1)
            assert _roles(sequencer) == ["commanded"] * 3 and not sequencer.record.failure
            assert fleet.state.modes[1].label == "OFFBOARD"
            counters = links.counters()
            assert counters["spoofed"]["uav2"] == 10
            assert counters["addresses"]["uav2"] == f"{LOOPBACK}:{vehicle.getsockname()[1]}"
            assert any("uav2: frames with its system id 2 from" in e for e in sequencer.record.events)
            # the vehicle's own address still gets through: a real mode change is a takeover
            vehicle.sendto(frame(mavlink.MAVLink_heartbeat_message(2, 12, posctl, Px4Mode.POSCTL.custom_mode, 4, 3)), target)
            await settle()
            fleet.sample(0, 0.2)
            fleet.sample(2, 0.2)
            fleet.sample(1, 0.2)
            sequencer.step(0.2)
            assert _roles(sequencer)[1] == "pilot"
        finally:
            vehicle.close()
            spoofer.close()
        del loop

    _with_links(config, body)


def test_frames_before_the_first_heartbeat_are_not_cached(tmp_path: Path) -> None:
    base = free_udp_port_block(3)
    config = _config(tmp_path, base)

    async def body(links: Links) -> None:
        fleet = Fleet(config, links)
        links._state = fleet.state
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        try:
            sender.sendto(mavlink.MAVLink_local_position_ned_message(T0_MS, 1.0, 2.0, -3.0, 0, 0, 0).pack(codec),
                          (LOOPBACK, base))
            for _ in range(30):
                await asyncio.sleep(0.01)
            assert fleet.state.messages[0] == 0 and not links.is_reachable(0)
            assert links.counters()["before_heartbeat"]["uav1"] == 1
        finally:
            sender.close()

    _with_links(config, body)


def test_nan_and_time_jumps_over_real_udp_are_dropped_and_counted(tmp_path: Path) -> None:
    """From the vehicle's own address: NaN positions and a time_boot_ms of 4e9 (46 days) reach
    neither the cache nor the vehicle clock; genuine samples after them still do."""
    base = free_udp_port_block(3)
    config = _config(tmp_path, base)

    async def body(links: Links) -> None:
        fleet = Fleet(config, links)
        links._state = fleet.state
        vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        target = (LOOPBACK, base)

        def send(*messages: Any) -> None:
            for message in messages:
                vehicle.sendto(message.pack(codec), target)

        async def settle() -> None:
            for _ in range(30):
                await asyncio.sleep(0.01)

        try:
            offboard = px4_base_mode(Px4Mode.OFFBOARD, True)
            send(mavlink.MAVLink_heartbeat_message(2, 12, offboard, Px4Mode.OFFBOARD.custom_mode, 4, 3),
                 mavlink.MAVLink_local_position_ned_message(T0_MS, 1.0, 2.0, -3.0, 0, 0, 0),
                 mavlink.MAVLink_attitude_message(T0_MS, 0.0, 0.0, 1.0, 0, 0, 0))
            await settle()
            clock_before = fleet.state.clock.now()
            nan = float("nan")
            send(mavlink.MAVLink_local_position_ned_message(T0_MS + 20, nan, nan, nan, nan, 0, 0),
                 mavlink.MAVLink_attitude_message(T0_MS + 20, nan, 0.0, 1.0, 0, 0, 0),
                 mavlink.MAVLink_local_position_ned_message(4_000_000_000, 1.0, 2.0, -3.0, 0, 0, 0),
                 mavlink.MAVLink_attitude_message(4_000_000_000, 0.0, 0.0, 1.0, 0, 0, 0),
                 mavlink.MAVLink_local_position_ned_message(T0_MS + 40, 900.0, 2.0, -3.0, 0, 0, 0))
            await settle()
            assert fleet.state.rejected_counts()[0] == {"non_finite": 2, "time_jump": 2, "position_jump": 1}
            assert fleet.state.clock.now() == clock_before
            assert np.all(np.isfinite(fleet.state.positions_enu()))
            send(mavlink.MAVLink_local_position_ned_message(T0_MS + 60, 1.01, 2.0, -3.0, 0, 0, 0),
                 mavlink.MAVLink_attitude_message(T0_MS + 60, 0.0, 0.0, 1.0, 0, 0, 0))
            await settle()
            assert fleet.state.clock.now() == pytest.approx(clock_before + 0.06)
            assert fleet.state.position_ned[0, 0] == pytest.approx(1.01)  # float32 on the wire
        finally:
            vehicle.close()

    _with_links(config, body)


# -- separation, slots and the end of the mission ------------------------------------------------


def _edited_config(tmp_path: Path, base_port: int, old: str, new: str) -> FlightConfig:
    path = write_config(tmp_path, base_port, duration_s=30.0)
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    return load_config(path)


def _run_with(config: FlightConfig, check: Callable[[Fleet, Links], None]) -> None:
    async def body(links: Links) -> None:
        check(Fleet(config, links), links)

    _with_links(config, body)


def test_two_vehicles_closer_than_the_minimum_separation_land_the_formation(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        fleet.positions[2] = fleet.positions[1] + (0.4, 0.0, 0.0)  # 0.4 m apart, the limit is 1 m
        fleet.all(0.3)
        sequencer.step(0.3)
        assert sequencer.record.failure == "safety: uav2 and uav3 0.40 m apart (safety.min_separation_m = 1)"
        assert sequencer.phase is Phase.LAND
        assert sequencer.record.closest_approach is not None
        assert sequencer.record.closest_approach["vehicles"] == ["uav2", "uav3"]
        assert abs(sequencer.record.closest_approach["distance_m"] - 0.4) < 1e-9

    _run(tmp_path, check)


def test_with_the_warn_policy_a_close_pair_is_reported_once_and_the_closest_approach_kept(tmp_path: Path) -> None:
    config = _edited_config(tmp_path, free_udp_port_block(3), "[safety]\n",
                            '[safety]\nmin_separation_m = 1.5\nseparation_action = "warn"\n')

    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        side = float(np.linalg.norm(SLOTS_ENU[1] - SLOTS_ENU[2]))
        fleet.positions[2] = fleet.positions[1] + (1.2, 0.0, 0.0)
        for k in range(1, 4):
            fleet.all(0.1 * k)
            sequencer.step(0.1 * k)
        warnings = [e for e in sequencer.record.events if "apart" in e]
        assert warnings == ["0.10 s: safety: uav2 and uav3 1.20 m apart (safety.min_separation_m = 1.5)"]
        assert not sequencer.record.failure and sequencer.phase is Phase.FORMATION
        for k, gap in enumerate((1.6, 1.2, 2.0, 1.3), start=4):  # 1.6 m is not apart (1.2 x 1.5 m)
            fleet.positions[2] = fleet.positions[1] + (gap, 0.0, 0.0)
            fleet.all(0.1 * k)
            sequencer.step(0.1 * k)
        warnings = [e for e in sequencer.record.events if "apart" in e]
        assert [w.split(":")[0] for w in warnings] == ["0.10 s", "0.70 s"], warnings
        fleet.positions[2] = SLOTS_ENU[2]
        fleet.all(0.8)
        sequencer.step(0.8)
        assert sequencer.record.closest_approach["distance_m"] < side
        assert abs(sequencer.record.closest_approach["distance_m"] - 1.2) < 1e-9

    _run_with(config, check)


def test_mirrored_vehicles_take_the_slots_of_least_travel_and_the_file_order_when_asked(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        leader = fleet.config.leader.sample(0.0)[0]
        slots_enu = leader + fleet.config.offsets - fleet.config.offsets.mean(axis=0)
        fleet.positions = slots_enu[[0, 2, 1]] + (0.0, 0.0, -2.0)  # uav2 hovers below uav3's slot, and back
        sequencer = _flying(fleet, links)
        assert sequencer.record.slot_assignment["slots"] == {"uav1": "uav1", "uav2": "uav3", "uav3": "uav2"}
        np.testing.assert_allclose(sequencer.offsets, fleet.config.offsets[[0, 2, 1]])
        plan = sequencer.step(0.0)
        np.testing.assert_allclose(plan.formation.offsets, fleet.config.offsets[[0, 2, 1]])

    config = _edited_config(tmp_path, free_udp_port_block(3), "assign_slots = false", "assign_slots = true")
    _run_with(config, check)

    def as_listed(fleet: Fleet, links: Links) -> None:
        fleet.positions = SLOTS_ENU[[0, 2, 1]]
        sequencer = _flying(fleet, links)
        assert sequencer.record.slot_assignment["enabled"] is False
        np.testing.assert_allclose(sequencer.offsets, fleet.config.offsets)

    _run(tmp_path, as_listed)


def test_at_the_mission_end_the_formation_holds_at_rest_before_it_lands(tmp_path: Path) -> None:
    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        fleet.velocities[1] = (0.5, 0.0, 0.0)  # still moving when the trajectory ends
        for at_s in (30.0, 32.5, 35.0):  # duration 30 s, settle 2 s
            fleet.all(at_s)
            plan = sequencer.step(at_s)
            assert sequencer.phase is Phase.FORMATION and plan.vehicles.tolist() == [0, 1, 2], at_s
        np.testing.assert_allclose(plan.leader[1], 0.0)
        fleet.velocities[1] = (0.1, 0.0, 0.0)
        fleet.all(35.1)
        sequencer.step(35.1)
        assert sequencer.phase is Phase.LAND and sequencer.stop_reason == "end of the trajectory"
        assert sequencer.record.settle == {"start_s": 30.0, "land_s": 35.1, "max_speed_mps": 0.1, "reason": "at rest"}
        assert sequencer.landing_at_the_end

    _run(tmp_path, check)

    def at_rest_at_once(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links)
        for at_s in (30.0, 31.9):
            fleet.all(at_s)
            sequencer.step(at_s)
            assert sequencer.phase is Phase.FORMATION, at_s
        fleet.all(32.0)
        sequencer.step(32.0)
        assert sequencer.phase is Phase.LAND

    _run(tmp_path, at_rest_at_once)


def _hold_through(fleet: Fleet, sequencer: Sequencer, times_s: tuple[float, ...]) -> None:
    """Tick at each of ``times_s`` with fresh samples; the formation must still be flying."""
    for at_s in times_s:
        fleet.all(at_s)
        sequencer.step(at_s)
        assert sequencer.phase is Phase.FORMATION and not sequencer.landing_at_the_end, at_s


def test_the_rest_checks_judge_the_laws_velocities_not_the_reported_ones(tmp_path: Path) -> None:
    """PX4 SIH reports a hover's velocity with a steady bias against its own positions (measured
    (0.14, 0.10, -0.11) m/s, 0.29 m/s median speed, while the positions moved at 0.11 m/s): judged
    on it, every real-PX4 end held the 10 s timeout. The law's velocities, corrected, are judged."""
    corrected = np.full((3, 3), 0.05)

    def check(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links, velocities=lambda: corrected)
        fleet.velocities[:] = (0.14, 0.10, -0.11)  # reported: 0.21 m/s, above rest_speed_mps
        _hold_through(fleet, sequencer, (30.0, 31.9))
        fleet.all(32.0)
        sequencer.step(32.0)
        assert sequencer.phase is Phase.LAND and sequencer.record.settle["reason"] == "at rest"
        assert sequencer.record.settle["max_speed_mps"] == pytest.approx(0.05 * 3 ** 0.5)

    _run(tmp_path, check)


def test_an_end_gate_holds_the_formation_until_it_agrees_or_the_hold_times_out(tmp_path: Path) -> None:
    """A distributed agent's gate (the others' votes) keeps its vehicles, at rest, flying the
    formation; a reason from it lands them with an event, and without one the hold ends
    10 s after the settle time, reported as a timeout."""
    asked: list[tuple[float, bool]] = []

    def votes_say(answer: Callable[[float], str | None]) -> EndGate:
        def gate(now_s: float, at_rest: bool) -> str | None:
            asked.append((now_s, at_rest))
            return answer(now_s)
        return gate

    def agreed(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links, end_gate=votes_say(lambda now_s: "uav9 began its landing" if now_s > 33 else None))
        _hold_through(fleet, sequencer, (29.9, 30.0, 32.0, 33.0))
        assert asked == [(30.0, False), (32.0, True), (33.0, True)]
        fleet.all(33.5)
        sequencer.step(33.5)
        assert sequencer.phase is Phase.LAND and sequencer.record.settle["reason"] == "uav9 began its landing"
        assert "33.50 s: uav9 began its landing: landing" in sequencer.record.events

    _run(tmp_path, agreed)

    def never(fleet: Fleet, links: Links) -> None:
        sequencer = _flying(fleet, links, end_gate=votes_say(lambda now_s: None))
        _hold_through(fleet, sequencer, (30.0, 41.9))
        fleet.all(42.0)
        sequencer.step(42.0)
        assert sequencer.phase is Phase.LAND and sequencer.record.settle["reason"] == "timeout"
        timeout = "not every vehicle at rest 10 s after the settle time (the fastest here 0.00 m/s"
        assert any(timeout in event for event in sequencer.record.events), sequencer.record.events

    _run(tmp_path, never)


# -- the vehicle clock ----------------------------------------------------------------------------


def test_vehicles_late_on_every_pre_stream_tick_are_lined_up_before_offboard(tmp_path: Path) -> None:
    """uav2's first sample (vehicle time 0.00) is read only after uav1 has reported 0.12, so
    uav2 maps 0.12 s ahead and uav1 and uav3 look 0.12 s late on every tick. Through the
    pre-stream they are lined up by their smallest lag: uav3's lost datagrams (every 5th tick)
    add to its lag on those ticks but not to its shift."""
    def check(fleet: Fleet, links: Links) -> None:
        for i in range(3):
            fleet.heartbeat(i, Px4Mode.AUTO_LOITER, armed=False)
            fleet.hover_thrust(i)
        fleet.sample(0, 0.0)
        fleet.sample(0, 0.12)
        fleet.sample(1, 0.0)  # waited 0.12 s in its socket's queue
        fleet.sample(2, 0.12)
        sequencer = Sequencer(fleet.config, fleet.state, links)
        sequencer.step(fleet.state.clock.now())
        assert sequencer.phase is Phase.STREAM
        t = 0.12
        while sequencer.phase is Phase.STREAM and t < 3.0:
            t += 0.02
            for i in range(3):
                if not (i == 2 and round(t / 0.02) % 5 == 0):
                    fleet.sample(i, t)
            sequencer.step(fleet.state.clock.now())
        assert sequencer.phase is Phase.OFFBOARD
        lined_up = [e for e in sequencer.record.events if "vehicle clock: lined up" in e]
        assert len(lined_up) == 1 and lined_up[0].endswith("(uav1 0.12 s, uav3 0.12 s)"), sequencer.record.events
        t += 0.02
        for i in range(3):
            fleet.sample(i, t)
        assert max(fleet.state.clock.lags()) < 1e-9
        assert np.all(fleet.state.link_age_s(fleet.state.clock.now()) < 1e-9)

    _run(tmp_path, check)


def test_the_supervisor_sends_its_own_heartbeat_once_a_second_to_every_vehicle_it_can_reach(tmp_path: Path) -> None:
    """Over real UDP: the vehicle heard (uav2) gets our HEARTBEAT at 0, 1 and 2 s of the clock and
    not in between, as an onboard controller (type 18, autopilot invalid, active) from the
    supervisor's ids, and still after a pilot took it over; uav1 and uav3, never heard, get nothing."""
    base = free_udp_port_block(3)
    config = _config(tmp_path, base)

    async def body(links: Links) -> None:
        fleet = Fleet(config, links)
        links._state = fleet.state
        vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        vehicle.bind((LOOPBACK, 0))
        vehicle.setblocking(False)
        codec = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
        codec.robust_parsing = True

        async def received() -> list[Any]:
            for _ in range(30):
                await asyncio.sleep(0.01)
            heard = []
            while True:
                try:
                    data = vehicle.recv(65536)
                except BlockingIOError:
                    return heard
                heard.extend(m for m in (codec.parse_buffer(data) or []) if m.get_type() == "HEARTBEAT")

        try:
            offboard = px4_base_mode(Px4Mode.OFFBOARD, True)
            vehicle.sendto(mavlink.MAVLink_heartbeat_message(2, 12, offboard, Px4Mode.OFFBOARD.custom_mode, 4, 3)
                           .pack(codec), (LOOPBACK, base + 1))
            for _ in range(50):
                await asyncio.sleep(0.01)
            sequencer = _flying(fleet, links)             # steps at 0 s
            first = await received()
            for at_s in (0.3, 0.6, 0.99):
                fleet.all(at_s)
                sequencer.step(at_s)
            between = await received()
            fleet.all(1.0)
            sequencer.step(1.0)
            second = await received()
            sequencer.tracks[1].role = Role.PILOT
            fleet.all(2.0)
            sequencer.step(2.0)
            third = await received()
        finally:
            vehicle.close()
        assert (len(first), len(between), len(second), len(third)) == (1, 0, 1, 1)
        for heartbeat in first + second + third:
            assert (heartbeat.type, heartbeat.autopilot, heartbeat.system_status) == (
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, mavlink.MAV_STATE_ACTIVE)
            assert (heartbeat.get_srcSystem(), heartbeat.get_srcComponent()) == (SUPERVISOR_SYSTEM_ID, 191)
        assert links.counters()["addresses"]["uav1"] is None

    _with_links(config, body)
