"""End to end, distributed: a real mosquitto broker, the built-in simulator with 3 vehicles in
lockstep, and three ``ftf-offboard agent`` processes, one per vehicle, each connected to its own
vehicle only and knowing the others only from what the broker delivers."""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
from pathlib import Path
from typing import Any

import pytest

import aiomqtt
import numpy as np

from e2e_flights import INITIAL_POSITIONS, csv_rows, finish, run_summary, start_simulator, wait_for_rows, write_config
from ftf_offboard.bus import Topics
from ftf_offboard.ports import free_udp_port_block

pytestmark = pytest.mark.timeout(150)
NAMES = ("uav1", "uav2", "uav3")
NEIGHBOURS = {"uav1": {"uav2"}, "uav2": {"uav1", "uav3"}, "uav3": {"uav2"}}
"""The Section 4 config's path graph uav1–uav2–uav3."""


def final_formation_error(rows: list[dict[str, str]]) -> float:
    """‖e_i‖ of the agent's last formation tick."""
    errors = [math.dist((0.0, 0.0, 0.0), (float(r["ex_m"]), float(r["ey_m"]), float(r["ez_m"])))
              for r in rows if r["phase"] == "formation" and r["role"] == "commanded"]
    assert errors, "the agent never flew the formation"
    return errors[-1]


def start_agents(children: Any, broker: tuple[str, int], tmp_path: Path, duration_s: float,
                 sim_params: tuple[str, ...] = (), fleet: str = "e2e-agents",
                 mission_lines: dict[str, str] | None = None, on_disconnect: str = "repin") -> dict[str, Any]:
    """The simulator and one ``ftf-offboard agent`` per vehicle on the broker; logs in
    tmp_path/NAME; ``mission_lines`` adds lines to one agent's ``[mission]`` table."""
    host, port = broker
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3, params=sim_params)
    config = write_config(tmp_path, base, duration_s=duration_s, leader_altitude_m=2.0, mqtt=(host, port, fleet))
    config.write_text(config.read_text().replace('on_disconnect = "repin"', f'on_disconnect = "{on_disconnect}"'))
    configs = {name: config for name in NAMES}
    for name, lines in (mission_lines or {}).items():
        configs[name] = tmp_path / f"{name}.toml"
        configs[name].write_text(config.read_text().replace("[mission]\n", f"[mission]\n{lines}\n", 1))
    return {name: children.ftf_offboard("agent", str(configs[name]), "--vehicle", name, "--clock", "vehicle",
                                        "--out", str(tmp_path / name), "--quiet")
            for name in NAMES}


def held_before_landing_s(summary: dict[str, Any]) -> float:
    """How long the agent held at the trajectory's end before landing, s (its own clock; the
    hold starts at the same τ for every agent)."""
    settle = summary["settle"]
    assert settle is not None, "the agent never landed at the end of the trajectory"
    return settle["land_s"] - settle["start_s"]


def test_three_agents_fly_the_formation_over_mqtt(children: Any, mosquitto_broker: tuple[str, int], tmp_path: Path) -> None:
    agents = start_agents(children, mosquitto_broker, tmp_path, duration_s=20.0)
    results = {name: finish(agent) for name, agent in agents.items()}

    starts = set()
    for name, (code, stderr) in results.items():
        assert code == 0, (name, stderr[-2000:])
        run_dir = tmp_path / name
        summary = run_summary(run_dir)
        assert list(summary["vehicles"]) == [name]
        vehicle = summary["vehicles"][name]
        assert (vehicle["role"], vehicle["reason"], vehicle["armed"]) == ("landed", "disarmed", False), (name, vehicle)
        agent = summary["agent"]
        assert set(agent["received_states"]) == NEIGHBOURS[name], (name, agent)
        assert all(count > 100 for count in agent["received_states"].values()), (name, agent)
        assert set(agent["ready_times_s"]) == set(NAMES), (name, agent)
        starts.add(agent["formation_start_shared_s"])
        rows = csv_rows(run_dir)
        assert {row["vehicle"] for row in rows} == {name}
        assert final_formation_error(rows) < 5e-2, (name, final_formation_error(rows))
        assert (run_dir / f"{name}.tlog").stat().st_size > 0
    assert len(starts) == 1, f"the agents disagree on the formation start: {starts}"
    reasons = {name: run_summary(tmp_path / name)["agent"]["end_reason"] for name in NAMES}
    assert "at rest" in reasons.values() and all(
        reason == "at rest" or reason.endswith("began its landing at the end of the mission")
        for reason in reasons.values()), reasons
    held = [held_before_landing_s(run_summary(tmp_path / name)) for name in NAMES]
    assert max(held) - min(held) < 0.1, f"the agents landed at different times: {held}"


