"""JSON payloads on the MQTT bus, validated: a bad payload is one ``PayloadError`` line naming
the topic and the field, never a traceback and never a crash of the receiver."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

COMMANDS = ("land", "leave", "hold", "resume", "rtl")
"""Commands the supervisor takes: ``land`` (every vehicle, or the one named) and ``leave`` (the
named vehicle leaves the formation and lands; the others regroup on the leader); ``hold`` (the
leader slows to rest on its path, the formation hovers there, the mission clock stops) and
``resume``; ``rtl`` (every vehicle, or the one named, returns to its own home and lands there)."""
FORMATION_COMMANDS = ("hold", "resume")
"""Commands for the whole formation, which name no vehicle."""

MAX_PAYLOAD_BYTES = 4096
"""Larger payloads are refused unread (a state is about 150 bytes)."""
MAX_BRACKETS = 16
"""Payloads with more ``[`` and ``{`` than this are refused unparsed: every payload here is an
object holding at most two short arrays, and ``"[" * 60000`` once overflowed the parser's stack."""
MAX_NUMBER_CHARS = 32
"""Longest number literal accepted; a 5000-digit integer once raised past the parser."""


class PayloadError(ValueError):
    """A payload that cannot be used; the message names the topic and the field."""


@dataclass(frozen=True)
class VehicleStatePayload:
    """One vehicle's state in the formation frame.

    Attributes:
        name: vehicle name from the config.
        time_s: the sender's clock, seconds (the supervisor's or agent's control clock).
        position_enu: (3,) metres, formation ENU frame.
        velocity_enu: (3,) m/s.
        yaw_rad: heading in ENU (from East, counter-clockwise), radians.
        mode: flight mode label as the autopilot reports it (``OFFBOARD``, ``AUTO.LAND``…).
        armed: armed state.
        in_formation: whether the vehicle is currently flown by the consensus law in the
            formation phase (not during the takeoff, not landing).
        geodetic: (lat °, lon °, alt m AMSL) of its latest GLOBAL_POSITION_INT, or None.
        battery_pct: remaining battery of its SYS_STATUS, %, or None when unknown.
        link_loss: fraction of its frames lost over the link-quality window, or None.
        acceleration_enu: (3,) m/s², what the sender's inner-loop model says its vehicle
            accelerates at now (distributed agents send it so that their neighbours can
            predict the vehicle as the agent predicts its own), or None.
        hops: how many graph edges the vehicle is from a vehicle pinned to the leader through
            the vehicles flying the formation, as its agent reckons it (0 when pinned; the
            fleet's size or more: cut off), or None from a sender that does not say.
    """

    name: str
    time_s: float
    position_enu: np.ndarray
    velocity_enu: np.ndarray
    yaw_rad: float = 0.0
    mode: str = ""
    armed: bool = False
    in_formation: bool = True
    geodetic: tuple[float, float, float] | None = None
    battery_pct: float | None = None
    link_loss: float | None = None
    acceleration_enu: np.ndarray | None = None
    hops: int | None = None


MAX_HOPS = 100_000
"""Largest hop count a state may carry (a fleet of more vehicles is not flown here)."""
MAX_STATE_ACCELERATION_MPS2 = 2.0 * 9.80665
"""Largest acceleration component a state may carry, m/s² (2 g: no quadrotor of the configs'
limits does more), so that no payload makes a receiver predict a neighbour anywhere."""


@dataclass(frozen=True)
class ReadyPayload:
    """A distributed agent's announcement that its vehicle hovers at its takeoff point.

    Attributes:
        name: the agent's vehicle name.
        time_s: when the takeoff settled, on the time the agents share (the vehicles' own
            time on the simulator, Unix time on real vehicles).
    """

    name: str
    time_s: float


END_VOTES = ("moving", "at_rest", "out", "landing")
"""An agent's vote for one of its vehicles in the settle hold at the mission's end: still
``moving``; ``at_rest``; ``out`` of the formation (it left or landed before, so it holds nobody
up); ``landing`` (its agent has begun the end-of-mission landing, so every agent lands)."""


@dataclass(frozen=True)
class EndPayload:
    """A distributed agent's vote on the mission's end for one of its vehicles.

    Attributes:
        name: the vehicle's name.
        time_s: when the vote was cast, on the time the agents share.
        vote: one of :data:`END_VOTES`.
    """

    name: str
    time_s: float
    vote: str


@dataclass(frozen=True)
class ClockChangePayload:
    """A distributed agent's proposal of when an operator's ``hold`` or ``resume`` takes effect.

    Attributes:
        name: the proposing agent's vehicle name.
        command: ``hold`` or ``resume`` (:data:`FORMATION_COMMANDS`).
        time_s: when the leader's clock starts to change, on the time the agents share.
    """

    name: str
    command: str
    time_s: float


@dataclass(frozen=True)
class CommandPayload:
    """A command for the supervisor: one of :data:`COMMANDS`, optionally for one vehicle."""

    command: str
    vehicle: str | None = None


def _number(text: str) -> float:
    """A JSON number literal, bounded in length before conversion (int() of thousands of digits
    is refused by Python and quadratic before that)."""
    if len(text) > MAX_NUMBER_CHARS:
        raise _TooLong(f"number literal of {len(text)} characters (at most {MAX_NUMBER_CHARS})")
    return float(text)


def _constant(text: str) -> float:
    """NaN and ±Infinity parse (as Python's json does) so that the field check names the field."""
    return float(text)


class _TooLong(ValueError):
    """Raised inside the JSON parser by the number hooks."""


def _load(topic: str, payload: Any) -> dict[str, Any]:
    """Bounded parse of one payload: type, size, nesting and number length are checked before
    or while parsing, and anything the parser raises becomes a :class:`PayloadError`."""
    if isinstance(payload, str):
        payload = payload.encode("utf-8", "replace")
    if not isinstance(payload, (bytes, bytearray)):
        raise PayloadError(f"mqtt {topic}: payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise PayloadError(f"mqtt {topic}: payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    brackets = payload.count(b"[") + payload.count(b"{")
    if brackets > MAX_BRACKETS:
        raise PayloadError(f"mqtt {topic}: payload nests {brackets} brackets (at most {MAX_BRACKETS})")
    try:
        data = json.loads(payload, parse_int=_number, parse_float=_number, parse_constant=_constant)
    except _TooLong as error:
        raise PayloadError(f"mqtt {topic}: payload refused: {error}") from None
    except (UnicodeDecodeError, ValueError, RecursionError) as error:
        raise PayloadError(f"mqtt {topic}: payload is not JSON ({error.__class__.__name__}: {error})") from None
    if not isinstance(data, dict):
        raise PayloadError(f"mqtt {topic}: payload must be a JSON object, got {type(data).__name__}")
    return data


def _field(topic: str, data: dict[str, Any], name: str, kind: type, required: bool = True, default: Any = None) -> Any:
    if name not in data:
        if required:
            raise PayloadError(f"mqtt {topic}: field '{name}' is missing")
        return default
    value = data[name]
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise PayloadError(f"mqtt {topic}: field '{name}' must be a finite number, got {value!r}")
        return float(value)
    if not isinstance(value, kind):
        raise PayloadError(f"mqtt {topic}: field '{name}' must be {kind.__name__}, got {value!r}")
    return value


def _only_fields(topic: str, data: dict[str, Any], allowed: set[str]) -> None:
    """Refuse a payload with fields outside ``allowed``, naming them."""
    unknown = set(data) - allowed
    if unknown:
        raise PayloadError(f"mqtt {topic}: unknown field(s) {', '.join(sorted(unknown))}")


def _one_of(topic: str, data: dict[str, Any], name: str, choices: tuple[str, ...]) -> str:
    """The required string field ``name``, one of ``choices``."""
    value = _field(topic, data, name, str)
    if value not in choices:
        raise PayloadError(f"mqtt {topic}: field '{name}' must be one of {', '.join(choices)}, got {value!r}")
    return value


def _vector(topic: str, data: dict[str, Any], name: str) -> np.ndarray:
    value = data.get(name)
    if (
        not isinstance(value, list)
        or len(value) != 3
        or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value)
    ):
        raise PayloadError(f"mqtt {topic}: field '{name}' must be a list of 3 finite numbers, got {value!r}")
    return np.asarray(value, dtype=float)


def encode_state(state: VehicleStatePayload) -> bytes:
    """JSON bytes of a vehicle state."""
    return json.dumps(
        {
            "name": state.name,
            "t": round(float(state.time_s), 6),
            "p": [round(float(x), 6) for x in state.position_enu],
            "v": [round(float(x), 6) for x in state.velocity_enu],
            "yaw": round(float(state.yaw_rad), 6),
            "heading_deg": round(math.degrees(math.pi / 2 - float(state.yaw_rad)) % 360.0, 3),
            "mode": state.mode,
            "armed": bool(state.armed),
            "in_formation": bool(state.in_formation),
            **({} if state.acceleration_enu is None
               else {"a": [round(float(x), 6) for x in state.acceleration_enu]}),
            **({} if state.hops is None else {"hops": int(state.hops)}),
            **({} if state.geodetic is None else {"lat_deg": round(state.geodetic[0], 9),
                                                 "lon_deg": round(state.geodetic[1], 9),
                                                 "alt_m": round(state.geodetic[2], 3)}),
            **({} if state.battery_pct is None else {"battery_pct": round(state.battery_pct, 1)}),
            **({} if state.link_loss is None else {"link_loss": round(state.link_loss, 4)}),
        },
        separators=(",", ":"),
    ).encode()


def decode_state(topic: str, payload: bytes | bytearray | str) -> VehicleStatePayload:
    """Parse and validate a vehicle state payload received on ``topic``."""
    data = _load(topic, payload)
    return VehicleStatePayload(
        name=_field(topic, data, "name", str),
        time_s=_field(topic, data, "t", float),
        position_enu=_vector(topic, data, "p"),
        velocity_enu=_vector(topic, data, "v"),
        yaw_rad=_field(topic, data, "yaw", float, required=False, default=0.0),
        mode=_field(topic, data, "mode", str, required=False, default=""),
        armed=_field(topic, data, "armed", bool, required=False, default=False),
        in_formation=_field(topic, data, "in_formation", bool, required=False, default=True),
        acceleration_enu=_acceleration(topic, data),
        hops=_hops(topic, data),
    )


def _hops(topic: str, data: dict[str, Any]) -> int | None:
    """The optional field ``hops``: a whole number in [0, :data:`MAX_HOPS`]."""
    if "hops" not in data:
        return None
    value = data["hops"]
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
            or value != int(value) or not 0 <= value <= MAX_HOPS):
        raise PayloadError(f"mqtt {topic}: field 'hops' must be a whole number in [0, {MAX_HOPS}], got {value!r}")
    return int(value)


def _acceleration(topic: str, data: dict[str, Any]) -> np.ndarray | None:
    """The optional field ``a``: 3 finite numbers within ±:data:`MAX_STATE_ACCELERATION_MPS2`."""
    if "a" not in data:
        return None
    value = _vector(topic, data, "a")
    if np.abs(value).max() > MAX_STATE_ACCELERATION_MPS2:
        raise PayloadError(f"mqtt {topic}: field 'a' must be within ±{MAX_STATE_ACCELERATION_MPS2:g} m/s² per axis, "
                           f"got {value.tolist()!r}")
    return value


def decode_command(topic: str, payload: bytes | bytearray | str, vehicles: tuple[str, ...] | None = None) -> CommandPayload:
    """Parse and validate a command; ``vehicles`` (names in the config) checks the target."""
    data = _load(topic, payload)
    command = _one_of(topic, data, "command", COMMANDS)
    vehicle = _field(topic, data, "vehicle", str, required=False)
    if command == "leave" and vehicle is None:
        raise PayloadError(f"mqtt {topic}: command 'leave' needs field 'vehicle'")
    if command in FORMATION_COMMANDS and vehicle is not None:
        raise PayloadError(f"mqtt {topic}: command {command!r} is for the whole formation: no field 'vehicle'")
    if vehicle is not None and vehicles is not None and vehicle not in vehicles:
        raise PayloadError(f"mqtt {topic}: field 'vehicle' names no vehicle of this formation: {vehicle!r}")
    _only_fields(topic, data, {"command", "vehicle"})
    return CommandPayload(command=command, vehicle=vehicle)


def encode_ready(ready: ReadyPayload) -> bytes:
    """JSON bytes of an agent's ready announcement."""
    return json.dumps({"name": ready.name, "t": round(float(ready.time_s), 6)}, separators=(",", ":")).encode()


def decode_ready(topic: str, payload: bytes | bytearray | str) -> ReadyPayload:
    """Parse and validate an agent's ready announcement received on ``topic``."""
    data = _load(topic, payload)
    _only_fields(topic, data, {"name", "t"})
    return ReadyPayload(name=_field(topic, data, "name", str), time_s=_field(topic, data, "t", float))


def encode_clock_change(change: ClockChangePayload) -> bytes:
    """JSON bytes of an agent's hold/resume proposal."""
    return json.dumps({"name": change.name, "command": change.command, "t": round(float(change.time_s), 6)},
                      separators=(",", ":")).encode()


def decode_clock_change(topic: str, payload: bytes | bytearray | str) -> ClockChangePayload:
    """Parse and validate an agent's hold/resume proposal received on ``topic``."""
    data = _load(topic, payload)
    _only_fields(topic, data, {"name", "command", "t"})
    command = _one_of(topic, data, "command", FORMATION_COMMANDS)
    return ClockChangePayload(name=_field(topic, data, "name", str), command=command,
                              time_s=_field(topic, data, "t", float))


def encode_end(end: EndPayload) -> bytes:
    """JSON bytes of an agent's end-of-mission vote."""
    return json.dumps({"name": end.name, "vote": end.vote, "t": round(float(end.time_s), 6)},
                      separators=(",", ":")).encode()


def decode_end(topic: str, payload: bytes | bytearray | str) -> EndPayload:
    """Parse and validate an agent's end-of-mission vote received on ``topic``."""
    data = _load(topic, payload)
    _only_fields(topic, data, {"name", "vote", "t"})
    return EndPayload(name=_field(topic, data, "name", str), time_s=_field(topic, data, "t", float),
                      vote=_one_of(topic, data, "vote", END_VOTES))
