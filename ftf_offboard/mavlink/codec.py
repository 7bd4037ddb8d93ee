"""A fast MAVLink 2 codec for unsigned frames that yields pymavlink's own message objects.

pymavlink decodes a frame in about 16 µs here through its byte-by-byte parser and packs one in
about 10 µs; most of that is Python bookkeeping around two ``struct`` calls and a CRC. This
module does the same work directly, generically for every message of the dialect, from the
metadata pymavlink generates (``unpacker``, ``orders``, ``lengths``, ``crc_extra``), and
builds the very message classes pymavlink would, so callers cannot tell the difference.

It handles only the common case — one unsigned MAVLink 2 frame per datagram, of a message
the dialect defines, with a valid CRC — and answers ``None`` for anything else, which the
transport then hands to pymavlink's robust parser (signed frames, MAVLink 1, garbage, unknown
ids, several frames in one datagram). Output of :func:`pack_unsigned` is byte-identical to
pymavlink's ``pack`` (tested).
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import fastcrc
from pymavlink.dialects.v20 import common as mavlink2

_HEADER = struct.Struct("<BBBBBBBHB")
_HEADER_LEN_V2 = 10
_CHECKSUM_LEN = 2
_MARKER_V2 = mavlink2.PROTOCOL_MARKER_V2
_mcrf4xx = fastcrc.crc16.mcrf4xx
_MAVLinkHeader = mavlink2.MAVLink_header


def frame_checksum(frame_without_checksum: bytes, crc_extra: int) -> int:
    """MAVLink's X.25 (CRC-16/MCRF4XX) checksum over header-and-payload minus the magic byte,
    followed by the message's CRC_EXTRA byte."""
    crc = _mcrf4xx(frame_without_checksum[1:], 0xFFFF)
    return _mcrf4xx(bytes((crc_extra,)), crc)


@dataclass(frozen=True)
class _Layout:
    """How one message type's payload maps to a message object and back.

    A decoded message is built like pymavlink's constructor would build it — the same
    attributes, the same values — by copying a template instance's attribute dict and filling
    in the fields, which skips the constructor's per-attribute Python work.
    """

    message_class: type
    crc_extra: int
    unpacker: struct.Struct
    template: dict[str, Any]
    declared_names: tuple[str, ...]
    text_names: tuple[str, ...]
    to_arguments: Callable[[tuple[Any, ...]], Any]
    wire_values: Callable[[Any], Any]
    flat: bool
    wire_lengths: tuple[int, ...]
    wire_text: tuple[bool, ...]


def _layout_of(message_class: Any) -> _Layout:
    orders: list[int] = list(message_class.orders)
    lengths: list[int] = list(message_class.lengths)
    wire_names: list[str] = list(message_class.ordered_fieldnames)
    starts = [sum(lengths[:k]) for k in range(len(lengths))]
    is_text = ["s" in fmt for fmt in field_formats(message_class.unpacker.format)]
    flat = all(length == 1 for length in lengths)

    if flat:
        pick = operator.itemgetter(*orders)
        to_arguments: Callable[[tuple[Any, ...]], Any] = (lambda values: (pick(values),)) if len(orders) == 1 else pick
    else:

        def to_arguments(values: tuple[Any, ...]) -> list[Any]:
            arguments: list[Any] = []
            for order in orders:
                start, length = starts[order], lengths[order]
                arguments.append(values[start] if length == 1 else list(values[start : start + length]))
            return arguments

    text_names = tuple(name for name, text in zip(wire_names, is_text) if text)
    getter_names = [f"_{name}_raw" if text else name for name, text in zip(wire_names, is_text)]
    get_all = operator.attrgetter(*getter_names)
    wire_values: Callable[[Any], Any] = (lambda message: (get_all(message),)) if len(getter_names) == 1 else get_all
    zero_arguments = to_arguments(message_class.unpacker.unpack(bytes(message_class.unpacker.size)))
    template = dict(message_class(*_strip_text(list(zero_arguments), message_class, text_names)).__dict__)
    return _Layout(
        message_class=message_class,
        crc_extra=message_class.crc_extra,
        unpacker=message_class.unpacker,
        template=template,
        declared_names=tuple(message_class.fieldnames),
        text_names=text_names,
        to_arguments=to_arguments,
        wire_values=wire_values,
        flat=flat,
        wire_lengths=tuple(lengths),
        wire_text=tuple(is_text),
    )


