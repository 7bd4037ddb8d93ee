"""End to end, sharded: a real mosquitto broker, the built-in simulator with 4 vehicles in
lockstep, and two ``ftf-offboard agent`` processes flying two vehicles each. Inside a shard the
vehicles see each other in the process's own telemetry; across shards only through the broker."""

from __future__ import annotations

import math
import signal
from pathlib import Path
from typing import Any

import pytest

from e2e_flights import SECTION4, SPEED_OUTSIDE_LOCKSTEP, csv_rows, finish, run_summary
from ftf_offboard.ports import free_udp_port_block

pytestmark = pytest.mark.timeout(150)
NAMES = ("uav1", "uav2", "uav3", "uav4")
SHARDS = {"uav1+uav2": ("uav1", "uav2"), "uav3+uav4": ("uav3", "uav4")}
REMOTE_NEIGHBOURS = {"uav1+uav2": {"uav3"}, "uav3+uav4": {"uav2"}}
"""On the path graph uav1–uav2–uav3–uav4 the shards meet on one edge, uav2–uav3."""
INITIAL_POSITIONS = "0,3,0;-3,0,0;0,-3,0;3,0,0"
"""Each vehicle on the side of its slot (N, W, S, E), so that no two cross paths closer than
``safety.min_separation_m``."""


def write_four_vehicle_config(directory: Path, target_base_port: int, broker: tuple[str, int] | None, fleet: str,
                              duration_s: float) -> Path:
    """The Section 4 config with a fourth vehicle: a square of radius 2 m on the path graph
    uav1–uav2–uav3–uav4 (b1 = 1), vehicle i on udpin 127.0.0.1:base+i, and an ``[mqtt]`` table
    for ``broker`` unless it is None."""
    text = SECTION4.read_text()
    for i in range(3):
        text = text.replace(f"udpin://127.0.0.1:{14540 + i}", f"udpin://127.0.0.1:{target_base_port + i}")
    fourth = f'[[vehicles]]\nname = "uav4"\nurl = "udpin://127.0.0.1:{target_base_port + 3}"\nsystem_id = 4\n\n[formation]'
    text = text.replace("[formation]", fourth, 1)
    edges = 'edges = [["uav1", "uav2"], ["uav2", "uav3"]]'
    assert edges in text
    text = text.replace(edges, 'edges = [["uav1", "uav2"], ["uav2", "uav3"], ["uav3", "uav4"]]')
    text = text.replace("radius_m = 1.0", "radius_m = 2.0", 1)
    text = text.replace("duration_s = 40.0", f"duration_s = {duration_s}")
    text = text.replace("center = [0.0, 0.0, 5.0]", "center = [0.0, 0.0, 2.0]")
    if broker is not None:
        host, port = broker
        text += f'\n[mqtt]\nbroker = "mqtt://{host}:{port}"\nfleet = "{fleet}"\n'
    path = directory / f"four-{fleet}.toml"
    path.write_text(text)
    return path


def start_four_vehicle_simulator(children: Any, target_base_port: int, bind_base_port: int) -> Any:
    """The built-in simulator, 4 vehicles, lockstep at 50 Hz, the paper's inner loop (as
    :func:`e2e_flights.start_simulator` for 3); returns once it is bound."""
    child = children.ftf_offboard(
        "sim", "--count", "4", "--target-base-port", str(target_base_port), "--bind-base-port", str(bind_base_port),
        "--gcs-port", "0", f"--initial-positions={INITIAL_POSITIONS}", "--lockstep", "--lockstep-period", "0.02",
        "--speed", str(SPEED_OUTSIDE_LOCKSTEP), "--inner-loop", "paper")
    line = child.stdout.readline()
    assert line.startswith("ready:"), (line, child.stderr.read() if child.poll() is not None else "")
    return child


def final_formation_errors(rows: list[dict[str, str]]) -> dict[str, float]:
    """‖e_i‖ of each vehicle's last commanded formation tick."""
    last: dict[str, float] = {}
    for row in rows:
        if row["phase"] == "formation" and row["role"] == "commanded":
            last[row["vehicle"]] = math.dist((0.0, 0.0, 0.0), [float(row[k]) for k in ("ex_m", "ey_m", "ez_m")])
    return last


