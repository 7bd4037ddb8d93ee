"""MQTT broker addresses: ``mqtt://HOST[:PORT]``."""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_MQTT_PORT = 1883


@dataclass(frozen=True)
class BrokerAddress:
    """Host and TCP port of an MQTT broker."""

    host: str
    port: int = DEFAULT_MQTT_PORT

    def __str__(self) -> str:
        return f"mqtt://{self.host}:{self.port}"


def parse_broker_url(url: str) -> BrokerAddress:
    """Parse ``mqtt://HOST[:PORT]``; a ValueError names the URL and what was expected."""
    if not isinstance(url, str) or not url.startswith("mqtt://"):
        raise ValueError(f"broker URL {url!r}: expected mqtt://HOST[:PORT]")
    rest = url[len("mqtt://") :].rstrip("/")
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        host, port_text = rest, str(DEFAULT_MQTT_PORT)
    if not host or not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise ValueError(f"broker URL {url!r}: expected mqtt://HOST[:PORT] with a port from 1 to 65535")
    return BrokerAddress(host, int(port_text))
