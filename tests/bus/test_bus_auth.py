"""Broker credentials and TLS: the URL parser, the config keys, and a real mosquitto that
refuses anonymous clients (password file) or speaks only TLS (a CA made here with openssl)."""

from __future__ import annotations

import asyncio
import os
import shutil
import subprocess
from pathlib import Path

import aiomqtt
import pytest
from tests.conftest import start_mosquitto

from ftf_offboard.bus import Topics
from ftf_offboard.bus.bridge import BrokerAddress, MqttBridge
from ftf_offboard.bus.bridge_address import parse_broker_url
from ftf_offboard.config import parse_config
from ftf_offboard.errors import UsageError

pytestmark = pytest.mark.timeout(120)

MINIMAL = """
[[vehicles]]
name = "a"
url = "udpin://127.0.0.1:20001"
system_id = 1
[formation]
shape = "line"
spacing_m = 2.0
[formation.graph]
topology = "path"
pins = { a = 1.0 }
[leader]
kind = "hold"
position = [0.0, 0.0, 3.0]
duration_s = 10.0
"""


def _config(mqtt: str):
    import tomllib

    return parse_config(tomllib.loads(MINIMAL + "[mqtt]\n" + mqtt), "auth.toml")


def test_user_and_password_are_parsed_and_never_shown() -> None:
    broker = parse_broker_url("mqtt://op%40lab:s3cr%3At@10.0.0.2:1884")
    assert (broker.host, broker.port, broker.username, broker.password) == ("10.0.0.2", 1884, "op@lab", "s3cr:t")
    assert "s3cr" not in str(broker) and "s3cr" not in repr(broker)
    assert str(broker) == "mqtt://op@lab@10.0.0.2:1884"
    assert parse_broker_url("mqtt://user@host") == BrokerAddress("host", 1883, "user", None)
    tls = parse_broker_url("mqtts://host")
    assert tls.tls and tls.port == 8883 and str(tls) == "mqtts://host:8883"
    with pytest.raises(ValueError) as raised:
        parse_broker_url("mqtt://user:hunter2@host:99999")
    assert "hunter2" not in str(raised.value) and "user:***@host" in str(raised.value)


def test_password_from_the_environment_or_a_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FTF_TEST_MQTT_PASSWORD", "from-env")
    config = _config('broker = "mqtt://agent@127.0.0.1"\npassword_env = "FTF_TEST_MQTT_PASSWORD"\n')
    assert config.mqtt is not None and config.mqtt.broker.password == "from-env"
    secret = tmp_path / "password"
    secret.write_text("from-file\n")
    config = _config(f'broker = "mqtt://agent@127.0.0.1"\npassword_file = "{secret}"\n')
    assert config.mqtt is not None and config.mqtt.broker.password == "from-file"


@pytest.mark.parametrize(("mqtt", "expected"), [
    ('broker = "mqtt://a@h"\npassword_env = "FTF_TEST_UNSET_VARIABLE"\n',
     "auth.toml: mqtt.password_env: environment variable 'FTF_TEST_UNSET_VARIABLE' is not set"),
    ('broker = "mqtt://a:pw@h"\npassword_env = "X"\n',
     "auth.toml: mqtt.password_env: give the password once, not in the broker URL and password_env"),
    ('broker = "mqtt://a@h"\npassword_file = "/nonexistent/pw"\n',
     "auth.toml: mqtt.password_file: cannot read '/nonexistent/pw' (No such file or directory)"),
    ('broker = "mqtt://h"\nca_file = "/etc/hostname"\n', "auth.toml: mqtt.ca_file: only with a TLS broker (mqtts://)"),
    ('broker = "mqtt://a:hunter2@h:0"\n', "auth.toml: mqtt.broker: broker URL 'mqtt://a:***@h:0'"),
])
def test_bad_credentials_settings_are_one_line_errors(mqtt: str, expected: str) -> None:
    os.environ.pop("FTF_TEST_UNSET_VARIABLE", None)
    with pytest.raises(UsageError) as raised:
        _config(mqtt)
    assert str(raised.value).startswith(expected) and "hunter2" not in str(raised.value)


