"""End to end, distributed: a real mosquitto broker, the built-in simulator with 3 vehicles in
lockstep, and three ``ftf-offboard agent`` processes, one per vehicle, each connected to its own
vehicle only and knowing the others only from what the broker delivers."""

from __future__ import annotations

import math
import os
import signal
from pathlib import Path
from typing import Any

import pytest

from e2e_flights import csv_rows, finish, run_summary, start_simulator, wait_for_rows, write_config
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


def start_agents(children: Any, broker: tuple[str, int], tmp_path: Path, duration_s: float) -> dict[str, Any]:
    """The simulator and one ``ftf-offboard agent`` per vehicle on the broker; logs in tmp_path/NAME."""
    host, port = broker
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3)
    config = write_config(tmp_path, base, duration_s=duration_s, leader_altitude_m=2.0, mqtt=(host, port, "e2e-agents"))
    return {name: children.ftf_offboard("agent", str(config), "--vehicle", name, "--clock", "vehicle",
                                        "--out", str(tmp_path / name), "--quiet")
            for name in NAMES}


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
