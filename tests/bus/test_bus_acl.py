"""The shipped broker configuration (``docker/mosquitto/mosquitto.conf`` and its ``acl``) on a
real mosquitto with a password file: an agent logs in and publishes its own state, the
supervisor hears it and takes an operator's command, a foreign client is refused publishing
another vehicle's state or a command, and a wrong password or no login is refused; a shard's
user, added as the acl's comment shows, publishes its vehicles' topics and no other's."""

from __future__ import annotations

import asyncio
import os
import shutil
import subprocess
from pathlib import Path

import aiomqtt
import pytest
from tests.conftest import start_mosquitto_with_config

from ftf_offboard.bus import Topics
from ftf_offboard.bus.bridge import MqttBridge
from ftf_offboard.bus.bridge_address import parse_broker_url

pytestmark = pytest.mark.timeout(120)

SHIPPED = Path(__file__).resolve().parents[2] / "docker" / "mosquitto"
CONTAINER_CONFIG_DIR = "/mosquitto/config/"  # where docker/compose.yaml mounts docker/mosquitto/
SHIPPED_PORT_LINE = "listener 1883 127.0.0.1"
USERS = {"supervisor": "pw-supervisor", "operator": "pw-operator", "uav1": "pw-uav1", "uav2": "pw-uav2",
         "shard-a": "pw-shard-a"}
STATE = b'{"t": 1.0}'


def _shard_user_block() -> str:
    """The shipped acl's example of a shard's user (for uav1 and uav2), uncommented."""
    lines = (SHIPPED / "acl").read_text(encoding="utf-8").splitlines()
    start = lines.index("#   user shard-a")
    block = []
    for line in lines[start:]:
        if not line.startswith("#   "):
            break
        block.append(line.removeprefix("#   "))
    return "\n".join(block) + "\n"


def _broker(children, tmp_path: Path, acl_extra: str = "") -> tuple[str, int]:
    passwd = shutil.which("mosquitto_passwd") or "/usr/bin/mosquitto_passwd"
    passwords = tmp_path / "passwords"
    for k, (user, password) in enumerate(USERS.items()):
        subprocess.run([passwd, *(["-c"] if k == 0 else []), "-b", str(passwords), user, password], check=True,
                       capture_output=True)
    passwords.chmod(0o600)
    (tmp_path / "acl").write_text((SHIPPED / "acl").read_text(encoding="utf-8") + acl_extra, encoding="utf-8")
    shipped = (SHIPPED / "mosquitto.conf").read_text(encoding="utf-8")
    assert SHIPPED_PORT_LINE in shipped and f"password_file {CONTAINER_CONFIG_DIR}passwords" in shipped
    host, port, _ = start_mosquitto_with_config(
        children, os.fspath(tmp_path),
        lambda port: shipped.replace(CONTAINER_CONFIG_DIR, f"{tmp_path}/").replace(
            SHIPPED_PORT_LINE, f"listener {port} 127.0.0.1"))
    return host, port


def _client(host: str, port: int, user: str) -> aiomqtt.Client:
    return aiomqtt.Client(host, port, username=user, password=USERS[user], identifier=f"test-{user}")


