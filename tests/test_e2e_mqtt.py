"""End to end over MQTT: a real mosquitto broker, the built-in simulator and ``ftf-offboard fly``
as child processes. An operator client watches the fleet's states and status on the bus,
takes one vehicle out of the formation with a ``leave`` command, then lands the rest."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import aiomqtt
import numpy as np
import pytest

from ftf_offboard.ports import free_udp_port_block
from tests.conftest import start_mosquitto
from e2e_flights import (
    INITIAL_POSITIONS,
    csv_rows,
    finish,
    in_formation,
    run_summary,
    start_flight,
    start_simulator,
    wait_for_rows,
    write_config,
)
from ftf_offboard.bus import Topics, decode_state

pytestmark = pytest.mark.timeout(300)
HOSTILE_COMMANDS = (
    b"[" * 60000,                        # once a RecursionError that killed the command reader
    b'{"command": ' + b"9" * 5000 + b"}",  # once a ValueError past the int-digit limit
    b'{"command": "land", "vehicle": "' + b"x" * 200_000 + b'"}',
    b'{"command": ["land"]}',
    b'{"command": "land", "vehicle": 7}',
    b"\xff\xfe",
)
WAIT_S = 150.0


def test_operator_watches_the_fleet_and_commands_it_over_mqtt(children: Any, mosquitto_broker: tuple[str, int], tmp_path: Path) -> None:
    host, port = mosquitto_broker
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3)
    config = write_config(tmp_path, base, duration_s=120.0, leader_altitude_m=2.0, mqtt=(host, port, "e2e"))
    run_dir = tmp_path / "run"
    flight = start_flight(children, config, run_dir)
    topics = Topics("e2e")
    seen_states: dict[str, Any] = {}
    statuses: list[dict[str, Any]] = []

    async def operator() -> None:
        async with aiomqtt.Client(host, port) as client:
            await client.subscribe(topics.all_states)
            await client.subscribe(topics.status)
            left = landing = False
            async with asyncio.timeout(WAIT_S):
                async for message in client.messages:
                    topic = message.topic.value
                    if topic == topics.status:
                        status = json.loads(message.payload)  # type: ignore[arg-type]
                        statuses.append(status)
                        error = status["formation_error_m"]
                        if not left and status["phase"] == "formation" and error is not None and error < 0.05:
                            await client.publish(topics.commands, b'{"command": "flip"}', qos=1)
                            await client.publish(topics.commands, b'{"command": "leave", "vehicle": "uav3"}', qos=1)
                            left = True
                        elif left and not landing and "uav3" not in status["in_formation"] and status["phase"] == "formation":
                            for garbage in HOSTILE_COMMANDS:  # none of them may stop the land after them
                                await client.publish(topics.commands, garbage, qos=1)
                            await client.publish(topics.commands, b'{"command": "land"}', qos=1)
                            landing = True
                        elif status["phase"] == "done":
                            return
                    else:
                        name = topics.vehicle_of_state_topic(topic)
                        assert name is not None
                        seen_states[name] = decode_state(topic, message.payload)  # type: ignore[arg-type]

    asyncio.run(operator())
    code, stderr = finish(flight)
    summary = run_summary(run_dir)

    assert set(seen_states) == {"uav1", "uav2", "uav3"}
    assert all(s.mode for s in seen_states.values())
    phases = [s["phase"] for s in statuses]
    assert "formation" in phases and phases[-1] == "done"
    assert any(set(s["in_formation"]) == {"uav1", "uav2"} for s in statuses)
    # Link quality rides on the status: every vehicle named, measured clean once a window filled.
    assert all(set(s["link_loss"]) == {"uav1", "uav2", "uav3"} for s in statuses)
    assert any(s["phase"] == "formation" and s["link_loss"]["uav1"] == 0.0 for s in statuses)
    assert summary["vehicles"]["uav3"]["role"] == "landed", summary["vehicles"]["uav3"]
    assert any("mqtt" in event and "uav3" in event for event in summary["events"])
    assert "mqtt" in summary["outcome"]
    for name in ("uav1", "uav2", "uav3"):
        assert summary["vehicles"][name]["reason"] == "disarmed", (name, summary["vehicles"][name])
    assert summary["mqtt"]["rejected_commands"] == 1 + len(HOSTILE_COMMANDS)
    assert summary["mqtt"]["reader_errors"] == 0
    assert code == 0, stderr[-2000:]


def test_a_broker_that_dies_mid_flight_costs_telemetry_never_the_flight(children: Any, tmp_path: Path) -> None:
    host, port, broker = start_mosquitto(children, str(tmp_path))
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3)
    config = write_config(tmp_path, base, duration_s=10.0, leader_altitude_m=2.0, mqtt=(host, port, "dies"))
    run_dir = tmp_path / "run"
    flight = start_flight(children, config, run_dir)
    wait_for_rows(run_dir, in_formation, flight)
    broker.kill()
    broker.wait()
    code, stderr = finish(flight)

    assert code == 0, stderr[-2000:]
    summary = run_summary(run_dir)
    assert summary["outcome"] == "end of the trajectory"
    for name in ("uav1", "uav2", "uav3"):
        assert summary["vehicles"][name]["reason"] == "disarmed", (name, summary["vehicles"][name])
    assert summary["mqtt"]["published_snapshots"] > 0
    assert summary["mqtt"]["publish_errors"] > 0
    assert "Traceback" not in stderr


@pytest.mark.parametrize("command, duration_s", [
    (b'{"command": "leave", "vehicle": "uav3"}', 8.0),  # the others fly on to the end of the mission
    (b'{"command": "land"}', 120.0),                    # lands everyone long before that
])
def test_an_operator_command_is_not_a_failure_and_exits_0(children: Any, mosquitto_broker: tuple[str, int],
                                                          tmp_path: Path, command: bytes, duration_s: float) -> None:
    """docs/mqtt.md and docs/supervisor.md: ``leave`` and ``land`` over MQTT end in exit code 0
    once every vehicle has landed; 1 is kept for failures, 130 for a signal (Ctrl-C, SIGTERM)."""
    host, port = mosquitto_broker
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3)
    config = write_config(tmp_path, base, duration_s=duration_s, leader_altitude_m=2.0, mqtt=(host, port, "codes"))
    run_dir = tmp_path / "run"
    flight = start_flight(children, config, run_dir)
    topics = Topics("codes")

    async def operator() -> None:
        async with aiomqtt.Client(host, port) as client:
            await client.subscribe(topics.status)
            async with asyncio.timeout(WAIT_S):
                async for message in client.messages:
                    if json.loads(message.payload)["phase"] == "formation":  # type: ignore[arg-type]
                        await client.publish(topics.commands, command, qos=1)
                        return

    asyncio.run(operator())
    code, stderr = finish(flight)
    summary = run_summary(run_dir)
    assert any("mqtt" in event for event in summary["events"]), summary["events"]
    for name, vehicle in summary["vehicles"].items():
        assert vehicle["reason"] == "disarmed", (name, vehicle)
    assert code == 0, stderr[-2000:]


def test_hold_resume_and_return_to_launch_over_mqtt(children: Any, mosquitto_broker: tuple[str, int],
                                                    tmp_path: Path) -> None:
    """``hold`` brings the leader to rest on its path and the formation hovers there; ``resume``
    moves it on; ``rtl`` sends each vehicle to its own home, where it lands (exit 0). The states
    carry the geodetic position and the compass heading; ``in_formation`` is empty until the
    formation phase."""
    host, port = mosquitto_broker
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3, params=("RTL_RETURN_ALT=2.5",))
    config = write_config(tmp_path, base, duration_s=120.0, leader_altitude_m=2.0, mqtt=(host, port, "ops"))
    run_dir = tmp_path / "run"
    flight = start_flight(children, config, run_dir)
    topics = Topics("ops")
    statuses: list[dict[str, Any]] = []
    states: list[dict[str, Any]] = []

    async def operator() -> None:
        async with aiomqtt.Client(host, port) as client:
            await client.subscribe(topics.all_states)
            await client.subscribe(topics.status)
            sent: list[str] = []
            async with asyncio.timeout(WAIT_S):
                async for message in client.messages:
                    data = json.loads(message.payload)  # type: ignore[arg-type]
                    if message.topic.value != topics.status:
                        states.append(data)
                        continue
                    statuses.append(data)
                    formation_s = [s["t"] for s in statuses if s["phase"] == "formation"]
                    if not formation_s:
                        continue
                    flown = data["t"] - formation_s[0]
                    for command, at_s in (("hold", 6.0), ("resume", 14.0), ("rtl", 20.0)):
                        if command not in sent and flown >= at_s:
                            await client.publish(topics.commands, json.dumps({"command": command}).encode(), qos=1)
                            sent.append(command)
                    if data["phase"] == "done":
                        return

    asyncio.run(operator())
    code, stderr = finish(flight)
    summary = run_summary(run_dir)
    assert code == 0, stderr[-2000:]
    events = summary["events"]
    assert any("holding" in e for e in events) and any("resuming" in e for e in events), events
    rows = [r for r in csv_rows(run_dir) if r["vehicle"] == "uav1" and r["phase"] == "formation"]
    times = np.array([float(r["time_s"]) for r in rows])
    leader = np.array([[float(r[f"leader_{k}_m"]) for k in "xy"] for r in rows])
    hold_s = float(next(e.split(" s:")[0] for e in events if "holding" in e))
    resume_s = float(next(e.split(" s:")[0] for e in events if "resuming" in e))
    held = (times > hold_s + 2.1) & (times < resume_s)
    assert held.sum() > 50
    assert np.ptp(leader[held], axis=0).max() < 1e-6  # at rest on its path while holding
    steps = np.linalg.norm(np.diff(leader, axis=0), axis=1) / np.diff(times)
    assert steps.max() < 1.05  # no jump in the leader, however the hold ramps (1 m/s leader)
    assert steps[times[1:] > resume_s + 2.5].min() > 0.9  # moving again after the resume
    starts = np.array([[float(v) for v in p.split(",")] for p in INITIAL_POSITIONS.split(";")])
    for name, home in zip(("uav1", "uav2", "uav3"), starts):
        vehicle = summary["vehicles"][name]
        assert vehicle["reason"] == "disarmed", (name, vehicle)
        last = [r for r in csv_rows(run_dir) if r["vehicle"] == name][-1]
        assert np.hypot(float(last["x_m"]) - home[0], float(last["y_m"]) - home[1]) < 0.5, (name, last)
    assert all(s["in_formation"] == [] for s in statuses if s["phase"] in ("takeoff", "land", "done"))
    assert any(s["phase"] == "formation" and len(s["in_formation"]) == 3 for s in statuses)
    flying = [s for s in states if s["armed"]]
    assert flying and all({"lat_deg", "lon_deg", "alt_m", "heading_deg"} <= set(s) for s in flying)
    assert all(abs(s["heading_deg"] - (90.0 - np.degrees(s["yaw"])) % 360.0) < 1e-2 for s in flying)
    assert all(abs(s["lat_deg"] - 47.397742) < 1e-3 for s in flying)
    assert all(s["battery_pct"] == 100.0 for s in flying)  # the built-in vehicle's SYS_STATUS
    assert any(s.get("link_loss") == 0.0 for s in flying)
