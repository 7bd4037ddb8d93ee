"""MAVLink 2 signing end to end against the built-in vehicles (``sim --signing-key``): the key
from the config (environment variable or file, never printed), the supervisor signs and checks,
and a clear error names a mismatch either way."""

from __future__ import annotations

import asyncio
import os
import tomllib
from pathlib import Path

import pytest
from e2e_flights import finish, run_summary, start_flight, start_simulator, write_config

from ftf_offboard.config import load_config, parse_config
from ftf_offboard.errors import UsageError
from ftf_offboard.ports import free_udp_port_block
from ftf_offboard.supervisor.autopilot import MAV_CMD_SET_MESSAGE_INTERVAL, Px4Autopilot
from ftf_offboard.supervisor.clock import WallClock
from ftf_offboard.supervisor.links import Links
from ftf_offboard.supervisor.state import MSG_LOCAL_POSITION_NED, FleetState

KEY = "7f" * 16 + "a5" * 16
OTHER_KEY = "11" * 32
ENV = "FTF_TEST_SIGNING_KEY"

pytestmark = pytest.mark.timeout(300)


def _signed_config(tmp_path: Path, base: int, env: str | None = ENV, duration_s: float = 3.0) -> Path:
    path = write_config(tmp_path, base, duration_s=duration_s, leader_altitude_m=2.0)
    if env is not None:
        text = path.read_text().replace("\nsystem_id = ", f'\nsigning_key_env = "{env}"\nsystem_id = ')
        path.write_text(text)
    return path


def _hear(config_path: Path, seconds: float = 3.0) -> tuple[FleetState, Links, dict]:
    """Open the config's links for a few seconds, ask vehicle 0 for a message interval, and
    return what was heard."""
    config = load_config(config_path, probe_ports=False)

    async def scenario() -> tuple[FleetState, Links, dict]:
        state = FleetState([Px4Autopilot() for _ in range(3)], WallClock(), config.origin, [None] * 3)
        links = await Links.open(config.vehicles, state)
        try:
            for _ in range(int(seconds / 0.1)):
                await asyncio.sleep(0.1)
                if links.is_reachable(0):
                    links.request_interval(0, MSG_LOCAL_POSITION_NED, 0.02)
            hints = {i: links.signing_hint(i) for i in range(3)}
            return state, links, {"hints": hints, "counters": links.counters()}
        finally:
            links.close()

    return asyncio.run(scenario())


def test_with_the_same_key_the_vehicles_are_heard_and_obey(children, tmp_path: Path, monkeypatch) -> None:
    base = free_udp_port_block(6)
    monkeypatch.setenv(ENV, KEY)
    start_simulator(children, base, base + 3, signing_key=KEY)
    state, _, heard = _hear(_signed_config(tmp_path, base))
    assert all(state.heartbeats > 0)
    assert state.events[0].acks.get(MAV_CMD_SET_MESSAGE_INTERVAL) == 0  # our signed command was accepted
    assert all(c["bad_signature"] == 0 for c in heard["counters"]["connections"])
    assert heard["hints"] == {0: "", 1: "", 2: ""}


def test_with_another_key_nothing_is_accepted_and_the_hint_says_why(children, tmp_path: Path, monkeypatch) -> None:
    base = free_udp_port_block(6)
    monkeypatch.setenv(ENV, OTHER_KEY)
    start_simulator(children, base, base + 3, signing_key=KEY)
    state, _, heard = _hear(_signed_config(tmp_path, base))
    assert not any(state.heartbeats > 0)
    assert "refused for a missing or wrong MAVLink 2 signature" in heard["hints"][0]


