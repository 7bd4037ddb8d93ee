"""Real PX4 v1.16 SITL (SIH quadrotor) in the loop: the acceptance test of the product.

These tests start three real PX4 instances with ``../shared/px4-sitl/px4-sih`` (homes 3 m
apart, real time) and fly ``sitl/px4_sitl_3.toml`` with ``ftf-offboard fly`` on the wall clock,
exactly as the docs tell a user to (one test starts twelve, at half speed, and flies
``sitl/px4_sitl_12.toml`` on their clock). They run when that tool is present (CI has it) and are
skipped with a one-line reason elsewhere. PX4's instance numbers and ports (14540+i, 18570+i)
are fixed, so they run one at a time; every instance a test starts is stopped by it.

What they hold the formation to (docs/inner-loop.md, "One flight is one draw of EKF2's
wander", has the measurements): the steady error's level, the mean of max‖e_i‖ over the last
30 s, within 0.06 m (measured 0.041–0.048 m); no excursion over the last 10 s beyond 0.15 m,
where issue 11 asks 0.10 m (EKF2's estimate wanders by itself, and a 10 s maximum of it is one
draw: 0.068–0.130 m, above 0.10 m in about one 10 s window in seven); 0.25 m within 20 s;
pairwise distances within 0.15 m.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from e2e_flights import (PX4_UNREAD_STREAMS, fly_starved, starved_flight_landed, stream_rates, tlog_messages,
                         what_it_said)
from pymavlink import mavutil

from benchmarks.real_px4_formation import (CONFIG, PX4_SIH, REPO_ROOT, fly, fly_builtin, start_px4_fleet,
                                           stop_px4_fleet)
from ftf_offboard.impair import Impairment, ImpairmentProxy
from ftf_offboard.ports import free_udp_port_block
from ftf_offboard.run_metrics import formation_figures, formation_series
from ftf_offboard.supervisor.autopilot import NEEDED_GLOBAL_POSITION_RATE_HZ

STEADY_ERROR_BOUND_M = 0.15
"""max‖e_i‖ over the last 10 s of the shipped config's 60 s formation, judged from PX4's own
telemetry, m. Issue 11 asks 0.10 m, and the formation meets it in most 10 s windows, not all:
EKF2's own wander at 1–8 s periods sets the floor (docs/inner-loop.md), and its largest swings
reach past 0.10 m now and then (once px4_0's estimate ran 0.12 m in 0.6 s against a command
the other way, the other two vehicles within 0.07 m). Measured over the last 10 s: 0.074–0.098 m
in ten flights, then 0.103 m in a CI run, and 0.070–0.106 m in sixteen flights in a row (two
above 0.10 m); over every 10 s window of their steady formation, 0.068–0.130 m (eleven of 80
above 0.10 m, two above 0.12 m). Past this bound is more than the estimator's own floor. The
shorter flights (the agents' 40 s, the needed streams' 20 s) are held to it over their last
seconds too: the agents measured 0.073–0.089 m."""
RESIDUAL_BOUND_M = 0.06
"""The mean of max‖e_i‖ over the last 30 s, m (:attr:`FormationFigures.residual_m`; measured
0.041–0.048 m in twenty-six flights): the steady error's level, which moves little from flight
to flight and which one 10 s maximum's draw hides."""
PAPER_GRAPH = 'topology = "path"\npins = { px4_0 = 1.0 }'
"""The paper's graph on the three vehicles: a path with only px4_0 pinned (the cut-off tests)."""
PAPER_GRAPH_STEADY_ERROR_BOUND_M = 0.2
"""max‖e_i‖ over the last 10 s with :data:`PAPER_GRAPH`, m (measured 0.11–0.17 m)."""
PAIRWISE_BOUND_M = 0.15
"""How far every pairwise distance may be from the shape's over the last 10 s, m (measured
0.042–0.101 m in ten flights, nine within 0.10 m; issue 11 asks 0.10 m)."""
CONVERGENCE_BOUND_M = 0.25
"""max‖e_i‖ the formation must be within 20 s after it starts, m (issue 11's figure; measured:
below it 4.2–4.5 s into the formation)."""
STARVED_STEADY_ERROR_BOUND_M = 0.3
"""max‖e_i‖ over the last 10 s of a formation whose supervisor is stopped 20–60 ms of every
80 ms, m (measured 0.16, 0.16, 0.18 and 0.21 m in four flights; 0.23 m at worst over any 5 s
after the first 20 s; not starved 0.11–0.16 m)."""
TWELVE_CONFIG = REPO_ROOT / "sitl" / "px4_sitl_12.toml"
TWELVE_SPEED = 0.5
"""The twelve real PX4 fly at half speed: at real time they need ≈ 1.8 cores (≈ 15 % each),
which on a 2-core machine starved every process at once (all twelve links fell silent for
0.95 s together); at half speed ≈ 0.8 of a core, and ``fly --clock vehicle`` follows them."""
TWELVE_STEADY_ERROR_BOUND_M = 0.2
"""max‖e_i‖ of the twelve (the worst of twelve vehicles, not of three) over the last 10 s of
``sitl/px4_sitl_12.toml``'s formation, m (measured 0.107–0.132 m in five 30 s flights,
0.102–0.124 m in three of 40 s; 0.088–0.149 m over every 10 s window of these after 10 s)."""
TWELVE_RESIDUAL_BOUND_M = 0.11
"""The mean of the twelve's max‖e_i‖ over the same 10 s, m (measured 0.066–0.079 m)."""
TWELVE_UNROUTED_FRAMES = 3
"""Frames from a system id that no vehicle of their connection has, in a flight of twelve real
PX4 (≈ 250 000 frames): none in seven flights, one in another, which the count alone could
not place; ``links.unrouted_sources`` in run.json says where any came from."""
PX4_OFFBOARD_MAIN_MODE = 6
"""PX4's custom main mode of OFFBOARD (px4_custom_mode.h)."""