def _strip_text(arguments: list[Any], message_class: Any, text_names: tuple[str, ...]) -> list[Any]:
    """Arguments with char[] fields cut at their first NUL, as pymavlink's decoder passes them."""
    for index, name in enumerate(message_class.fieldnames):
        if name in text_names:
            arguments[index] = arguments[index].rstrip(b"\x00")
    return arguments


def field_formats(struct_format: str) -> list[str]:
    """Split a pymavlink payload format such as ``<Iff4f16s`` into one entry per field, where an
    array counts as one field (``4f``) and so does a string (``16s``)."""
    formats: list[str] = []
    count = ""
    for char in struct_format.lstrip("<"):
        if char.isdigit():
            count += char
            continue
        formats.append(count + char)
        count = ""
    return formats


_LAYOUTS: dict[int, _Layout] = {}


def _layout_for(message_id: int) -> _Layout | None:
    layout = _LAYOUTS.get(message_id)
    if layout is None:
        message_class = mavlink2.mavlink_map.get(message_id)
        if message_class is None:
            return None
        layout = _LAYOUTS[message_id] = _layout_of(message_class)
    return layout


def valid_unsigned_id(frame: bytes) -> int | None:
    """The message id of ``frame`` if it is exactly one unsigned MAVLink 2 frame of a message
    the dialect defines, no longer than that message, with a valid checksum; else None."""
    size = len(frame)
    if size < _HEADER_LEN_V2 + _CHECKSUM_LEN or frame[0] != _MARKER_V2 or frame[2] != 0:
        return None
    payload_length = frame[1]
    if size != _HEADER_LEN_V2 + payload_length + _CHECKSUM_LEN:
        return None
    message_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    layout = _layout_for(message_id)
    if layout is None or payload_length > layout.unpacker.size:
        return None
    checksum = frame[-2] | (frame[-1] << 8)
    if frame_checksum(frame[:-_CHECKSUM_LEN], layout.crc_extra) != checksum:
        return None
    return message_id


def padded_payload(frame: bytes, size: int) -> bytes:
    """The payload of a checked frame with MAVLink 2's trimmed trailing zeros put back, ``size`` bytes."""
    payload = frame[_HEADER_LEN_V2 : _HEADER_LEN_V2 + frame[1]]
    return payload + bytes(size - len(payload)) if len(payload) < size else payload


def decode_unsigned(frame: bytes) -> Any | None:
    """Decode one unsigned MAVLink 2 frame into pymavlink's message object.

    Returns None — and the caller must fall back to pymavlink's parser — unless ``frame`` is
    exactly one unsigned MAVLink 2 frame of a known message with a valid checksum.
    """
    message_id = valid_unsigned_id(frame)
    return None if message_id is None else decode_valid_unsigned(frame, message_id)


def decode_valid_unsigned(frame: bytes, message_id: int) -> Any:
    """The message object of a frame checked as ``message_id`` (by :func:`valid_unsigned_id`,
    or by :class:`~ftf_offboard.mavlink.frame_scan.FrameScanner`)."""
    layout = _required_layout(message_id)
    payload_length = frame[1]
    checksum = frame[-2] | (frame[-1] << 8)
    payload = padded_payload(frame, layout.unpacker.size)
    attributes = layout.template.copy()
    attributes.update(zip(layout.declared_names, layout.to_arguments(layout.unpacker.unpack(payload))))
    for name in layout.text_names:
        raw = attributes[name].rstrip(b"\x00")
        attributes[f"_{name}_raw"] = raw
        attributes[name] = raw.split(b"\x00", 1)[0].decode("ascii", errors="replace")
    header = object.__new__(_MAVLinkHeader)
    header.__dict__ = {
        "mlen": payload_length,
        "seq": frame[4],
        "srcSystem": frame[5],
        "srcComponent": frame[6],
        "msgId": message_id,
        "incompat_flags": 0,
        "compat_flags": frame[3],
    }
    attributes["_signed"] = False
    attributes["_msgbuf"] = bytearray(frame)
    attributes["_payload"] = bytearray(frame[_HEADER_LEN_V2 : _HEADER_LEN_V2 + payload_length])
    attributes["_crc"] = checksum
    attributes["_header"] = header
    message = object.__new__(layout.message_class)
    message.__dict__ = attributes
    return message