def test_two_shards_of_two_fly_the_formation_over_mqtt(children: Any, mosquitto_broker: tuple[str, int],
                                                       tmp_path: Path) -> None:
    vehicle_ports = free_udp_port_block(4)
    bind_ports = free_udp_port_block(4, avoid=range(vehicle_ports, vehicle_ports + 4))
    start_four_vehicle_simulator(children, vehicle_ports, bind_ports)
    config = write_four_vehicle_config(tmp_path, vehicle_ports, mosquitto_broker, "e2e-shards", duration_s=20.0)
    agents = {shard: children.ftf_offboard("agent", str(config), *(a for v in vehicles for a in ("--vehicle", v)),
                                           "--clock", "vehicle", "--out", str(tmp_path / shard), "--quiet")
              for shard, vehicles in SHARDS.items()}
    results = {shard: finish(agent) for shard, agent in agents.items()}

    starts = set()
    for shard, vehicles in SHARDS.items():
        code, stderr = results[shard]
        assert code == 0, (shard, stderr[-2000:])
        run_dir = tmp_path / shard
        summary = run_summary(run_dir)
        assert list(summary["vehicles"]) == list(vehicles)
        for name in vehicles:
            vehicle = summary["vehicles"][name]
            assert (vehicle["role"], vehicle["reason"], vehicle["armed"]) == ("landed", "disarmed", False), (name, vehicle)
            assert (run_dir / f"{name}.tlog").stat().st_size > 0
        agent = summary["agent"]
        assert agent["vehicles"] == list(vehicles) and agent["name"] == vehicles[0]
        assert set(agent["received_states"]) == REMOTE_NEIGHBOURS[shard], (shard, agent)
        assert all(count > 100 for count in agent["received_states"].values()), (shard, agent)
        assert set(agent["ready_times_s"]) == set(NAMES), (shard, agent)
        starts.add(agent["formation_start_shared_s"])
        steady = summary["results"]["overall"]["steady_state_error_m"]
        assert steady < 5e-2, (shard, steady)
        errors = final_formation_errors(csv_rows(run_dir))
        assert set(errors) == set(vehicles), (shard, errors)
        assert max(errors.values()) < 5e-2, (shard, errors)
    assert len(starts) == 1, f"the shards disagree on the formation start: {starts}"


def _formation_positions(run_dir: Path) -> dict[tuple[str, float], tuple[float, ...]]:
    """Each vehicle's position at each commanded formation tick, by (vehicle, τ rounded to ms)."""
    start_s = run_summary(run_dir)["formation_start_s"]
    return {(row["vehicle"], round(float(row["time_s"]) - start_s, 3)): tuple(float(row[f"{k}_m"]) for k in "xyz")
            for row in csv_rows(run_dir) if row["phase"] == "formation" and row["role"] == "commanded"}


def test_a_shard_of_every_vehicle_flies_the_supervisors_flight(children: Any, mosquitto_broker: tuple[str, int],
                                                               tmp_path: Path) -> None:
    """``agent --vehicle`` × 4 and ``fly`` on the same lockstep simulator flight: the same law,
    so the same formation. Not to the last bit: the lockstep flight is not bit-reproducible (two
    ``fly`` runs differ by up to 5.3 mm late in the formation, from millimetre differences in the
    takeoff that the discrete-time law's residual keeps), and the shard starts one tick later (its own ready
    announcements come back from the broker first). A shard that flew another law (an edge
    missing, a neighbour's state stale) would be centimetres to metres off."""
    for run in ("fly", "shard"):
        vehicle_ports = free_udp_port_block(4)
        bind_ports = free_udp_port_block(4, avoid=range(vehicle_ports, vehicle_ports + 4))
        simulator = start_four_vehicle_simulator(children, vehicle_ports, bind_ports)
        broker = mosquitto_broker if run == "shard" else None
        config = write_four_vehicle_config(tmp_path, vehicle_ports, broker, f"e2e-{run}", duration_s=16.0)
        command = ("fly",) if run == "fly" else ("agent", *(a for v in NAMES for a in ("--vehicle", v)))
        code, stderr = finish(children.ftf_offboard(*command, str(config), "--clock", "vehicle",
                                                    "--out", str(tmp_path / run), "--quiet"))
        assert code == 0, (run, stderr[-2000:])
        simulator.send_signal(signal.SIGTERM)
        simulator.wait(10)

    flown, sharded = _formation_positions(tmp_path / "fly"), _formation_positions(tmp_path / "shard")
    last_tau = max(tau for _, tau in flown)
    late = [key for key in flown if key in sharded and key[1] >= last_tau - 5.0]
    assert len(late) > 4 * 200
    assert max(math.dist(flown[key], sharded[key]) for key in late) < 1e-2
    steady = [run_summary(tmp_path / run)["results"]["overall"]["steady_state_error_m"] for run in ("fly", "shard")]
    assert steady[1] == pytest.approx(steady[0], abs=1e-3), steady


@pytest.mark.parametrize(("vehicles", "message"), [
    (("uav1", "uav9"), "no vehicle 'uav9'; vehicles: uav1, uav2, uav3, uav4"),
    (("uav2", "uav1", "uav2"), "vehicle 'uav2' given twice (--vehicle)"),
])
def test_a_shard_refuses_a_bad_vehicle_on_one_line(children: Any, tmp_path: Path, vehicles: tuple[str, ...],
                                                   message: str) -> None:
    config = write_four_vehicle_config(tmp_path, free_udp_port_block(4), ("127.0.0.1", 1), "e2e-shards-bad",
                                       duration_s=5.0)
    code, stderr = finish(children.ftf_offboard("agent", str(config), *(a for v in vehicles for a in ("--vehicle", v)),
                                                "--out", str(tmp_path / "run")))
    assert code == 2
    assert stderr.count("\n") == 1 and message in stderr and "Traceback" not in stderr, stderr