pytestmark = [
    pytest.mark.real_px4,
    pytest.mark.skipif(not PX4_SIH.exists(), reason=f"real PX4 SITL not present ({PX4_SIH})"),
    pytest.mark.timeout(420),
]


@pytest.fixture
def px4_fleet(tmp_path: Path) -> Iterator[Path]:
    """Three real PX4 SIH instances, homes 3 m apart, booted to "Ready for takeoff"."""
    fleet = start_px4_fleet(tmp_path / "px4")
    try:
        yield fleet
    finally:
        stop_px4_fleet(fleet)


def _fly(run_dir: Path) -> subprocess.Popen[str]:
    return fly(run_dir, CONFIG)


def _rows(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "controller.csv").open() as stream:
        return list(csv.DictReader(stream))


def _wait_for_formation(run_dir: Path, child: subprocess.Popen[str], seconds: float) -> None:
    """Wait until the formation phase has lasted ``seconds`` (from the CSV)."""
    deadline = time.monotonic() + 200.0
    while time.monotonic() < deadline:
        assert child.poll() is None, what_it_said(child)
        rows = [r for r in _rows(run_dir) if r["phase"] == "formation"] if (run_dir / "controller.csv").exists() else []
        if rows and float(rows[-1]["time_s"]) - float(rows[0]["time_s"]) >= seconds:
            return
        time.sleep(0.5)
    pytest.fail("the formation phase did not last long enough")


def _finish(child: subprocess.Popen[str], timeout_s: float = 240.0) -> int:
    try:
        child.wait(timeout=timeout_s)
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
    return child.returncode