def pack_unsigned(message: Any, sequence: int, source_system: int, source_component: int) -> bytes:
    """Encode a pymavlink message object as one unsigned MAVLink 2 frame.

    Byte-identical to ``message.pack(mav)`` for a ``mav`` with the same sequence and ids and no
    signing (trailing zero bytes of the payload are trimmed, as MAVLink 2 requires).
    """
    message_id = message.get_msgId()  # not ``message.id``: some messages have a field named id
    layout = _required_layout(message_id)
    values = layout.wire_values(message)
    if not layout.flat:
        flattened: list[Any] = []
        for value, length, text in zip(values, layout.wire_lengths, layout.wire_text):
            if length == 1 or text:
                flattened.append(value)
            else:
                flattened.extend(value)
        values = flattened
    return pack_wire_values(message_id, values, sequence, source_system, source_component)


def pack_wire_values(message_id: int, wire_values: Sequence[Any], sequence: int, source_system: int,
                     source_component: int) -> bytes:
    """Encode a message straight from its payload values, in wire order with arrays flattened
    (as ``message_class.unpacker`` lists them), as one unsigned MAVLink 2 frame.

    The hot send path of the supervisor: no message object is built. Byte-identical to packing
    the same message with pymavlink.
    """
    layout = _required_layout(message_id)
    payload = layout.unpacker.pack(*wire_values)
    end = len(payload)
    while end > 1 and payload[end - 1] == 0:
        end -= 1
    body = _HEADER.pack(
        _MARKER_V2, end, 0, 0, sequence, source_system, source_component, message_id & 0xFFFF, message_id >> 16
    ) + payload[:end]
    return body + frame_checksum(body, layout.crc_extra).to_bytes(2, "little")


class FramePacker:
    """Packs one message type's unsigned MAVLink 2 frames from payload values in wire order:
    header and payload in one ``struct`` call, one CRC call. Byte-identical to
    :func:`pack_wire_values` and so to pymavlink (tested); the telemetry hot path."""

    def __init__(self, message_id: int) -> None:
        layout = _required_layout(message_id)
        self.message_id = message_id
        self._struct = struct.Struct(_HEADER.format + layout.unpacker.format.lstrip("<"))
        self._payload_size = layout.unpacker.size
        self._full_size = _HEADER_LEN_V2 + layout.unpacker.size
        self._crc_extra = bytes((layout.crc_extra,))
        self._id_low, self._id_high = message_id & 0xFFFF, message_id >> 16

    def pack(self, wire_values: Sequence[Any], sequence: int, source_system: int, source_component: int) -> bytes:
        """One frame (MAVLink 2 trims the payload's trailing zero bytes, keeping at least one)."""
        body = self._struct.pack(_MARKER_V2, self._payload_size, 0, 0, sequence, source_system, source_component,
                                 self._id_low, self._id_high, *wire_values)
        end = max(len(body.rstrip(b"\x00")), _HEADER_LEN_V2 + 1)
        if end != self._full_size:
            trimmed = bytearray(body[:end])
            trimmed[1] = end - _HEADER_LEN_V2
            body = bytes(trimmed)
        return body + _mcrf4xx(body[1:] + self._crc_extra, 0xFFFF).to_bytes(2, "little")


def split_unsigned(datagram: bytes) -> list[bytes] | None:
    """The frames of a datagram made only of whole unsigned MAVLink 2 frames (PX4 packs several
    per datagram), or None for anything else (the caller falls back to pymavlink's parser)."""
    frames: list[bytes] = []
    start, size = 0, len(datagram)
    while start < size:
        if size - start < _HEADER_LEN_V2 + _CHECKSUM_LEN or datagram[start] != _MARKER_V2 or datagram[start + 2]:
            return None
        end = start + _HEADER_LEN_V2 + datagram[start + 1] + _CHECKSUM_LEN
        if end > size:
            return None
        frames.append(datagram[start:end])
        start = end
    return frames


def payload_layout(message_id: int) -> tuple[str, int]:
    """The payload's ``struct`` format in wire order (``<Iffffff`` for ATTITUDE) and the
    message's CRC_EXTRA byte; ValueError for an id the dialect does not define."""
    layout = _required_layout(message_id)
    return layout.unpacker.format, layout.crc_extra


def message_from_wire_values(message_id: int, wire_values: Sequence[Any]) -> Any:
    """The pymavlink message object whose payload is ``wire_values`` (wire order, flattened)."""
    layout = _required_layout(message_id)
    return layout.message_class(*layout.to_arguments(tuple(wire_values)))


def _required_layout(message_id: int) -> _Layout:
    layout = _layout_for(message_id)
    if layout is None:
        raise ValueError(f"message id {message_id} is not in the dialect")
    return layout