def test_the_shipped_acl_lets_each_client_publish_only_its_own_topics(children, tmp_path: Path) -> None:
    host, port = _broker(children, tmp_path)
    topics = Topics("lab")

    async def scenario() -> tuple[list[tuple[str, bytes]], list[str]]:
        heard: list[tuple[str, bytes]] = []
        supervisor_url = parse_broker_url(f"mqtt://supervisor:{USERS['supervisor']}@{host}:{port}")
        async with MqttBridge(supervisor_url, topics, ("uav1", "uav2")) as bridge, \
                _client(host, port, "supervisor") as watcher:
            await watcher.subscribe(f"{topics.root}/#", qos=1)
            async with _client(host, port, "uav2") as foreign, _client(host, port, "uav1") as agent, \
                    _client(host, port, "operator") as operator:
                await asyncio.sleep(0.2)  # the bridge's subscription is in place
                await foreign.publish(topics.state("uav1"), STATE, qos=1)       # another vehicle's state
                await foreign.publish(topics.commands, b'{"command": "land"}', qos=1)  # a command
                await foreign.publish(topics.ready("uav1"), b'{"t": 1.0}', qos=1)   # another agent's ready
                await foreign.publish(topics.end("uav1"), b'{"t": 1.0}', qos=1)     # and end-of-mission vote
                await foreign.publish(topics.state("uav2"), STATE, qos=1)       # its own: allowed
                await agent.publish(topics.state("uav1"), STATE, qos=1)
                await agent.publish(topics.end("uav1"), b'{"t": 1.0}', qos=1)       # its own vote: allowed
                await operator.publish(topics.commands, b'{"command": "leave", "vehicle": "uav2"}', qos=1)
                async for message in watcher.messages:
                    heard.append((str(message.topic), bytes(message.payload)))
                    if str(message.topic) == topics.commands:
                        break
            command = await asyncio.wait_for(bridge.commands.get(), 5)
            commands = [command.command]
            while not bridge.commands.empty():
                commands.append(bridge.commands.get_nowait().command)
        return heard, commands

    heard, commands = asyncio.run(scenario())
    # Each publisher's messages reach a subscriber in order: had the foreign ones been let
    # through, they would be here before the operator's command.
    assert [topic for topic, _ in heard] == [topics.state("uav2"), topics.state("uav1"), topics.end("uav1"),
                                             topics.commands]
    assert commands == ["leave"]


def test_a_shard_user_publishes_its_vehicles_topics_only(children, tmp_path: Path) -> None:
    host, port = _broker(children, tmp_path, _shard_user_block())
    topics = Topics("lab")
    clock = b'{"name": "uav1", "command": "hold", "t": 1.0}'

    async def scenario() -> list[str]:
        heard: list[str] = []
        async with _client(host, port, "supervisor") as watcher:
            await watcher.subscribe(f"{topics.root}/#", qos=1)
            async with _client(host, port, "shard-a") as shard, _client(host, port, "uav2") as agent:
                await shard.publish(topics.state("uav3"), STATE, qos=1)          # not one of its vehicles
                await shard.publish(topics.ready("uav3"), b'{"t": 1.0}', qos=1)
                await shard.publish(topics.end("uav3"), b'{"t": 1.0}', qos=1)
                await shard.publish(topics.commands, b'{"command": "land"}', qos=1)
                await shard.publish(topics.clock_change("uav2"), clock, qos=1)  # proposals: its first vehicle's
                for name in ("uav1", "uav2"):
                    await shard.publish(topics.state(name), STATE, qos=1)
                    await shard.publish(topics.ready(name), b'{"t": 1.0}', qos=1)
                    await shard.publish(topics.end(name), b'{"t": 1.0}', qos=1)
                await shard.publish(topics.clock_change("uav1"), clock, qos=1)
                await agent.publish(topics.clock_change("uav2"), clock, qos=1)  # a one-vehicle agent's own
                async for message in watcher.messages:
                    heard.append(str(message.topic))
                    if str(message.topic) == topics.clock_change("uav2"):
                        break
        return heard

    assert asyncio.run(scenario()) == [topics.state("uav1"), topics.ready("uav1"), topics.end("uav1"),
                                       topics.state("uav2"), topics.ready("uav2"), topics.end("uav2"),
                                       topics.clock_change("uav1"), topics.clock_change("uav2")]


def test_a_wrong_password_or_no_login_is_refused(children, tmp_path: Path) -> None:
    host, port = _broker(children, tmp_path)

    async def attempt(**login: str) -> None:
        async with aiomqtt.Client(host, port, **login):
            pass

    for login in ({"username": "uav1", "password": "not-it"}, {}):
        with pytest.raises(aiomqtt.MqttError):
            asyncio.run(attempt(**login))