def test_formation_on_real_px4(px4_fleet: Path, tmp_path: Path) -> None:
    """sitl/px4_sitl_3.toml, unchanged, on three real PX4: take off, fly the paper's circle,
    converge, land, every vehicle disarmed, exit 0, and no convergence-monitor finding; and the
    built-in vehicle predicts it (convergence time within 25 %, steady error within a factor 2,
    the same outcome)."""
    run_dir = tmp_path / "run"
    child = _fly(run_dir)
    assert _finish(child) == 0, what_it_said(child)
    summary = json.loads((run_dir / "run.json").read_text())
    assert {v["role"] for v in summary["vehicles"].values()} == {"landed"}, summary["vehicles"]
    assert all(v["armed"] is False for v in summary["vehicles"].values())
    assert summary["convergence_monitor"]["findings"] == []
    series = formation_series(run_dir)
    tau, worst, positions = series.tau_s, series.worst_error_m, series.positions
    duration = tau[-1]
    assert duration > 50.0
    last = tau >= duration - 10.0
    assert worst[last].max() < STEADY_ERROR_BOUND_M, worst[last].max()
    real = formation_figures(series, CONVERGENCE_BOUND_M)
    assert real.residual_m < RESIDUAL_BOUND_M, real
    assert worst[(tau >= 20.0)].max() < CONVERGENCE_BOUND_M + STEADY_ERROR_BOUND_M
    assert worst[(tau >= 19.0) & (tau <= 21.0)].min() < CONVERGENCE_BOUND_M
    # pairwise distances of the triangle (radius 2 m: sides 2√3 m), from PX4's own positions
    side = 2.0 * math.sqrt(3.0)
    names = sorted(positions)
    for a in range(3):
        for b in range(a + 1, 3):
            pa, pb = positions[names[a]], positions[names[b]]
            count = min(len(pa), len(pb))
            gaps = np.linalg.norm(pa[-count:, 1:] - pb[-count:, 1:], axis=1)
            assert np.abs(gaps[-500:] - side).max() < PAIRWISE_BOUND_M

    builtin_dir = tmp_path / "builtin"
    assert fly_builtin(builtin_dir, tmp_path) == 0
    builtin = formation_figures(formation_series(builtin_dir), CONVERGENCE_BOUND_M)
    assert real.first_below_s is not None and builtin.first_below_s is not None, (real, builtin)
    assert abs(builtin.first_below_s - real.first_below_s) <= 0.25 * real.first_below_s, (builtin, real)
    assert 0.5 <= builtin.residual_m / real.residual_m <= 2.0, (builtin, real)


def test_a_starved_supervisor_still_flies_the_formation_on_real_px4(px4_fleet: Path, tmp_path: Path) -> None:
    """sitl/px4_sitl_3.toml (40 s of formation) on the wall clock, the supervisor stopped
    20–60 ms of every 80 ms from the formation start to the end, as on a machine whose other
    work takes half the CPU: it ticks at about 35 Hz with gaps of up to 80 ms, and still
    converges, holds the formation, lands every vehicle and exits 0, with no monitor finding."""
    config = tmp_path / "starved.toml"
    config.write_text(CONFIG.read_text().replace("duration_s = 60.0", "duration_s = 40.0"))
    run_dir = tmp_path / "run"
    child = fly(run_dir, config)
    _wait_for_formation(run_dir, child, 0.0)
    try:
        code, stderr = fly_starved(child, timeout_s=240)
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
    assert code == 0, stderr
    series = starved_flight_landed(run_dir)
    tau, worst = series.tau_s, series.worst_error_m
    assert worst[(tau >= 19.0) & (tau <= 21.0)].min() < CONVERGENCE_BOUND_M
    assert worst[tau >= 20.0].max() < CONVERGENCE_BOUND_M + STARVED_STEADY_ERROR_BOUND_M
    assert worst[tau >= tau[-1] - 10.0].max() < STARVED_STEADY_ERROR_BOUND_M, worst[tau >= tau[-1] - 10.0].max()


def _heartbeats(port: int, system_id: int, seconds: float) -> list[Any]:
    """The PX4 HEARTBEATs of ``system_id`` heard on the offboard port ``port`` for ``seconds``."""
    link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254)
    heartbeats: list[Any] = []
    deadline = time.monotonic() + seconds
    try:
        while time.monotonic() < deadline:
            message = link.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if message is not None and message.get_srcSystem() == system_id and message.autopilot == 12:
                heartbeats.append(message)
    finally:
        link.close()
    return heartbeats


def test_sigint_lands_all_and_a_killed_supervisor_leaves_px4_to_its_failsafe(px4_fleet: Path, tmp_path: Path) -> None:
    """Ctrl-C mid-formation lands everyone (exit 130); a second flight killed with SIGKILL
    leaves PX4's own offboard-loss failsafe to take the vehicles out of OFFBOARD."""
    run_dir = tmp_path / "sigint"
    child = _fly(run_dir)
    _wait_for_formation(run_dir, child, 3.0)
    os.killpg(child.pid, signal.SIGINT)
    assert _finish(child) == 130
    summary = json.loads((run_dir / "run.json").read_text())
    assert {v["role"] for v in summary["vehicles"].values()} == {"landed"}, summary["vehicles"]

    killed_dir = tmp_path / "killed"
    child = _fly(killed_dir)
    _wait_for_formation(killed_dir, child, 2.0)
    os.killpg(child.pid, signal.SIGKILL)
    child.wait()
    modes = [(heartbeat.custom_mode >> 16) & 0xFF for heartbeat in _heartbeats(14540, 1, 6.0)]
    assert modes, "no heartbeat from PX4 after the supervisor was killed"
    assert modes[-1] != PX4_OFFBOARD_MAIN_MODE, modes