def test_the_agents_land_together_when_one_takes_longer_to_come_to_rest(
        children: Any, mosquitto_broker: tuple[str, int], tmp_path: Path) -> None:
    """uav2, the path's middle, holds 6 s at the end instead of 2 s (its agent's own config):
    the others, at rest after 2 s, keep flying the formation with it until it is at rest too,
    then all land together. (Each agent once landed on its own rest: uav1 and uav3 landed at
    2 s and uav2 flew on for 4 s with no neighbour left.)"""
    agents = start_agents(children, mosquitto_broker, tmp_path, duration_s=10.0, fleet="e2e-agents-end",
                          mission_lines={"uav2": "settle_s = 6.0"})
    results = {name: finish(agent) for name, agent in agents.items()}

    held = {}
    for name, (code, stderr) in results.items():
        assert code == 0, (name, stderr[-2000:])
        summary = run_summary(tmp_path / name)
        assert summary["vehicles"][name]["reason"] == "disarmed", (name, summary["vehicles"][name])
        held[name] = held_before_landing_s(summary)
        rows = [r for r in csv_rows(tmp_path / name) if r["phase"] == "formation" and r["role"] == "commanded"]
        assert final_formation_error(rows) < 5e-2, (name, final_formation_error(rows))
    assert all(6.0 <= seconds < 6.2 for seconds in held.values()), held
    for name in NAMES:
        agent = run_summary(tmp_path / name)["agent"]
        assert agent["end_votes"] == dict.fromkeys(NAMES, "landing"), (name, agent)


@pytest.mark.parametrize(("mqtt", "vehicle", "message"), [
    (False, "uav1", "the agent needs an [mqtt] table"),
    (True, "uav9", "no vehicle 'uav9'; vehicles: uav1, uav2, uav3"),
])
def test_agent_refuses_bad_input_on_one_line(children: Any, tmp_path: Path, mqtt: bool, vehicle: str, message: str) -> None:
    config = write_config(tmp_path, free_udp_port_block(3), duration_s=5.0)
    if mqtt:
        config.write_text(config.read_text() + '\n[mqtt]\nbroker = "mqtt://127.0.0.1:1"\n')
    code, stderr = finish(children.ftf_offboard("agent", str(config), "--vehicle", vehicle, "--out", str(tmp_path / "run")))
    assert code == 2
    assert stderr.count("\n") == 1 and message in stderr, stderr


def test_sigterm_lands_one_agent_and_its_neighbour_flies_on(children: Any, mosquitto_broker: tuple[str, int],
                                                            tmp_path: Path) -> None:
    agents = start_agents(children, mosquitto_broker, tmp_path, duration_s=20.0)
    wait_for_rows(tmp_path / "uav3", lambda rows: any(r["phase"] == "formation" for r in rows)
                  and final_formation_error(rows) < 5e-2, agents["uav3"])
    os.killpg(agents["uav3"].pid, signal.SIGTERM)
    results = {name: finish(agent) for name, agent in agents.items()}

    code, stderr = results["uav3"]
    assert code == 130, stderr[-2000:]
    stopped = run_summary(tmp_path / "uav3")
    assert stopped["vehicles"]["uav3"]["reason"] == "disarmed" and "SIGTERM" in stopped["outcome"], stopped
    assert "formation" in [phase for phase, _ in stopped["phases"]]
    for name in ("uav1", "uav2"):
        code, stderr = results[name]
        assert code == 0, (name, stderr[-2000:])
        assert run_summary(tmp_path / name)["outcome"] == "end of the trajectory"
        assert final_formation_error(csv_rows(tmp_path / name)) < 5e-2, name


