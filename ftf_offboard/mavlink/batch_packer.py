"""One message type's unsigned MAVLink 2 frames for many systems at once.

A simulated fleet sends the same high-rate messages from every vehicle in each period: ATTITUDE
and LOCAL_POSITION_NED from a thousand vehicles are two thousand frames of one layout each.
:class:`BatchFramePacker` writes them as rows of one numpy structured array (header and payload
fields filled column by column, the values converted as ``struct`` converts them) and a compiled
kernel (numba) trims each row's trailing zero bytes as MAVLink 2 does and appends its X.25
checksum. The frames are byte for byte those of :class:`~ftf_offboard.mavlink.codec.FramePacker`
and so of pymavlink (``tests/test_batch_packer.py``), at a fraction of the per-frame cost.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numba import njit
from pymavlink.dialects.v20 import common as mavlink2

from ftf_offboard.mavlink.codec import field_formats, payload_layout

HEADER_BYTES = 10
"""A MAVLink 2 header: magic, length, incompat and compat flags, sequence, system, component,
three bytes of message id."""
CHECKSUM_BYTES = 2

_HEADER_FIELDS = [("magic", "u1"), ("length", "u1"), ("incompat_flags", "u1"), ("compat_flags", "u1"),
                  ("sequence", "u1"), ("system_id", "u1"), ("component_id", "u1"), ("id_low", "<u2"),
                  ("id_high", "u1")]
_NUMPY_TYPES = {"B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4", "Q": "<u8",
                "q": "<i8", "f": "<f4", "d": "<f8", "c": "S1"}


def _payload_fields(struct_format: str) -> list[tuple[str, str]]:
    """One numpy field per ``struct`` argument of a payload format: ``4f`` is four float fields,
    ``16s`` one 16-byte string field."""
    fields: list[tuple[str, str]] = []
    for field_format in field_formats(struct_format):
        kind, repeat = field_format[-1], int(field_format[:-1] or 1)
        if kind == "s":
            fields.append((f"p{len(fields)}", f"S{repeat}"))
        else:
            first = len(fields)
            fields.extend((f"p{first + k}", _NUMPY_TYPES[kind]) for k in range(repeat))
    return fields


@njit(cache=True)
def _finish_frames(rows: np.ndarray, crc_extra: int, out: np.ndarray, ends: np.ndarray) -> None:
    """Trim each row (header + full payload) to MAVLink 2's length (trailing zero payload bytes
    dropped, at least one kept), set its length byte, and copy it with its X.25 (MCRF4XX)
    checksum over bytes 1.. and ``crc_extra`` into ``out``, back to back; ``ends[r]`` is where
    frame r ends in ``out``."""
    position = 0
    row_count, full_size = rows.shape
    for row in range(row_count):
        end = full_size
        while end > HEADER_BYTES + 1 and rows[row, end - 1] == 0:
            end -= 1
        rows[row, 1] = end - HEADER_BYTES
        crc = 0xFFFF
        for k in range(1, end + 1):
            byte = rows[row, k] if k < end else crc_extra
            mixed = (byte ^ crc) & 0xFF
            mixed = (mixed ^ (mixed << 4)) & 0xFF
            crc = ((crc >> 8) ^ (mixed << 8) ^ (mixed << 3) ^ (mixed >> 4)) & 0xFFFF
        out[position : position + end] = rows[row, :end]
        out[position + end] = crc & 0xFF
        out[position + end + 1] = crc >> 8
        position += end + CHECKSUM_BYTES
        ends[row] = position


class BatchFramePacker:
    """Packs one message type's unsigned MAVLink 2 frames for many senders in one call."""

    def __init__(self, message_id: int) -> None:
        struct_format, crc_extra = payload_layout(message_id)
        payload = _payload_fields(struct_format)
        self.message_id = message_id
        self.field_count = len(payload)
        """How many payload values (``struct`` arguments, wire order) :meth:`pack` takes."""
        self._payload_names = [name for name, _ in payload]
        self._dtype = np.dtype(_HEADER_FIELDS + payload)
        self._crc_extra = crc_extra
        self._payload_size = self._dtype.itemsize - HEADER_BYTES

    def pack(self, wire_columns: Sequence[Any], sequences: Sequence[int] | np.ndarray,
             system_ids: Sequence[int] | np.ndarray, component_ids: int | Sequence[int] | np.ndarray) -> list[bytes]:
        """Frame r carries payload values ``wire_columns[k][r]`` (each column an array over the
        frames or one value for all), sequence ``sequences[r]``, system ``system_ids[r]`` and
        component ``component_ids[r]`` (or one component for all)."""
        if len(wire_columns) != self.field_count:
            raise ValueError(f"message {self.message_id} takes {self.field_count} payload values, "
                             f"not {len(wire_columns)}")
        count = len(sequences)
        if count == 0:
            return []
        rows = np.empty(count, self._dtype)
        rows["magic"] = mavlink2.PROTOCOL_MARKER_V2
        rows["length"] = self._payload_size
        rows["incompat_flags"] = 0
        rows["compat_flags"] = 0
        rows["sequence"] = sequences
        rows["system_id"] = system_ids
        rows["component_id"] = component_ids
        rows["id_low"] = self.message_id & 0xFFFF
        rows["id_high"] = self.message_id >> 16
        for name, column in zip(self._payload_names, wire_columns):
            rows[name] = column
        out = np.empty(count * (self._dtype.itemsize + CHECKSUM_BYTES), np.uint8)
        ends = np.empty(count, np.int64)
        _finish_frames(rows.view(np.uint8).reshape(count, self._dtype.itemsize), self._crc_extra, out, ends)
        stops = ends.tolist()
        data = out[: stops[-1]].tobytes()
        return [data[start:stop] for start, stop in zip([0, *stops[:-1]], stops)]
