"""A datagram's streamed telemetry folded into the fleet's state arrays in one compiled pass.

:class:`~ftf_offboard.supervisor.state.FleetState` keeps each vehicle's latest samples in two
blocks, one row per vehicle: :data:`FLOAT_COLUMNS` floats (position, velocity, attitude, rates,
the last accepted position, the global position, the battery, the times of the latest position
and attitude) and :data:`INT_COLUMNS` integers (rejections by reason, landed state, messages).
:func:`fold_datagram` reads one datagram of checked unsigned MAVLink 2 frames from one vehicle
(ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, EXTENDED_SYS_STATE, SYS_STATUS; others are
only counted) straight into that vehicle's rows, with the same plausibility checks and the same
rejections as the Python fold of :meth:`FleetState.handle`, which stays the reference it is
property-tested against (``tests/supervisor/test_telemetry_fold.py``). What needs Python (a
heartbeat's mode, the origin measured from a global position, the clock, an event's text) is
left to the caller: the kernel answers whether a complete sample advanced and which rejections
were each reason's first.

Frames are read as little-endian, as MAVLink sends them, through the host's byte order:
little-endian on every platform PX4 SITL and this package run on (x86-64, AArch64).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
from numba import njit
from pymavlink.dialects.v20 import common as mavlink2

POSITION, VELOCITY, EULER, RATES, LAST_POSITION, GLOBAL_POSITION = 0, 3, 6, 9, 12, 15
"""First columns of the float block's (x, y, z) triples: NED position m, NED velocity m/s, NED
Z-Y-X Euler angles rad, FRD body rates rad/s, the last accepted NED position m (for the jump
check), and lat deg, lon deg, alt AMSL m."""
BATTERY_PCT, POSITION_TIME, ATTITUDE_TIME = 18, 19, 20
"""Float block: remaining battery % (NaN: unknown), vehicle time of the latest accepted
LOCAL_POSITION_NED and ATTITUDE, s (−inf before the first)."""
FLOAT_COLUMNS = 21
REJECTIONS, LANDED_STATE, MESSAGES = 0, 5, 6
"""Integer block: samples dropped per reason (:data:`~ftf_offboard.supervisor.state.REJECTION_REASONS`
order, five columns), MAV_LANDED_STATE, messages received."""
INT_COLUMNS = 7

NON_FINITE, OUT_OF_RANGE, TIME_BACKWARDS, TIME_JUMP, POSITION_JUMP = range(5)
"""Rejection reasons, as indices into :data:`~ftf_offboard.supervisor.state.REJECTION_REASONS`."""
KIND_ATTITUDE, KIND_LOCAL_POSITION, KIND_GLOBAL_POSITION = range(3)
"""Which message a rejection was of (:data:`REJECTED_KINDS` names them)."""
REJECTED_KINDS = ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")

SAMPLED = 1
""":func:`fold_datagram`'s answer bit: a position or attitude sample was accepted."""
FIRSTS_SHIFT = 8
"""The answer's bits from this one up count the entries written to ``firsts``."""
MAX_FIRSTS = 16
"""``firsts`` entries a fold can write: each reason's first rejection happens once per vehicle."""

_ATTITUDE = mavlink2.MAVLINK_MSG_ID_ATTITUDE
_LOCAL_POSITION_NED = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
_GLOBAL_POSITION_INT = mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
_EXTENDED_SYS_STATE = mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
_SYS_STATUS = mavlink2.MAVLINK_MSG_ID_SYS_STATUS
_SYS_STATUS_BATTERY_OFFSET = 30
"""SYS_STATUS's payload: three uint32, nine 16-bit fields, then battery_remaining (int8)."""
_PAYLOAD_SCRATCH_BYTES = 32
"""The longest payload prefix read (SYS_STATUS up to battery_remaining), rounded up, bytes."""
_HEADER_BYTES = 10
_CHECKSUM_BYTES = 2


