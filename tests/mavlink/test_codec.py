"""The fast codec against pymavlink itself, over every message of the dialect."""

from __future__ import annotations

import asyncio
import random
import struct
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from ftf_offboard.mavlink.codec import decode_unsigned, message_from_wire_values, pack_unsigned, pack_wire_values
from ftf_offboard.mavlink.transport import MavlinkEndpoint, new_codec

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1), "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1), "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1), "int64_t": (-(2**63), 2**63 - 1),
    "uint8_t_mavlink_version": (0, 255),
}
MESSAGE_CLASSES = sorted(mavlink2.mavlink_map.values(), key=lambda c: c.id)


def _value(kind: str, rng: random.Random, zero: bool) -> Any:
    if kind == "char":
        return ""
    if kind in ("float", "double"):
        return 0.0 if zero else struct.unpack("<f", struct.pack("<f", rng.uniform(-1e4, 1e4)))[0]
    low, high = _INT_RANGES[kind]
    return 0 if zero else rng.randint(low, high)


def _message(cls: Any, rng: random.Random, zero_fraction: float) -> Any:
    arguments = []
    # fieldtypes follow declaration order, array_lengths wire order: ``orders`` maps one to the other.
    for index, kind in enumerate(cls.fieldtypes):
        length = cls.array_lengths[cls.orders[index]]
        zero = rng.random() < zero_fraction
        if kind == "char":
            text_length = 0 if zero else rng.randint(0, max(length, 1))
            arguments.append(bytes(rng.choice(b"abcXYZ_0") for _ in range(text_length)))
        elif length:
            arguments.append([_value(kind, rng, rng.random() < zero_fraction) for _ in range(length)])
        else:
            arguments.append(_value(kind, rng, zero))
    return cls(*arguments)


def _same_fields(fast: Any, reference: Any) -> None:
    """Same class, same attributes with the same values (pymavlink's own ``_payload`` slices a
    MAVLink 2 frame from byte 6, a known quirk, so it is not compared), same header."""
    assert type(fast) is type(reference)
    assert fast.__dict__.keys() == reference.__dict__.keys()
    for name, value in reference.__dict__.items():
        if name not in ("_payload", "_header"):
            assert fast.__dict__[name] == value, name
    assert fast._header.__dict__ == reference._header.__dict__


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.0, 0.5, 1.0]), st.integers(0, 255))
def test_pack_is_byte_identical_and_decode_gives_pymavlink_objects(seed: int, zero_fraction: float, sequence: int) -> None:
    rng = random.Random(seed)
    reference = new_codec(42, 7)
    decoder = new_codec(1, 1)
    for cls in MESSAGE_CLASSES:
        message = _message(cls, rng, zero_fraction)
        reference.seq = sequence
        expected = bytes(message.pack(reference))
        assert pack_unsigned(message, sequence, 42, 7) == expected, cls.msgname
        fast = decode_unsigned(expected)
        assert fast is not None, cls.msgname
        _same_fields(fast, decoder.decode(bytearray(expected)))
        assert bytes(fast.get_msgbuf()) == expected


def test_anything_unusual_is_left_to_pymavlink() -> None:
    codec = new_codec(1, 1)
    frame = bytes(codec.heartbeat_encode(2, 12, 81, 0, 3).pack(codec))
    corrupted = bytearray(frame)
    corrupted[-1] ^= 0x01
    signed_codec = new_codec(1, 1, signing_key=bytes(32))
    signed = bytes(signed_codec.heartbeat_encode(2, 12, 81, 0, 3).pack(signed_codec))
    unknown = bytearray(frame)
    unknown[7:10] = (60000).to_bytes(3, "little")
    for datagram in (bytes(corrupted), signed, bytes(unknown), frame + frame, frame[:-1], b"", b"\xfe" + frame[1:]):
        assert decode_unsigned(datagram) is None
    assert decode_unsigned(frame).custom_mode == 0  # type: ignore[union-attr]


def test_unknown_message_object_cannot_be_packed() -> None:
    class Fake:
        def get_msgId(self) -> int:  # noqa: N802 - pymavlink's name
            return 60000

    with pytest.raises(ValueError, match="not in the dialect"):
        pack_unsigned(Fake(), 0, 1, 1)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 255))
def test_packing_from_wire_values_equals_packing_the_message(seed: int, sequence: int) -> None:
    """Every message of the dialect: its unpacked payload, packed again from the values alone,
    is the same frame, and message_from_wire_values rebuilds the same message."""
    rng = random.Random(seed)
    reference = new_codec(9, 1)
    for cls in MESSAGE_CLASSES:
        message = _message(cls, rng, 0.3)
        reference.seq = sequence
        expected = bytes(message.pack(reference))
        values = cls.unpacker.unpack(bytes(message._payload) + bytes(cls.unpacker.size - len(message._payload)))
        assert pack_wire_values(cls.id, values, sequence, 9, 1) == expected, cls.msgname
        rebuilt = message_from_wire_values(cls.id, values)
        reference.seq = sequence
        assert bytes(rebuilt.pack(reference)) == expected, cls.msgname


def test_endpoint_packs_wire_values_signed_or_not() -> None:
    values = (1234, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.55, 1, 1, 7)
    signed_codec = new_codec(255, 190, signing_key=bytes(range(32)))

    async def scenario() -> None:
        for key in (None, bytes(range(32))):
            endpoint = await MavlinkEndpoint.open(source_system=255, source_component=190,
                                                  on_message=lambda m, a: None, signing_key=key)
            frame = endpoint.pack_wire_values(mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, values)
            decoded = (signed_codec if key else new_codec(1, 1)).decode(bytearray(frame))
            assert (decoded.thrust, decoded.type_mask, decoded.q) == (pytest.approx(0.55), 7, [1.0, 0.0, 0.0, 0.0])
            assert bool(frame[2] & mavlink2.MAVLINK_IFLAG_SIGNED) == (key is not None)
            endpoint.close()

    asyncio.run(scenario())