def test_a_signing_vehicle_and_a_config_without_key_is_named(children, tmp_path: Path) -> None:
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3, signing_key=KEY)
    state, _, heard = _hear(_signed_config(tmp_path, base, env=None))
    assert all(state.heartbeats > 0)  # heard unchecked...
    assert MAV_CMD_SET_MESSAGE_INTERVAL not in state.events[0].acks  # ...but it refuses our unsigned commands
    assert "signs its frames but the config has no signing key" in heard["hints"][0]
    assert heard["counters"]["signed_unverified"]["uav1"] > 0
    assert any("signs its frames" in note for note in state.events[0].notes)


def test_a_config_with_a_key_against_an_unsigned_vehicle_is_named(children, tmp_path: Path, monkeypatch) -> None:
    base = free_udp_port_block(6)
    monkeypatch.setenv(ENV, KEY)
    start_simulator(children, base, base + 3)
    state, _, heard = _hear(_signed_config(tmp_path, base))
    assert not any(state.heartbeats > 0)
    assert "missing or wrong MAVLink 2 signature" in heard["hints"][1]


def test_a_signed_flight_flies_lands_and_refuses_nothing(children, tmp_path: Path) -> None:
    base = free_udp_port_block(6)
    start_simulator(children, base, base + 3, signing_key=KEY)
    key_file = tmp_path / "signing.key"
    key_file.write_text(KEY + "\n")
    path = write_config(tmp_path, base, duration_s=3.0, leader_altitude_m=2.0)
    path.write_text(path.read_text().replace("\nsystem_id = ", f'\nsigning_key_file = "{key_file}"\nsystem_id = '))
    run_dir = tmp_path / "run"
    flight = start_flight(children, path, run_dir)
    code, stderr = finish(flight)
    assert code == 0, stderr[-2000:]
    summary = run_summary(run_dir)
    assert summary["outcome"] == "end of the trajectory"
    assert all(v["reason"] == "disarmed" for v in summary["vehicles"].values())
    assert all(c["bad_signature"] == 0 for c in summary["links"]["connections"])
    assert KEY not in (run_dir / "run.json").read_text() and KEY not in stderr


MINIMAL = """
[[vehicles]]
name = "a"
url = "{url}"
system_id = 1
{extra}
[formation]
shape = "line"
spacing_m = 2.0
[formation.graph]
topology = "path"
pins = {{ a = 1.0 }}
[leader]
kind = "hold"
position = [0.0, 0.0, 3.0]
duration_s = 10.0
"""


def _parse(extra: str, url: str = "udpin://127.0.0.1:20001"):
    return parse_config(tomllib.loads(MINIMAL.format(url=url, extra=extra)), "signing.toml")


@pytest.mark.parametrize(("extra", "url", "expected"), [
    (f'signing_key_env = "{ENV}_UNSET"', "udpin://127.0.0.1:20001",
     f"signing.toml: vehicles[0].signing_key_env: environment variable '{ENV}_UNSET' is not set"),
    (f'signing_key_env = "{ENV}_SHORT"', "udpin://127.0.0.1:20001",
     f"signing.toml: vehicles[0].signing_key_env: environment variable '{ENV}_SHORT' must hold 64 hexadecimal digits"),
    ('signing_key_file = "/nonexistent/key"', "udpin://127.0.0.1:20001",
     "signing.toml: vehicles[0].signing_key_file: cannot read '/nonexistent/key'"),
    (f'signing_key_env = "{ENV}_GOOD"\nsigning_key_file = "/x"', "udpin://127.0.0.1:20001",
     "signing.toml: vehicles[0].signing_key_file: give signing_key_env or signing_key_file, not both"),
    (f'signing_key_env = "{ENV}_GOOD"', "serial:///dev/null:57600",
     "signing.toml: vehicles[0].url: MAVLink 2 signing is supported on UDP connections only, not serial"),
    (f'signing_key_env = "{ENV}_GOOD"', "tcp://127.0.0.1:5760",
     "signing.toml: vehicles[0].url: MAVLink 2 signing is supported on UDP connections only, not tcp"),
])
def test_bad_signing_settings_are_one_line_errors_that_never_show_the_key(extra: str, url: str, expected: str,
                                                                          monkeypatch) -> None:
    monkeypatch.delenv(f"{ENV}_UNSET", raising=False)
    monkeypatch.setenv(f"{ENV}_SHORT", "abcd" + KEY[:20])
    monkeypatch.setenv(f"{ENV}_GOOD", KEY)
    with pytest.raises(UsageError) as raised:
        _parse(extra, url)
    message = str(raised.value)
    assert message.startswith(expected) and "\n" not in message and KEY[:20] not in message