@pytest.mark.parametrize("policy", ["repin", "land"])
def test_vehicles_cut_off_from_the_leader_are_repinned_or_landed(
        children: Any, mosquitto_broker: tuple[str, int], tmp_path: Path, policy: str) -> None:
    """uav1, the only pinned vehicle, lands (SIGTERM) as the formation starts: uav2 and uav3 then
    reach the leader through nobody (their hop counts rise to the fleet's size). With
    ``on_disconnect = "repin"`` each agent pins its vehicle to the leader and both still converge
    on their slots (before, each took the other for its way to the leader: they flew p̈_d alone
    with no position feedback, and uav2 left the geofence); uav1 voted ``out`` as it left, so
    the others land at rest at the end without waiting for it. With ``"land"`` both land, and
    each agent, left with no vehicle in the formation, exits 1 as the supervisor would."""
    agents = start_agents(children, mosquitto_broker, tmp_path, duration_s=20.0, fleet=f"e2e-agents-cut-off-{policy}",
                          on_disconnect=policy)
    wait_for_rows(tmp_path / "uav1", lambda rows: any(r["phase"] == "formation" for r in rows), agents["uav1"])
    os.killpg(agents["uav1"].pid, signal.SIGTERM)
    results = {name: finish(agent) for name, agent in agents.items()}

    assert results["uav1"][0] == 130, results["uav1"][1][-2000:]
    for name in ("uav2", "uav3"):
        code, stderr = results[name]
        assert code == (1 if policy == "land" else 0), (name, stderr[-2000:])
        summary = run_summary(tmp_path / name)
        assert summary["vehicles"][name]["reason"] == "disarmed", summary["vehicles"][name]
        events = [event.split(": ", 1)[1] for event in summary["events"] if "cut off" in event]
        if policy == "land":
            assert events == [f"{name} landing: cut off from the leader (no pinned vehicle within reach)"], events
            assert summary["failure"] == "no vehicle left in the formation", summary["failure"]
            continue
        assert events == [f"{name} cut off from the leader (no pinned vehicle within reach): pinned to the leader"], events
        assert summary["agent"]["end_reason"] == "at rest" or summary["agent"]["end_reason"].endswith(
            "began its landing at the end of the mission"), summary["agent"]
        assert summary["agent"]["end_votes"]["uav1"] == "out"
        assert final_formation_error(csv_rows(tmp_path / name)) < 5e-2, name


def _operator(broker: tuple[str, int], topics: Topics, schedule: tuple[tuple[str, float], ...]) -> None:
    """An operator who watches uav1's state and publishes each command of ``schedule`` once
    uav1 has flown that many seconds of formation (its state's ``t``), until every vehicle of
    the formation is disarmed after flying."""
    host, port = broker

    async def watch() -> None:
        async with aiomqtt.Client(host, port) as client:
            await client.subscribe(topics.all_states)
            sent: list[str] = []
            started: float | None = None
            flew: set[str] = set()
            async with asyncio.timeout(240.0):
                async for message in client.messages:
                    state = json.loads(message.payload)  # type: ignore[arg-type]
                    if state["armed"]:
                        flew.add(state["name"])
                    elif state["name"] in flew and len(sent) == len(schedule):
                        flew.discard(state["name"])
                        if not flew:
                            return
                    if state["name"] != "uav1" or not state["in_formation"]:
                        continue
                    started = state["t"] if started is None else started
                    for command, at_s in schedule:
                        if command not in sent and state["t"] - started >= at_s:
                            await client.publish(topics.commands, json.dumps({"command": command}).encode(), qos=1)
                            sent.append(command)

    asyncio.run(watch())


def test_agents_hold_resume_and_return_to_launch_on_operator_commands(
        children: Any, mosquitto_broker: tuple[str, int], tmp_path: Path) -> None:
    """The operator's ``hold`` stops every agent's leader on the same τ (the formation hovers
    together), ``resume`` moves them on together, ``rtl`` sends each vehicle to its own home,
    where it lands; every agent exits 0 as after the end of the mission."""
    agents = start_agents(children, mosquitto_broker, tmp_path, duration_s=120.0, sim_params=("RTL_RETURN_ALT=2.5",),
                          fleet="e2e-agents-ops")
    _operator(mosquitto_broker, Topics("e2e-agents-ops"), (("hold", 6.0), ("resume", 14.0), ("rtl", 20.0)))
    results = {name: finish(agent) for name, agent in agents.items()}

    homes = np.array([[float(v) for v in p.split(",")] for p in INITIAL_POSITIONS.split(";")])
    changes: dict[str, list[str]] = {}
    leaders: dict[str, dict[float, tuple[float, ...]]] = {}
    for name, home in zip(NAMES, homes):
        code, stderr = results[name]
        assert code == 0, (name, stderr[-2000:])
        summary = run_summary(tmp_path / name)
        assert summary["vehicles"][name]["reason"] == "disarmed", (name, summary["vehicles"][name])
        assert summary["agent"]["operator_commands"][-1] == "rtl", (name, summary["agent"])
        shared_offset_s = summary["agent"]["formation_start_shared_s"] - summary["formation_start_s"]
        hold_s, resume_s = (float(e.split(" s:")[0]) for e in summary["events"] if "holding" in e or "resuming" in e)
        changes[name] = [round(hold_s + shared_offset_s, 3), round(resume_s + shared_offset_s, 3)]
        rows = csv_rows(tmp_path / name)
        flown = [r for r in rows if r["phase"] == "formation" and r["role"] == "commanded"]
        leaders[name] = {round(float(r["time_s"]) + shared_offset_s, 3): tuple(float(r[f"leader_{k}_m"]) for k in "xyz")
                         for r in flown}
        times = np.array([float(r["time_s"]) for r in flown])
        leader = np.array([[float(r[f"leader_{k}_m"]) for k in "xy"] for r in flown])
        held = (times > hold_s + 2.1) & (times < resume_s)
        assert held.sum() > 50, name
        assert np.ptp(leader[held], axis=0).max() < 1e-6, name  # every agent's leader at rest while holding
        last_before_rtl = flown[-1]
        error = math.dist((0.0, 0.0, 0.0), [float(last_before_rtl[f"e{k}_m"]) for k in "xyz"])
        assert error < 5e-2, (name, error)  # resumed together: the formation still holds
        last = rows[-1]
        assert np.hypot(float(last["x_m"]) - home[0], float(last["y_m"]) - home[1]) < 0.5, (name, last)
    assert len({tuple(c) for c in changes.values()}) == 1, f"the agents held and resumed at different shared times: {changes}"
    common = set.intersection(*(set(times) for times in leaders.values()))
    assert len(common) > 500
    for t in common:  # one leader for all: every agent's p_d the same at every tick they share
        assert max(math.dist(leaders["uav1"][t], leaders[name][t]) for name in NAMES) < 1e-6, t


