"""``ftf-offboard sim`` as a process: ready line, clean stop, one-line errors; MAVProxy headless."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import signal
import socket
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from ftf_offboard import demo
from ftf_offboard.ports import GCS_PORT, free_udp_port_block
from ftf_offboard.sim import cli as sim_cli
from tests.conftest import ChildProcesses

pytestmark = pytest.mark.timeout(60)


def _ready_line(child: object) -> str:
    line = child.stdout.readline()  # type: ignore[attr-defined]
    assert line.startswith("ready: "), line
    return line


def test_sim_prints_ready_and_stops_cleanly_on_sigterm(children: ChildProcesses) -> None:
    ports = free_udp_port_block(4)
    child = children.ftf_offboard(
        "sim", "--count", "2", "--target-base-port", str(ports), "--bind-base-port", str(ports + 2),
        "--gcs-port", "0", "--initial-positions", "0,0,0;3,0,0", "--lockstep",
    )
    line = _ready_line(child)
    assert "2 vehicles" in line and f"{ports + 2}-{ports + 3}" in line
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", ports + 1))
    listener.settimeout(3.0)
    data, (_, source_port) = listener.recvfrom(2048)
    assert data[0] == 0xFD and source_port == ports + 3
    listener.close()
    child.send_signal(signal.SIGTERM)
    assert child.wait(10) == 0


def test_ready_line_names_the_shared_target_ports_and_system_ids(children: ChildProcesses) -> None:
    ports = free_udp_port_block(5)
    child = children.ftf_offboard(
        "sim", "--count", "3", "--target-base-port", str(ports), "--vehicles-per-target-port", "2",
        "--bind-base-port", str(ports + 2), "--gcs-port", "0", "--initial-positions", "0,0,0;3,0,0;6,0,0",
    )
    line = _ready_line(child)
    assert "3 vehicles, sysid 1-2" in line and f"sending to 127.0.0.1:{ports}-{ports + 1}" in line, line
    child.send_signal(signal.SIGTERM)
    assert child.wait(10) == 0


@pytest.mark.parametrize(
    "arguments, fragment",
    [
        (["--initial-positions", "1,2"], "initial positions"),
        (["--signing-key", "zz"], "signing-key"),
        (["--param", "NOPE=1"], "NOPE"),
        (["--lockstep", "--lockstep-period", "nan"], "lockstep period"),
        (["--lockstep-period", "1e300"], "lockstep period"),
        (["--speed", "inf"], "speed"),
        (["--home", "nan,0,0"], "--home"),
        (["--initial-positions", "nan,0,0"], "initial positions"),
        (["--param", "MPC_THR_HOVER=nan"], "MPC_THR_HOVER"),
        (["--vehicles-per-target-port", "0"], "vehicles per target port"),
    ],
)
def test_bad_arguments_are_one_line_exit_2(children: ChildProcesses, arguments: list[str], fragment: str) -> None:
    child = children.ftf_offboard("sim", "--gcs-port", "0", *arguments)
    out, err = child.communicate(timeout=20)
    assert child.returncode == 2
    assert len(err.strip().splitlines()) == 1 and fragment in err
    assert "Traceback" not in err


def test_port_in_use_is_named(children: ChildProcesses) -> None:
    port = free_udp_port_block(2)
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", port + 1))
    try:
        child = children.ftf_offboard("sim", "--target-base-port", str(port), "--bind-base-port", str(port + 1),
                                      "--gcs-port", "0")
        _, err = child.communicate(timeout=20)
    finally:
        taken.close()
    assert child.returncode == 2 and str(port + 1) in err and len(err.strip().splitlines()) == 1


@pytest.mark.skipif(shutil.which("mavproxy.py") is None, reason="MAVProxy is not installed")
def test_mavproxy_headless_reads_mode_and_parameters(children: ChildProcesses, tmp_path: Path) -> None:
    ports = free_udp_port_block(2)
    sim = children.ftf_offboard("sim", "--target-base-port", str(ports), "--bind-base-port", str(ports + 1),
                                "--gcs-port", "0")
    _ready_line(sim)
    proxy = children.start(
        ["mavproxy.py", f"--master=udpin:127.0.0.1:{ports}", "--non-interactive"],
        cwd=tmp_path, stdin=subprocess.DEVNULL,
    )
    parameters = tmp_path / "mav.parm"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not parameters.exists():
        time.sleep(0.2)
    assert parameters.exists(), "MAVProxy saved no parameter file"
    time.sleep(0.5)
    proxy.send_signal(signal.SIGTERM)
    out, _ = proxy.communicate(timeout=10)
    assert "Detected vehicle 1:1" in out and "Mode LOITER" in out
    values = dict(line.split()[:2] for line in parameters.read_text().splitlines() if line.strip())
    assert float(values["MPC_THR_HOVER"]) == pytest.approx(0.5)
    assert values["MAV_SYS_ID"] == "1", "PX4's bytewise INT32 encoding, decoded by MAVProxy"


def test_a_ground_station_on_the_gcs_port_sees_every_vehicle(children: ChildProcesses) -> None:
    """As PX4 SITL streams to 14550, each vehicle streams its ground-station link to the GCS
    port with no other flag (here a free port given explicitly, never 14550 in a test)."""
    ports = free_udp_port_block(5)
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports + 4}", source_system=255)
    try:
        sim = children.ftf_offboard("sim", "--count", "3", "--target-base-port", str(ports),
                                    "--bind-base-port", str(ports + 5), "--gcs-port", str(ports + 4))
        assert f"GCS {ports + 4}" in _ready_line(sim)
        seen: set[int] = set()
        deadline = time.monotonic() + 20
        while seen != {1, 2, 3} and time.monotonic() < deadline:
            message = listener.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if message is not None:
                seen.add(message.get_srcSystem())
        assert seen == {1, 2, 3}
    finally:
        listener.close()


def test_the_gcs_link_defaults_to_px4s_14550_for_sim_and_demo() -> None:
    for module in (sim_cli, demo):
        parser = argparse.ArgumentParser()
        module.configure(parser)
        assert parser.parse_args([]).gcs_port == GCS_PORT == 14550
    options = sim_cli.options_from_args(_sim_parser().parse_args(["--gcs-port", "0"]))
    assert options.gcs_port is None
    assert sim_cli.options_from_args(_sim_parser().parse_args([])).gcs_port == 14550


def _sim_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    sim_cli.configure(parser)
    return parser


def test_gcs_port_0_switches_the_ground_station_link_off(children: ChildProcesses) -> None:
    ports = free_udp_port_block(2)
    sim = children.ftf_offboard("sim", "--target-base-port", str(ports), "--bind-base-port", str(ports + 1),
                                "--gcs-port", "0")
    line = _ready_line(sim)
    assert "GCS" not in line
    sim.send_signal(signal.SIGTERM)
    assert sim.wait(10) == 0