@njit(cache=True)
def _bound_reason(a: float, b: float, c: float, bound: float) -> int:
    """NON_FINITE if any of three values is not finite, else OUT_OF_RANGE if any is beyond
    ±``bound``, else −1."""
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        return NON_FINITE
    if abs(a) > bound or abs(b) > bound or abs(c) > bound:
        return OUT_OF_RANGE
    return -1


@njit(cache=True)
def _time_reason(previous_s: float, time_s: float, max_jump_s: float) -> int:
    """Why a sample at ``time_s`` cannot follow one at ``previous_s`` (−1: it can, or it is the first)."""
    if previous_s == -math.inf:
        return -1
    if time_s < previous_s:
        return TIME_BACKWARDS
    if time_s - previous_s > max_jump_s:
        return TIME_JUMP
    return -1


@njit(cache=True)
def _sample_reason(a: float, b: float, c: float, d: float, e: float, f: float, first_bound: float,
                   second_bound: float, previous_s: float, time_s: float, max_jump_s: float) -> int:
    """Why a sample of two triples (``a, b, c`` within ±``first_bound``, ``d, e, f`` within
    ±``second_bound``) at ``time_s`` cannot follow one at ``previous_s``; −1 when it can (or is
    the first). One chain of comparisons is the common case (NaN fails every one of them); the
    reason is worked out only for a sample that fails it."""
    if (-first_bound <= a <= first_bound and -first_bound <= b <= first_bound and -first_bound <= c <= first_bound
            and -second_bound <= d <= second_bound and -second_bound <= e <= second_bound
            and -second_bound <= f <= second_bound and previous_s <= time_s <= previous_s + max_jump_s):
        return -1
    reason = _bound_reason(a, b, c, first_bound)
    if reason < 0:
        reason = _bound_reason(d, e, f, second_bound)
    if reason < 0:
        reason = _time_reason(previous_s, time_s, max_jump_s)
    return reason