def _password_broker(children, tmp_path: Path) -> tuple[str, int]:
    passwd = shutil.which("mosquitto_passwd") or "/usr/bin/mosquitto_passwd"
    password_file = tmp_path / "passwords"
    subprocess.run([passwd, "-c", "-b", str(password_file), "operator", "right-password"], check=True,
                   capture_output=True)
    password_file.chmod(0o600)
    host, port, _ = start_mosquitto(children, os.fspath(tmp_path), f"password_file {password_file}",
                                    anonymous=False)
    return host, port


def test_a_broker_with_a_password_file_takes_the_config_credentials(children, tmp_path: Path) -> None:
    host, port = _password_broker(children, tmp_path)
    topics = Topics("lab")

    async def scenario() -> None:
        good = parse_broker_url(f"mqtt://operator:right-password@{host}:{port}")
        async with MqttBridge(good, topics, ("a",)) as bridge:
            async with aiomqtt.Client(host, port, username="operator", password="right-password") as operator:
                await asyncio.sleep(0.2)
                await operator.publish(topics.commands, b'{"command": "land"}', qos=1)
                command = await asyncio.wait_for(bridge.commands.get(), 5)
                assert command.command == "land"
        for url in (f"mqtt://operator:wrong@{host}:{port}", f"mqtt://{host}:{port}"):
            with pytest.raises(UsageError) as raised:
                async with MqttBridge(parse_broker_url(url), topics, ("a",)):
                    pass
            message = str(raised.value)
            assert "cannot connect" in message and "\n" not in message and "wrong" not in message

    asyncio.run(scenario())


def _certificates(directory: Path) -> tuple[Path, Path, Path]:
    """A CA and a server certificate for 127.0.0.1 signed by it."""
    openssl = shutil.which("openssl")
    if openssl is None:
        pytest.fail("openssl is not installed")
    ca_key, ca, key, csr, cert = (directory / n for n in ("ca.key", "ca.pem", "server.key", "server.csr", "server.pem"))
    ext = directory / "san.cnf"
    ext.write_text("subjectAltName = IP:127.0.0.1\n")
    run = lambda *args: subprocess.run([openssl, *args], check=True, capture_output=True)  # noqa: E731
    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(ca_key), "-out", str(ca), "-days", "2",
        "-subj", "/CN=ftf-test-ca")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(csr), "-subj", "/CN=127.0.0.1")
    run("x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key), "-CAcreateserial", "-out", str(cert),
        "-days", "2", "-extfile", str(ext))
    return ca, cert, key


def test_mqtts_connects_to_a_tls_broker_checked_against_the_ca_file(children, tmp_path: Path) -> None:
    ca, cert, key = _certificates(tmp_path)
    host, port, _ = start_mosquitto(children, os.fspath(tmp_path), f"cafile {ca}\ncertfile {cert}\nkeyfile {key}")
    topics = Topics("lab")
    config = _config(f'broker = "mqtts://{host}:{port}"\nca_file = "{ca}"\n')
    assert config.mqtt is not None

    async def scenario() -> None:
        async with MqttBridge(config.mqtt.broker, topics, ("a",)) as bridge:
            await bridge.publish_status(1.0, "connect", None, [])
        # plain MQTT to the TLS listener is refused, as is TLS without the CA
        with pytest.raises(UsageError):
            async with MqttBridge(parse_broker_url(f"mqtt://{host}:{port}"), topics, ("a",)):
                pass
        with pytest.raises(UsageError):
            async with MqttBridge(parse_broker_url(f"mqtts://{host}:{port}"), topics, ("a",)):
                pass

    asyncio.run(scenario())
