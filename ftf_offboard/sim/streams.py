"""Telemetry scheduling: which periodic message of one link falls due when, in simulated time.

Due times are whole multiples of each message's interval (µs since boot), so a 20 ms stream
falls due exactly once in each 20 ms lockstep period; a stream (re)started falls due at once
(at the first multiple not before now): every message is sent at boot, as PX4 does. A heap keeps the cost proportional to the
messages sent, not to vehicles × streams.
"""

from __future__ import annotations

import heapq
from collections.abc import Mapping

from pymavlink.dialects.v20 import common as mavlink

MIN_INTERVAL_US = 1_000
"""No stream runs faster than 1 kHz."""
MAX_INTERVAL_US = 2**31 - 1
"""The longest interval MESSAGE_INTERVAL (int32 µs) can report, about 36 minutes."""

ONBOARD_RATES_HZ: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 10.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 10.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}
"""PX4's default rates on the API ("onboard") link, as measured on PX4 v1.16 SITL (§15 of the
reference), for the messages this vehicle produces."""

GCS_RATES_HZ: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 15.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 2.0,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 1.5,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 1.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}
"""PX4's default rates on the ground-station ("normal") link."""

STREAMABLE_IDS = frozenset(ONBOARD_RATES_HZ)
"""Messages SET_MESSAGE_INTERVAL can start, change or stop."""


def _interval_us(rate_hz: float) -> int:
    return max(MIN_INTERVAL_US, round(1_000_000 / rate_hz))


class StreamSchedule:
    """The periodic messages of one link and when each next falls due (simulated µs)."""

    def __init__(self, default_rates_hz: Mapping[int, float], now_us: int) -> None:
        self._defaults_us = {msg_id: _interval_us(hz) for msg_id, hz in default_rates_hz.items()}
        self._intervals_us: dict[int, int] = {}
        self._generation: dict[int, int] = {}
        self._heap: list[tuple[int, int, int]] = []
        for msg_id, interval in self._defaults_us.items():
            self._schedule(msg_id, interval, now_us)

    def _schedule(self, msg_id: int, interval_us: int, now_us: int) -> None:
        generation = self._generation.get(msg_id, 0) + 1
        self._generation[msg_id] = generation
        self._intervals_us[msg_id] = interval_us
        first_due = -(-now_us // interval_us) * interval_us
        heapq.heappush(self._heap, (first_due, msg_id, generation))

    def set_interval(self, msg_id: int, interval_us: int, now_us: int) -> bool:
        """SET_MESSAGE_INTERVAL semantics: −1 stops, 0 restores the default, > 0 is the interval.

        Returns False for a message this link cannot stream.
        """
        if msg_id not in STREAMABLE_IDS:
            return False
        if interval_us < 0:
            self._generation[msg_id] = self._generation.get(msg_id, 0) + 1
            self._intervals_us.pop(msg_id, None)
            return True
        if interval_us == 0:
            interval_us = self._defaults_us.get(msg_id, _interval_us(ONBOARD_RATES_HZ[msg_id]))
        self._schedule(msg_id, min(max(MIN_INTERVAL_US, interval_us), MAX_INTERVAL_US), now_us)
        return True

    def interval_us(self, msg_id: int) -> int:
        """The current interval of ``msg_id`` in µs; 0 when it is not streamed (MESSAGE_INTERVAL)."""
        return self._intervals_us.get(msg_id, 0)

    def next_due_us(self) -> int | None:
        """When the earliest message falls due, or None when nothing is scheduled."""
        return self._heap[0][0] if self._heap else None

    def pop_due(self, now_us: int) -> list[int]:
        """The messages due at or before ``now_us``, each once; their next due times are set."""
        due: list[int] = []
        heap = self._heap
        while heap and heap[0][0] <= now_us:
            due_us, msg_id, generation = heapq.heappop(heap)
            if self._generation.get(msg_id) != generation or msg_id not in self._intervals_us:
                continue
            interval = self._intervals_us[msg_id]
            next_due = due_us + interval
            if next_due <= now_us:
                next_due = (now_us // interval + 1) * interval
            heapq.heappush(heap, (next_due, msg_id, generation))
            due.append(msg_id)
        return due