PX4_NAMES = ("px4_0", "px4_1", "px4_2")
PX4_SLOTS_ENU = {"px4_0": (0.0, 2.0, 0.0), "px4_1": (-math.sqrt(3.0), -1.0, 0.0), "px4_2": (math.sqrt(3.0), -1.0, 0.0)}
"""sitl/px4_sitl_3.toml's triangle (radius 2 m, first vertex North) about the leader, m."""


def _px4_agents_config(tmp_path: Path, broker: tuple[str, int], vehicle_ports: int) -> Path:
    """sitl/px4_sitl_3.toml (PX4's inner-loop preset: prediction, observer) on free ports, 30 s,
    with an [mqtt] table for ``broker``."""
    text = (Path(__file__).resolve().parent.parent / "sitl" / "px4_sitl_3.toml").read_text()
    for i in range(3):
        text = text.replace(f"udpin://0.0.0.0:{14540 + i}", f"udpin://127.0.0.1:{vehicle_ports + i}")
    text = text.replace("duration_s = 60.0", "duration_s = 30.0")
    host, port = broker
    path = tmp_path / "px4_agents.toml"
    path.write_text(text + f'\n[mqtt]\nbroker = "mqtt://{host}:{port}"\nfleet = "e2e-px4-agents"\n')
    return path


def test_agents_with_px4_compensation_log_the_formation_they_fly(children: Any, mosquitto_broker: tuple[str, int],
                                                                 tmp_path: Path) -> None:
    """PX4's preset predicts each vehicle ahead: every agent's logged e_i is its own slot's
    error (computed here from the three agents' positions and the leader), the formation
    converges, and nobody is landed by the convergence monitor on a misjudged error."""
    vehicle_ports = free_udp_port_block(3)
    bind_ports = free_udp_port_block(3, avoid=range(vehicle_ports, vehicle_ports + 3))
    sim = children.ftf_offboard("sim", "--count", "3", "--target-base-port", str(vehicle_ports), "--bind-base-port",
                                str(bind_ports), "--initial-positions", "0,0,0;3,0,0;6,0,0", "--lockstep", "--speed", "4",
                                "--inner-loop", "px4")
    assert sim.stdout.readline().startswith("ready:")
    config = _px4_agents_config(tmp_path, mosquitto_broker, vehicle_ports)
    agents = {name: children.ftf_offboard("agent", str(config), "--vehicle", name, "--clock", "vehicle",
                                          "--out", str(tmp_path / name), "--quiet") for name in PX4_NAMES}
    for name, agent in agents.items():
        code, stderr = finish(agent)
        assert code == 0, (name, stderr[-2000:])
        assert run_summary(tmp_path / name)["convergence_monitor"]["findings"] == [], name
    for name in PX4_NAMES:
        rows = [r for r in csv_rows(tmp_path / name) if r["phase"] == "formation" and r["role"] == "commanded"]
        last_second = rows[-50:]
        for row in last_second:
            position = [float(row[f"{axis}_m"]) for axis in "xyz"]
            logged = [float(row[f"e{axis}_m"]) for axis in "xyz"]
            leader = [float(row[f"leader_{axis}_m"]) for axis in "xyz"]
            assert math.dist(logged, [p - lead - slot for p, lead, slot in zip(position, leader, PX4_SLOTS_ENU[name])]) < 1e-4
        worst = max(math.dist((0.0, 0.0, 0.0), [float(r[k]) for k in ("ex_m", "ey_m", "ez_m")]) for r in last_second)
        assert worst < 0.2, (name, worst)
