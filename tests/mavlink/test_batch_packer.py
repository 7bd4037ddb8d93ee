"""Frames packed for many senders at once (:mod:`ftf_offboard.mavlink.batch_packer`) are byte for
byte the frames packed one at a time, for every payload field type, MAVLink 2's trailing-zero
trimming and odd float values included."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.mavlink.batch_packer import BatchFramePacker
from ftf_offboard.mavlink.codec import FramePacker, pack_wire_values

MESSAGES = (
    mavlink.MAVLINK_MSG_ID_ATTITUDE,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
    mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
)
"""Between them: every integer width signed and unsigned, float, a float array, a string."""


def _random_columns(packer: BatchFramePacker, rng: np.random.Generator, count: int) -> list[np.ndarray]:
    columns = []
    for name in packer._payload_names:
        kind = packer._dtype[name]
        if kind.kind == "f":
            column = rng.normal(scale=100.0, size=count)
            column[rng.random(count) < 0.3] = 0.0
            column[rng.random(count) < 0.05] = np.nan
            column[rng.random(count) < 0.05] = -np.inf
        elif kind.kind == "S":
            column = np.array([[b"", b"Takeoff detected", b"x" * kind.itemsize][k % 3] for k in range(count)], kind)
        else:
            info = np.iinfo(kind)
            column = rng.integers(info.min, info.max, count, endpoint=True, dtype=kind.newbyteorder("="))
            column[rng.random(count) < 0.3] = 0
        columns.append(column)
    return columns


def _one_by_one(message_id: int, columns: list[np.ndarray], sequences: np.ndarray, system_ids: np.ndarray,
                component_ids: np.ndarray) -> list[bytes]:
    packer = FramePacker(message_id)
    frames = []
    for row in range(len(sequences)):
        values: list[Any] = [column[row].item() for column in columns]
        frames.append(packer.pack(values, int(sequences[row]), int(system_ids[row]), int(component_ids[row])))
    return frames


@pytest.mark.parametrize("message_id", MESSAGES)
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_batch_frames_are_the_one_by_one_frames(message_id: int) -> None:
    rng = np.random.default_rng(message_id)
    packer = BatchFramePacker(message_id)
    for count in (1, 2, 37, 300):
        columns = _random_columns(packer, rng, count)
        sequences = rng.integers(0, 256, count)
        system_ids = rng.integers(1, 256, count)
        component_ids = rng.integers(0, 256, count)
        assert packer.pack(columns, sequences, system_ids, component_ids) == _one_by_one(
            message_id, columns, sequences, system_ids, component_ids)


def test_an_all_zero_payload_keeps_one_byte_and_scalars_broadcast() -> None:
    packer = BatchFramePacker(mavlink.MAVLINK_MSG_ID_ATTITUDE)
    frames = packer.pack([0, 0.0, 0.0, 0.0, 0.0, 0.0, np.zeros(3)], [0, 1, 255], [1, 2, 3], 1)
    assert frames == [pack_wire_values(mavlink.MAVLINK_MSG_ID_ATTITUDE, (0,) * 7, seq, system, 1)
                      for seq, system in ((0, 1), (1, 2), (255, 3))]
    assert {frame[1] for frame in frames} == {1} and {len(frame) for frame in frames} == {13}


def test_a_wrong_number_of_columns_is_refused_and_no_senders_pack_nothing() -> None:
    packer = BatchFramePacker(mavlink.MAVLINK_MSG_ID_ATTITUDE)
    with pytest.raises(ValueError, match="takes 7 payload values, not 6"):
        packer.pack([0.0] * 6, [0], [1], 1)
    assert packer.pack([np.zeros(0)] * 7, [], [], 1) == []
    with pytest.raises(ValueError, match="not in the dialect"):
        BatchFramePacker(60_000)
