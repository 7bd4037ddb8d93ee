"""A datagram's unsigned MAVLink 2 frames checked in one compiled pass.

Both receive paths (the supervisor's and the simulator's) take a datagram made only of whole
unsigned MAVLink 2 frames of known messages, each with a valid checksum, straight from its bytes;
anything else goes to pymavlink's parser, which classifies it. :meth:`FrameScanner.scan` answers
that question and cuts the frames for the whole datagram at once: the header checks, the
length against the message's, and the X.25 checksum with the message's CRC_EXTRA run in a numba
kernel over the datagram's bytes. It gives exactly what
:func:`~ftf_offboard.mavlink.codec.split_unsigned` followed by
:func:`~ftf_offboard.mavlink.codec.valid_unsigned_id` on every frame gives
(``tests/mavlink/test_frame_scan.py``), at a fraction of their per-frame Python: they were
≈ 1.3 µs a frame inside the running 100-vehicle grid, ≈ 7 µs of its 5-frame datagrams.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from numba import njit
from pymavlink.dialects.v20 import common as mavlink2

HEADER_BYTES = 10
CHECKSUM_BYTES = 2
_MARKER_V2 = mavlink2.PROTOCOL_MARKER_V2
_MIN_FRAME_BYTES = HEADER_BYTES + CHECKSUM_BYTES
"""The shortest frame: a header, an empty payload and the checksum."""
_ROWS = 32
"""Frames a scan holds in its reused buffer; a datagram with more is scanned again into one
sized for it (PX4 packs up to 1 400 bytes, rarely more than 30 frames)."""
TOO_MANY_FRAMES = -2
""":func:`_scan`'s answer when its buffer is too short for the datagram's frames."""


def _dialect_tables() -> tuple[np.ndarray, np.ndarray]:
    """Per message id of the dialect: its CRC_EXTRA (−1: not a message of the dialect) and its
    full payload length, bytes."""
    size = max(mavlink2.mavlink_map) + 1
    crc_extra = np.full(size, -1, np.int16)
    payload_bytes = np.zeros(size, np.int16)
    for message_id, message_class in mavlink2.mavlink_map.items():
        crc_extra[message_id] = message_class.crc_extra
        payload_bytes[message_id] = message_class.unpacker.size
    return crc_extra, payload_bytes


_CRC_EXTRA, _PAYLOAD_BYTES = _dialect_tables()


@njit(cache=True)
def _scan(data: np.ndarray, crc_extra: np.ndarray, payload_bytes: np.ndarray, rows: np.ndarray) -> int:
    """Frame k of ``data`` as ``rows[k] = (end, message id)``; the number of frames, or −1 unless
    ``data`` is whole unsigned MAVLink 2 frames of known messages, each no longer than its
    message, each with a valid checksum (:data:`TOO_MANY_FRAMES` when ``rows`` is too short)."""
    size = data.shape[0]
    count = 0
    start = 0
    while start < size:
        if size - start < HEADER_BYTES + CHECKSUM_BYTES or data[start] != _MARKER_V2 or data[start + 2] != 0:
            return -1
        length = np.int64(data[start + 1])
        end = start + HEADER_BYTES + length + CHECKSUM_BYTES
        if end > size:
            return -1
        message_id = np.int64(data[start + 7]) | (np.int64(data[start + 8]) << 8) | (np.int64(data[start + 9]) << 16)
        if message_id >= crc_extra.shape[0] or crc_extra[message_id] < 0 or length > payload_bytes[message_id]:
            return -1
        crc = 0xFFFF
        for k in range(start + 1, end - CHECKSUM_BYTES + 1):
            byte = np.int64(data[k]) if k < end - CHECKSUM_BYTES else np.int64(crc_extra[message_id])
            mixed = (byte ^ crc) & 0xFF
            mixed = (mixed ^ (mixed << 4)) & 0xFF
            crc = ((crc >> 8) ^ (mixed << 8) ^ (mixed << 3) ^ (mixed >> 4)) & 0xFFFF
        if crc != (np.int64(data[end - 2]) | (np.int64(data[end - 1]) << 8)):
            return -1
        if count == rows.shape[0]:
            return TOO_MANY_FRAMES
        rows[count, 0] = end
        rows[count, 1] = message_id
        count += 1
        start = end
    return count


@cache
def load_kernel() -> None:
    """Compile the kernel now, or load it from numba's on-disk cache (``__pycache__``), once per
    process: the first call does, and a receive path must not stall on its first datagram. A first compile
    took seconds on a fresh checkout, long enough for a vehicle's first samples to wait in its
    socket and its clock offset to be fixed 1.2 s late (the demo lost a vehicle that way)."""
    _scan(np.frombuffer(b"", np.uint8), _CRC_EXTRA, _PAYLOAD_BYTES, np.zeros((1, 2), np.int64))


class FrameScanner:
    """Checks and cuts datagrams (:meth:`scan`); one per receiving endpoint (it reuses its
    output buffer, so it is not for use from several threads)."""

    def __init__(self) -> None:
        load_kernel()
        self._rows = np.zeros((_ROWS, 2), np.int64)

    def scan(self, datagram: bytes) -> tuple[list[bytes], list[int]] | None:
        """The frames of ``datagram`` and their message ids when it is made only of whole,
        valid unsigned MAVLink 2 frames of messages the dialect defines (none longer than its
        message); None for anything else, and for an empty datagram."""
        data, rows = np.frombuffer(datagram, np.uint8), self._rows
        count = _scan(data, _CRC_EXTRA, _PAYLOAD_BYTES, rows)
        if count == TOO_MANY_FRAMES:
            rows = np.zeros((len(datagram) // _MIN_FRAME_BYTES, 2), np.int64)
            count = _scan(data, _CRC_EXTRA, _PAYLOAD_BYTES, rows)
        if count <= 0:
            return None
        if count == 1:
            return [datagram], [int(rows[0, 1])]
        frames, ids = [], []
        start = 0
        for end, message_id in rows[:count].tolist():
            frames.append(datagram[start:end])
            ids.append(message_id)
            start = end
        return frames, ids