@njit(cache=True)
def fold_datagram(data: np.ndarray, vehicle: int, floats: np.ndarray, ints: np.ndarray, firsts: np.ndarray,
                  limits: np.ndarray) -> int:
    """Fold the frames of ``data`` (whole, checked unsigned MAVLink 2 frames from ``vehicle``)
    into row ``vehicle`` of ``floats`` and ``ints``, in order.

    ``limits``: MAX_ANGLE_RAD, MAX_RATE_RADPS, MAX_POSITION_M, MAX_PLAUSIBLE_SPEED_MPS,
    POSITION_JUMP_SLACK_M, MAX_TIME_JUMP_S (:mod:`~ftf_offboard.supervisor.state`). A rejection
    that is its reason's first for the vehicle (and not TIME_BACKWARDS, which is never noted) is
    written to ``firsts`` as ``kind * 8 + reason``. Returns :data:`SAMPLED` when a sample was
    accepted, plus the number of ``firsts`` written shifted by :data:`FIRSTS_SHIFT`.
    """
    max_angle, max_rate, max_position, max_speed, jump_slack, max_jump_s = (
        limits[0], limits[1], limits[2], limits[3], limits[4], limits[5])
    row = floats[vehicle]
    counts = ints[vehicle]
    scratch = np.zeros(_PAYLOAD_SCRATCH_BYTES, np.uint8)
    u32 = scratch.view(np.uint32)
    i32 = scratch.view(np.int32)
    f32 = scratch.view(np.float32)
    answer = 0
    found = 0
    start = 0
    size = data.shape[0]
    while start < size:
        length = np.int64(data[start + 1])
        message_id = np.int64(data[start + 7]) | (np.int64(data[start + 8]) << 8) | (np.int64(data[start + 9]) << 16)
        payload = start + _HEADER_BYTES
        start = payload + length + _CHECKSUM_BYTES
        counts[MESSAGES] += 1
        if message_id not in (_ATTITUDE, _LOCAL_POSITION_NED, _GLOBAL_POSITION_INT, _EXTENDED_SYS_STATE, _SYS_STATUS):
            continue
        scratch[:] = 0  # MAVLink 2 trims a payload's trailing zeros
        for k in range(min(length, _PAYLOAD_SCRATCH_BYTES)):
            scratch[k] = data[payload + k]
        reason = -1
        kind = KIND_ATTITUDE
        if message_id == _ATTITUDE or message_id == _LOCAL_POSITION_NED:
            time_s = np.float64(u32[0]) / 1000.0
            a, b, c = np.float64(f32[1]), np.float64(f32[2]), np.float64(f32[3])
            d, e, f = np.float64(f32[4]), np.float64(f32[5]), np.float64(f32[6])
            if message_id == _ATTITUDE:
                previous_s = row[ATTITUDE_TIME]
                reason = _sample_reason(a, b, c, d, e, f, max_angle, max_rate, previous_s, time_s, max_jump_s)
                if reason < 0:
                    row[EULER], row[EULER + 1], row[EULER + 2] = a, b, c
                    row[RATES], row[RATES + 1], row[RATES + 2] = d, e, f
                    row[ATTITUDE_TIME] = time_s
                    answer |= SAMPLED
            else:
                kind = KIND_LOCAL_POSITION
                previous_s = row[POSITION_TIME]
                reason = _sample_reason(a, b, c, d, e, f, max_position, max_speed, previous_s, time_s, max_jump_s)
                if reason < 0 and previous_s > -math.inf:
                    step = math.sqrt((a - row[LAST_POSITION]) ** 2 + (b - row[LAST_POSITION + 1]) ** 2
                                     + (c - row[LAST_POSITION + 2]) ** 2)
                    if step > jump_slack + max_speed * (time_s - previous_s):
                        reason = POSITION_JUMP
                if reason < 0:
                    row[LAST_POSITION], row[LAST_POSITION + 1], row[LAST_POSITION + 2] = a, b, c
                    row[POSITION], row[POSITION + 1], row[POSITION + 2] = a, b, c
                    row[VELOCITY], row[VELOCITY + 1], row[VELOCITY + 2] = d, e, f
                    row[POSITION_TIME] = time_s
                    answer |= SAMPLED
        elif message_id == _GLOBAL_POSITION_INT:
            kind = KIND_GLOBAL_POSITION
            lat_e7, lon_e7, alt_mm = np.int64(i32[1]), np.int64(i32[2]), np.int64(i32[3])
            if abs(lat_e7) > 90 * 1e7 or abs(lon_e7) > 180 * 1e7:
                reason = OUT_OF_RANGE
            else:
                row[GLOBAL_POSITION] = lat_e7 / 1e7
                row[GLOBAL_POSITION + 1] = lon_e7 / 1e7
                row[GLOBAL_POSITION + 2] = alt_mm / 1000.0
        elif message_id == _EXTENDED_SYS_STATE:
            counts[LANDED_STATE] = scratch[1]
        else:
            remaining = np.int64(scratch[_SYS_STATUS_BATTERY_OFFSET])
            if remaining >= 128:
                remaining -= 256
            row[BATTERY_PCT] = np.float64(remaining) if 0 <= remaining <= 100 else np.nan
        if reason >= 0:
            counts[REJECTIONS + reason] += 1
            if counts[REJECTIONS + reason] == 1 and reason != TIME_BACKWARDS and found < firsts.shape[0]:
                firsts[found] = kind * 8 + reason
                found += 1
    return answer | (found << FIRSTS_SHIFT)


@cache
def load_kernel() -> None:
    """Compile :func:`fold_datagram` now, or load it from numba's cache, once per process
    (before any socket opens: a first compile must not leave samples waiting in a socket)."""
    fold_datagram(np.zeros(0, np.uint8), 0, np.zeros((1, FLOAT_COLUMNS)), np.zeros((1, INT_COLUMNS), np.int64),
                  np.zeros(MAX_FIRSTS, np.int64), np.zeros(6))