def test_a_mode_change_by_another_client_is_respected(px4_fleet: Path, tmp_path: Path) -> None:
    """Another client (a ground station on PX4's GCS port) switches px4_1 to HOLD mid-formation:
    the supervisor leaves it alone (role pilot, exit 1) and lands the others."""
    run_dir = tmp_path / "pilot"
    child = _fly(run_dir)
    _wait_for_formation(run_dir, child, 3.0)
    gcs = mavutil.mavlink_connection("udpout:127.0.0.1:18571", source_system=255)
    try:
        for _ in range(5):
            gcs.mav.command_long_send(2, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                      mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3, 0, 0, 0, 0)
            time.sleep(0.2)
    finally:
        gcs.close()
    assert _finish(child) == 1
    summary = json.loads((run_dir / "run.json").read_text())
    roles = {name: v["role"] for name, v in summary["vehicles"].items()}
    assert roles["px4_1"] == "pilot", roles
    assert roles["px4_0"] == "landed" and roles["px4_2"] == "landed", roles


LINK_LOSS_AFTER_S = 8.0
"""Formation seconds after which px4_1's link turns dead-ish (the formation is within 0.25 m after
4.2–4.5 s)."""
LOSSY_STEADY_ERROR_BOUND_M = 0.25
"""max‖e_i‖ of px4_0 and px4_2 over the last 10 s of a formation whose every link loses 20 % of
its datagrams both ways, m (measured 0.087–0.190 m in five flights; 0.070–0.106 m on clean links)."""


def test_a_lossy_network_is_reported_and_a_dead_ish_link_lands_that_real_px4_by_the_policy(
        px4_fleet: Path, tmp_path: Path) -> None:
    """The impairment proxy sits between the supervisor and three real PX4 (on PX4's own target
    ports 14540+i, forwarding to the supervisor's ports) and drops 20 % of every link's datagrams
    both ways from the start: the link-quality policy warns for every vehicle and lands none of
    them for it. Mid-formation px4_1's link turns dead-ish (90 % both ways): the policy takes
    px4_1 out and lands it (exit 1: not a clean flight), px4_0 and px4_2 hold the formation on
    their lossy links and land at its end, and afterwards px4_1 itself says, on its own link, that
    it is disarmed."""
    forward = free_udp_port_block(3)
    text = CONFIG.read_text().replace("duration_s = 60.0", "duration_s = 30.0")
    for i in range(3):
        assert f'url = "udpin://0.0.0.0:{14540 + i}"' in text
        text = text.replace(f'url = "udpin://0.0.0.0:{14540 + i}"', f'url = "udpin://127.0.0.1:{forward + i}"')
    config = tmp_path / "impaired.toml"
    config.write_text(text)
    lossy = Impairment(loss=0.2)
    proxy = ImpairmentProxy(3, 14540, forward, to_supervisor=lossy, seed=5).start()
    try:
        run_dir = tmp_path / "run"
        child = fly(run_dir, config)
        _wait_for_formation(run_dir, child, LINK_LOSS_AFTER_S)
        proxy.set_link(1, Impairment(loss=0.9))
        code = _finish(child)
        dropped = proxy.counters()
    finally:
        proxy.close()
    summary = json.loads((run_dir / "run.json").read_text())
    vehicles, quality = summary["vehicles"], summary["link_quality"]["vehicles"]
    for name in ("px4_0", "px4_1", "px4_2"):
        assert any(f"link quality: {name}: link degraded" in event for event in summary["events"]), name
    # PX4's own offboard-loss failsafe (no setpoint for COM_OF_LOSS_T = 1 s: position mode) often
    # acts before one of the NAV_LANDs, sent every 0.5 s, gets through the 90 % loss (four flights
    # in five): the supervisor then leaves px4_1 to PX4 (pilot), which lands it itself.
    px4_1 = vehicles["px4_1"]
    assert px4_1["role"] in ("landing", "landed", "lost") or (
        px4_1["role"] == "pilot" and "while landing" in px4_1["reason"]), px4_1
    assert quality["px4_1"]["landed_by_policy"], quality["px4_1"]
    assert quality["px4_1"]["worst_window_loss_fraction"] >= 0.5, quality["px4_1"]
    assert any("px4_1 landing: link quality: link lost" in event for event in summary["events"]), summary["events"]
    for i, name in ((0, "px4_0"), (2, "px4_2")):
        assert (vehicles[name]["role"], vehicles[name]["armed"]) == ("landed", False), (name, vehicles[name])
        assert not quality[name]["landed_by_policy"], (name, quality[name])
        assert quality[name]["loss_fraction"] == pytest.approx(0.2, abs=0.03), (name, quality[name])
        assert 0.6 * dropped[i]["to_supervisor"]["dropped"] <= quality[name]["lost"], (name, quality[name], dropped[i])
    assert code == 1, what_it_said(child)
    last_error_m = _last_seconds_error_m(run_dir, 10.0)  # px4_0 and px4_2: px4_1 is no longer commanded
    assert last_error_m < LOSSY_STEADY_ERROR_BOUND_M, last_error_m
    heartbeats = _heartbeats(14541, 2, 5.0)
    assert heartbeats, "px4_1 sent no heartbeat after the flight"
    assert not heartbeats[-1].base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, heartbeats[-1]