def test_the_key_is_read_and_never_in_repr(monkeypatch) -> None:
    monkeypatch.setenv(ENV, KEY)
    vehicle = _parse(f'signing_key_env = "{ENV}"').vehicles[0]
    assert vehicle.signing_key == bytes.fromhex(KEY)
    assert KEY not in repr(vehicle) and "7f7f" not in repr(vehicle)
    os.environ.pop(ENV, None)


def _provision(children, config: Path, *args: str) -> tuple[int, str, str]:
    child = children.ftf_offboard("provision-signing", str(config), *args)
    out, err = child.communicate(timeout=120)
    return child.returncode, out, err


def test_provisioning_gives_unsigned_vehicles_the_key_and_then_they_fly_signed(children, tmp_path: Path,
                                                                                monkeypatch) -> None:
    base = free_udp_port_block(6)
    monkeypatch.setenv(ENV, KEY)
    start_simulator(children, base, base + 3)  # no key: the vehicles do not sign
    config = _signed_config(tmp_path, base)
    code, out, err = _provision(children, config)
    assert code == 0, (out, err)
    lines = out.splitlines()
    assert len(lines) == 3 and all("provisioned: it now signs its heartbeats with the config's key" in line
                                   for line in lines), out
    assert KEY not in out + err and KEY[:16] not in out + err
    state, _, heard = _hear(config)  # the supervisor's strict links: signed frames only
    assert all(state.heartbeats > 0)
    assert state.events[0].acks.get(MAV_CMD_SET_MESSAGE_INTERVAL) == 0
    assert heard["hints"] == {0: "", 1: "", 2: ""}
    code, out, _ = _provision(children, config, "--vehicle", "uav2")
    assert code == 0 and out.strip().endswith("uav2 (system 2, udpin://127.0.0.1:%d): already signing with the "
                                              "config's key" % (base + 1)), out


def test_provisioning_names_a_vehicle_that_signs_with_another_key(children, tmp_path: Path, monkeypatch) -> None:
    base = free_udp_port_block(6)
    monkeypatch.setenv(ENV, OTHER_KEY)
    start_simulator(children, base, base + 3, signing_key=KEY)
    code, out, _ = _provision(children, _signed_config(tmp_path, base), "--timeout-s", "2")
    assert code == 1
    assert all("it signs with another key" in line for line in out.splitlines()), out


def test_provisioning_without_vehicles_or_keys_says_so_in_one_line(children, tmp_path: Path, monkeypatch) -> None:
    base = free_udp_port_block(6)
    monkeypatch.setenv(ENV, KEY)
    code, out, _ = _provision(children, _signed_config(tmp_path, base), "--timeout-s", "0.5", "--vehicle", "uav1")
    assert code == 1 and out.count("\n") == 1 and "no heartbeat from component 1 within 0.5 s" in out
    for args, expected in ((("--vehicle", "uav9"), "--vehicle 'uav9': no such vehicle"),
                           (("--timeout-s", "nan"), "--timeout-s must be in (0, 600] s")):
        code, _, err = _provision(children, _signed_config(tmp_path, base), *args)
        assert code == 2 and expected in err and err.count("\n") == 1, err
    code, _, err = _provision(children, _signed_config(tmp_path, base, env=None))
    assert code == 2 and "no vehicle in the config has a signing key" in err and err.count("\n") == 1
