"""MQTT payloads and topics: round trips and one-line errors naming topic and field."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ftf_offboard.bus import PayloadError, Topics, VehicleStatePayload, decode_command, decode_state, encode_state
from ftf_offboard.bus.bridge import BrokerAddress, parse_broker_url
from ftf_offboard.bus.payloads import EndPayload, ReadyPayload, decode_end, decode_ready, encode_end, encode_ready


def test_state_round_trip() -> None:
    state = VehicleStatePayload("a", 1.25, np.array([1.0, -2.0, 3.5]), np.array([0.1, 0.0, -0.2]), 0.3, "OFFBOARD", True, False)
    back = decode_state("t", encode_state(state))
    assert back.name == "a" and back.time_s == 1.25 and back.mode == "OFFBOARD" and back.armed and not back.in_formation
    np.testing.assert_allclose(back.position_enu, state.position_enu)
    np.testing.assert_allclose(back.velocity_enu, state.velocity_enu)


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        (b"\xff\xfe", "payload is not JSON"),
        (b"[1, 2]", "must be a JSON object"),
        (b'{"t": 1, "p": [0,0,0], "v": [0,0,0]}', "field 'name' is missing"),
        (b'{"name": "a", "t": 1, "p": [0,0], "v": [0,0,0]}', "field 'p' must be a list of 3 finite numbers"),
        (b'{"name": "a", "t": NaN, "p": [0,0,0], "v": [0,0,0]}', "field 't' must be a finite number"),
        (b'{"name": "a", "t": 1, "p": [0,0,0], "v": [0,"x",0]}', "field 'v' must be a list of 3 finite numbers"),
    ],
)
def test_bad_state_payloads(payload: bytes, message: str) -> None:
    with pytest.raises(PayloadError, match=message) as info:
        decode_state("ftf/x/vehicles/a/state", payload)
    assert str(info.value).startswith("mqtt ftf/x/vehicles/a/state: ") and "\n" not in str(info.value)


def test_commands_validate_against_the_formation() -> None:
    assert decode_command("c", b'{"command": "land"}', ("a", "b")).vehicle is None
    assert decode_command("c", b'{"command": "leave", "vehicle": "b"}', ("a", "b")).vehicle == "b"
    for payload, message in [
        (b'{"command": "flip"}', "must be one of land, leave"),
        (b'{"command": "leave"}', "needs field 'vehicle'"),
        (b'{"command": "land", "vehicle": "z"}', "names no vehicle"),
        (b'{"command": "land", "speed": 3}', "unknown field"),
        (b'{"command": 3}', "field 'command' must be str"),
    ]:
        with pytest.raises(PayloadError, match=message):
            decode_command("c", payload, ("a", "b"))


def test_topics() -> None:
    topics = Topics("lab")
    assert topics.state("a") == "ftf/lab/vehicles/a/state"
    assert topics.vehicle_of_state_topic("ftf/lab/vehicles/a/state") == "a"
    assert topics.vehicle_of_state_topic("ftf/other/vehicles/a/state") is None
    with pytest.raises(ValueError, match="fleet name"):
        Topics("a/b")


def test_broker_urls() -> None:
    assert parse_broker_url("mqtt://127.0.0.1:1884") == BrokerAddress("127.0.0.1", 1884)
    assert parse_broker_url("mqtt://broker") == BrokerAddress("broker", 1883)
    with pytest.raises(ValueError, match="expected mqtt://HOST"):
        parse_broker_url("tcp://x:1")


def test_ready_announcements_round_trip_and_validate() -> None:
    topics = Topics("lab")
    topic = topics.ready("b")
    assert topic == "ftf/lab/agents/b/ready" and topics.agent_of_ready_topic(topic) == "b"
    assert topics.agent_of_ready_topic(topics.state("b")) is None
    assert decode_ready(topic, encode_ready(ReadyPayload("b", 12.06))) == ReadyPayload("b", 12.06)
    with pytest.raises(PayloadError, match=r"^mqtt ftf/lab/agents/b/ready: field 't' must be a finite number"):
        decode_ready(topic, b'{"name": "b", "t": "soon"}')
    with pytest.raises(PayloadError, match=r"unknown field\(s\) extra"):
        decode_ready(topic, b'{"name": "b", "t": 1, "extra": 0}')


def test_end_votes_round_trip_and_validate() -> None:
    topics = Topics("lab")
    topic = topics.end("b")
    assert topic == "ftf/lab/agents/b/end" and topics.vehicle_of_end_topic(topic) == "b"
    assert topics.vehicle_of_end_topic(topics.ready("b")) is None and topics.agent_of_ready_topic(topic) is None
    for vote in ("moving", "at_rest", "out", "landing"):
        assert decode_end(topic, encode_end(EndPayload("b", 40.25, vote))) == EndPayload("b", 40.25, vote)
    with pytest.raises(PayloadError, match=r"^mqtt ftf/lab/agents/b/end: field 'vote' must be one of moving, at_rest, "
                                           r"out, landing, got 'done'$"):
        decode_end(topic, b'{"name": "b", "t": 1, "vote": "done"}')
    with pytest.raises(PayloadError, match=r"field 'vote' is missing"):
        decode_end(topic, b'{"name": "b", "t": 1}')
    with pytest.raises(PayloadError, match=r"field 't' must be a finite number"):
        decode_end(topic, b'{"name": "b", "t": NaN, "vote": "out"}')
    with pytest.raises(PayloadError, match=r"unknown field\(s\) extra"):
        decode_end(topic, b'{"name": "b", "t": 1, "vote": "out", "extra": 0}')


HOSTILE = [
    (b"[" * 60000, "exceeds 4096"),
    (b"[" * 4000, "nests 4000 brackets"),
    (b"{" * 17 + b"}" * 17, "nests 17 brackets"),
    (b'{"command": ' + b"9" * 5000 + b"}", "exceeds 4096"),
    (b'{"command": ' + b"9" * 400 + b"}", "number literal of 400 characters"),
    (b'{"command": 1e999}', "field 'command' must be str"),
    (b"x" * 70000, "exceeds 4096"),
    (b'{"command": "land", "vehicle": ["a"]}', "field 'vehicle' must be str"),
    (b'{"command": {"a": 1}}', "field 'command' must be str"),
    (b"\"" * 3, "payload is not JSON"),
    (12345, "payload must be bytes, got int"),
    (None, "payload must be bytes, got NoneType"),
]


@pytest.mark.parametrize(("payload", "message"), HOSTILE, ids=[str(k) for k in range(len(HOSTILE))])
def test_hostile_payloads_are_one_line_payload_errors(payload: object, message: str) -> None:
    """Bounded before parsing: size, nesting, number length, type; never a RecursionError or
    ValueError escaping the decoder (they once killed the supervisor's command reader)."""
    for decode in (lambda p: decode_command("c", p, ("a",)), lambda p: decode_state("c", p), lambda p: decode_ready("c", p),
                   lambda p: decode_end("c", p)):
        with pytest.raises(PayloadError) as info:
            decode(payload)
        assert "\n" not in str(info.value) and str(info.value).startswith("mqtt c: ")
    with pytest.raises(PayloadError, match=message):
        decode_command("c", payload, ("a",))  # type: ignore[arg-type]


def test_huge_numbers_in_a_state_are_refused() -> None:
    with pytest.raises(PayloadError, match="field 't' must be a finite number"):
        decode_state("s", b'{"name": "a", "t": 1e999, "p": [0,0,0], "v": [0,0,0]}')


def test_an_agents_state_carries_its_modelled_acceleration_within_two_g() -> None:
    state = VehicleStatePayload("uav2", 3.5, np.array([1.0, 2.0, 3.0]), np.zeros(3),
                                acceleration_enu=np.array([0.25, -1.5, 0.0]))
    decoded = decode_state("t", encode_state(state))
    assert decoded.acceleration_enu is not None
    np.testing.assert_array_equal(decoded.acceleration_enu, [0.25, -1.5, 0.0])
    assert decode_state("t", b'{"name":"u","t":1,"p":[0,0,0],"v":[0,0,0]}').acceleration_enu is None
    with pytest.raises(PayloadError, match=r"field 'a' must be within ±19.6133 m/s²"):
        decode_state("t", b'{"name":"u","t":1,"p":[0,0,0],"v":[0,0,0],"a":[0,25,0]}')
    with pytest.raises(PayloadError, match="field 'a' must be a list of 3 finite numbers"):
        decode_state("t", b'{"name":"u","t":1,"p":[0,0,0],"v":[0,0,0],"a":[0,0]}')


def test_a_state_carries_the_compass_heading_geodetic_position_battery_and_link_loss() -> None:
    state = VehicleStatePayload("a", 1.0, np.zeros(3), np.zeros(3), yaw_rad=0.0, geodetic=(47.4, 8.5, 490.25),
                                battery_pct=87.0, link_loss=0.02)
    data = json.loads(encode_state(state))
    assert data["heading_deg"] == 90.0  # ENU yaw 0 faces East
    assert (data["lat_deg"], data["lon_deg"], data["alt_m"]) == (47.4, 8.5, 490.25)
    assert data["battery_pct"] == 87.0 and data["link_loss"] == 0.02
    north = json.loads(encode_state(VehicleStatePayload("a", 1.0, np.zeros(3), np.zeros(3), yaw_rad=math.pi / 2)))
    assert north["heading_deg"] == 0.0 and "lat_deg" not in north and "battery_pct" not in north
    assert decode_state("t", encode_state(state)).name == "a"  # old readers ignore the new fields


def test_hold_resume_and_rtl_commands() -> None:
    names = ("a", "b")
    for command in ("hold", "resume", "rtl"):
        assert decode_command("c", f'{{"command": "{command}"}}'.encode(), names).command == command
    assert decode_command("c", b'{"command": "rtl", "vehicle": "b"}', names).vehicle == "b"
    with pytest.raises(PayloadError, match="'hold' is for the whole formation"):
        decode_command("c", b'{"command": "hold", "vehicle": "a"}', names)


def test_an_agents_state_carries_its_hop_count_to_a_pin_as_a_whole_number() -> None:
    state = VehicleStatePayload("uav2", 3.5, np.zeros(3), np.zeros(3), hops=2)
    assert decode_state("t", encode_state(state)).hops == 2
    assert decode_state("t", b'{"name":"u","t":1,"p":[0,0,0],"v":[0,0,0]}').hops is None
    for bad in ("-1", "1.5", "true", '"2"', "100001"):
        with pytest.raises(PayloadError, match=r"^mqtt t: field 'hops' must be a whole number in \[0, 100000\], got "):
            decode_state("t", b'{"name":"u","t":1,"p":[0,0,0],"v":[0,0,0],"hops":' + bad.encode() + b"}")