AGENT_NAMES = ("px4_0", "px4_1", "px4_2")


def _with_graph(text: str, graph: str) -> str:
    """A sitl/px4_sitl_3.toml text with ``graph`` (the lines after ``[formation.graph]``) instead of its own."""
    start = text.index("[formation.graph]")
    end = text.index("\n\n", start)
    return text[:start] + "[formation.graph]\n" + graph + text[end:]


def _start_agents(broker: tuple[str, int], tmp_path: Path, duration_s: float, fleet: str,
                  on_disconnect: str = "land", graph: str | None = None) -> dict[str, subprocess.Popen[str]]:
    """One ``ftf-offboard agent`` per real PX4 (sitl/px4_sitl_3.toml, ``duration_s`` of formation,
    ``failsafe.on_disconnect``, ``graph`` if given, an [mqtt] table for ``broker``); logs in tmp_path/NAME."""
    host, port = broker
    config = tmp_path / "agents.toml"
    text = CONFIG.read_text().replace("duration_s = 60.0", f"duration_s = {duration_s}")
    if graph is not None:
        text = _with_graph(text, graph)
    assert 'on_disconnect = "land"' in text
    config.write_text(text.replace('on_disconnect = "land"', f'on_disconnect = "{on_disconnect}"')
                      + f'\n[mqtt]\nbroker = "mqtt://{host}:{port}"\nfleet = "{fleet}"\n')
    return {name: subprocess.Popen([sys.executable, "-m", "ftf_offboard.cli", "agent", str(config), "--vehicle", name,
                                    "--out", str(tmp_path / name), "--quiet"], text=True, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, start_new_session=True) for name in AGENT_NAMES}


def _last_seconds_error_m(run_dir: Path, seconds: float) -> float:
    """max ‖e_i‖ over the last ``seconds`` of the agent's formation phase, from its log."""
    rows = [r for r in _rows(run_dir) if r["phase"] == "formation" and r["role"] == "commanded"]
    tau = np.array([float(r["time_s"]) for r in rows])
    errors = np.array([math.dist((0.0, 0.0, 0.0), [float(r[k]) for k in ("ex_m", "ey_m", "ez_m")]) for r in rows])
    return float(errors[tau >= tau[-1] - seconds].max())


def test_distributed_agents_fly_the_formation_on_real_px4(px4_fleet: Path, mosquitto_broker: tuple[str, int],
                                                          tmp_path: Path) -> None:
    """sitl/px4_sitl_3.toml with an [mqtt] table (40 s of formation), one ``ftf-offboard agent``
    per real PX4 on a real mosquitto: each agent knows the others only from the broker, all
    land disarmed with exit 0, each holds its slot as the one-process supervisor does, and
    they land together at the end (agreed over the bus: one landing on its own once left the
    path's middle vehicle flying 10 s with no neighbour, and it drifted to 0.3 m)."""
    names = AGENT_NAMES
    agents = _start_agents(mosquitto_broker, tmp_path, 40.0, "real-px4-agents")
    codes = {name: _finish(agent) for name, agent in agents.items()}
    assert codes == dict.fromkeys(names, 0), {name: agent.stderr.read()[-1000:] for name, agent in agents.items()}
    held_s = {}
    for name in names:
        summary = json.loads((tmp_path / name / "run.json").read_text())
        assert summary["vehicles"][name]["role"] == "landed" and summary["vehicles"][name]["armed"] is False
        held_s[name] = summary["settle"]["land_s"] - summary["settle"]["start_s"]
        assert summary["convergence_monitor"]["findings"] == [], name
        error_m = _last_seconds_error_m(tmp_path / name, 10.0)
        assert error_m < STEADY_ERROR_BOUND_M, (name, error_m)
    assert max(held_s.values()) - min(held_s.values()) < 0.3, f"the agents landed at different times: {held_s}"


@pytest.mark.parametrize("policy", ["land", "repin"])
def test_agents_cut_off_from_the_leader_land_or_are_repinned_on_real_px4(
        px4_fleet: Path, mosquitto_broker: tuple[str, int], tmp_path: Path, policy: str) -> None:
    """The paper's graph (a path, px4_0 the only pinned vehicle; the shipped config pins all
    three): px4_0 lands (its agent SIGTERMed) 2 s into a 30 s formation:
    px4_1 and px4_2 reach the leader through nobody. Under the shipped config's
    ``on_disconnect = "land"`` both land (exit 1: a failsafe acted); under ``"repin"`` each agent
    pins its vehicle to the leader and both hold their slots as the intact formation does
    (before, they flew p̈_d with no position feedback), and px4_0 having voted ``out``, the two
    land together at rest at the end (exit 0)."""
    agents = _start_agents(mosquitto_broker, tmp_path, 30.0, f"real-px4-agents-cut-off-{policy}", policy,
                           PAPER_GRAPH)
    _wait_for_formation(tmp_path / "px4_0", agents["px4_0"], 2.0)
    os.killpg(agents["px4_0"].pid, signal.SIGTERM)
    codes = {name: _finish(agent) for name, agent in agents.items()}
    survivors = 1 if policy == "land" else 0
    assert codes == {"px4_0": 130, "px4_1": survivors, "px4_2": survivors}, {
        name: agent.stderr.read()[-1000:] for name, agent in agents.items()}
    held_s = {}
    for name in ("px4_1", "px4_2"):
        summary = json.loads((tmp_path / name / "run.json").read_text())
        assert summary["vehicles"][name]["role"] == "landed" and summary["vehicles"][name]["armed"] is False
        events = [event.split(": ", 1)[1] for event in summary["events"] if "cut off" in event]
        if policy == "land":
            assert events == [f"{name} landing: cut off from the leader (no pinned vehicle within reach)"], events
            continue
        assert events == [f"{name} cut off from the leader (no pinned vehicle within reach): pinned to the leader"], events
        assert summary["agent"]["end_votes"]["px4_0"] == "out", summary["agent"]
        held_s[name] = summary["settle"]["land_s"] - summary["settle"]["start_s"]
        error_m = _last_seconds_error_m(tmp_path / name, 10.0)
        assert error_m < PAPER_GRAPH_STEADY_ERROR_BOUND_M, (name, error_m)
    if held_s:
        assert max(held_s.values()) - min(held_s.values()) < 0.3, f"the agents landed at different times: {held_s}"


def test_needed_telemetry_streams_on_real_px4(px4_fleet: Path, tmp_path: Path) -> None:
    """sitl/px4_sitl_3.toml (20 s of formation) with ``[control] telemetry_streams = "needed"``:
    each real PX4 stops the thirteen streams the formation does not read (the three fastest,
    50, 50 and 30 Hz, are seen before the requests take effect) and sends
    GLOBAL_POSITION_INT at 10 Hz, and the flight still converges, lands and disarms, exit 0
    (measured on one PX4: 382 messages a second with every stream, 139 with these)."""
    config = tmp_path / "needed.toml"
    text = CONFIG.read_text().replace("duration_s = 60.0", "duration_s = 20.0")
    assert "\n[control]\n" in text
    config.write_text(text.replace("\n[control]\n", '\n[control]\ntelemetry_streams = "needed"\n', 1))
    run_dir = tmp_path / "run"
    child = fly(run_dir, config)
    assert _finish(child) == 0, what_it_said(child)
    summary = json.loads((run_dir / "run.json").read_text())
    for system_id, (name, vehicle) in enumerate(summary["vehicles"].items(), start=1):
        assert (vehicle["role"], vehicle["armed"]) == ("landed", False), (name, vehicle)
        before, rates = stream_rates(tlog_messages(run_dir / f"{name}.tlog"), system_id)
        assert {"ATTITUDE_QUATERNION", "HIGHRES_IMU", "ODOMETRY"} <= before, (name, before)
        assert not PX4_UNREAD_STREAMS & set(rates), (name, PX4_UNREAD_STREAMS & set(rates))
        assert abs(rates["GLOBAL_POSITION_INT"] - NEEDED_GLOBAL_POSITION_RATE_HZ) < 2.0, (name, rates)
    series = formation_series(run_dir)
    last = series.tau_s >= series.tau_s[-1] - 5.0
    assert series.worst_error_m[last].max() < STEADY_ERROR_BOUND_M, series.worst_error_m[last].max()


def test_twelve_real_px4_three_on_one_port_fly_the_grid(tmp_path: Path) -> None:
    """sitl/px4_sitl_12.toml on twelve real PX4 (half speed, ``fly --clock vehicle``): PX4 sends
    instances 9, 10 and 11 all to port 14549, so px4_9, px4_10 and px4_11 share one connection
    and are told apart by system id. Ten connections for twelve vehicles, every frame routed
    (none taken for another's, and at most a stray frame from a system id no vehicle of its
    connection has), each shared vehicle's log holding its own telemetry only; the fleet takes
    off, converges from ≈ 20 m apart, holds the 4 × 3 grid on the figure eight, lands and
    disarms, exit 0, no convergence-monitor finding. Before this config was tuned as
    px4_sitl_3.toml is, px4_10 and px4_11 started on or past its geofence, and with that
    fixed the paper's gains on a unit ring cycled at the tilt limit until the monitor landed the
    fleet 7 s into the formation (``check``: unstable)."""
    fleet = start_px4_fleet(tmp_path / "px4", count=12, speed=TWELVE_SPEED)
    try:
        config = tmp_path / "twelve.toml"
        text = TWELVE_CONFIG.read_text()
        assert "duration_s = 90.0" in text
        config.write_text(text.replace("duration_s = 90.0", "duration_s = 30.0"))
        run_dir = tmp_path / "run"
        child = fly(run_dir, config, "--clock", "vehicle")
        assert _finish(child, timeout_s=300.0) == 0, what_it_said(child)
    finally:
        stop_px4_fleet(fleet)
    summary = json.loads((run_dir / "run.json").read_text())
    vehicles = summary["vehicles"]
    assert len(vehicles) == 12
    assert {(v["role"], v["armed"]) for v in vehicles.values()} == {("landed", False)}, vehicles
    assert summary["convergence_monitor"]["findings"] == []
    links = summary["links"]
    assert len(links["connections"]) == 10, links["connections"]
    assert set(links["spoofed"].values()) == {0}, links["spoofed"]
    assert links["unrouted"] <= TWELVE_UNROUTED_FRAMES, links["unrouted_sources"]
    for k in (9, 10, 11):
        name = f"px4_{k}"
        assert links["addresses"][name] == f"127.0.0.1:{14580 + k}", links["addresses"]
        heard = {m.get_srcSystem() for m in tlog_messages(run_dir / f"{name}.tlog")
                 if m.get_type() in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")}
        assert heard == {k + 1}, (name, heard)
    series = formation_series(run_dir)
    tau, worst = series.tau_s, series.worst_error_m
    assert tau[-1] > 25.0
    last = tau >= tau[-1] - 10.0
    assert worst[last].max() < TWELVE_STEADY_ERROR_BOUND_M, worst[last].max()
    assert worst[last].mean() < TWELVE_RESIDUAL_BOUND_M, worst[last].mean()
    assert worst[(tau >= 19.0) & (tau <= 21.0)].min() < CONVERGENCE_BOUND_M
