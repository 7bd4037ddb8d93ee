"""Telemetry scheduling: which periodic message of one link falls due when, in simulated time.

Due times are whole multiples of each message's interval (µs since boot), so a 20 ms stream
falls due exactly once in each 20 ms lockstep period; a stream (re)started falls due at once
(at the first multiple not before now): every message is sent at boot, as PX4 does. Messages of
one interval therefore fall due together, and the schedule keeps them as one group: a heap of
groups keeps the cost proportional to the distinct intervals due, not to vehicles × streams.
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
    """The periodic messages of one link and when each next falls due (simulated µs).

    Messages are held in groups of one interval and one next due time, the group's ids in
    ascending order; a heap orders the groups by (due time, interval). A message restarted
    between two due times of its interval forms a group of its own until its first due time,
    after which it joins the others. :meth:`pop_due` returns the messages in the order of their
    due times, ids ascending among equal times. The fleet's high-rate streams all run at the
    control rate, so a lockstep period usually pops one group: for 100 links, 0.6× the cost of
    one heap entry per message (the two timed in one process, interleaved, 2026-12-25;
    ``benchmarks/stream_schedule.py`` reports the cost).
    """

    def __init__(self, default_rates_hz: Mapping[int, float], now_us: int) -> None:
        self._defaults_us = {msg_id: _interval_us(hz) for msg_id, hz in default_rates_hz.items()}
        self._intervals_us: dict[int, int] = {}
        self._groups: dict[tuple[int, int], tuple[int, ...]] = {}
        self._heap: list[tuple[int, int]] = []
        for msg_id, interval in self._defaults_us.items():
            self._schedule(msg_id, interval, now_us)

    def copy(self) -> StreamSchedule:
        """An independent schedule in the same state."""
        twin = object.__new__(StreamSchedule)
        twin._defaults_us = self._defaults_us
        twin._intervals_us = dict(self._intervals_us)
        twin._groups = dict(self._groups)
        twin._heap = list(self._heap)
        return twin

    def _join(self, key: tuple[int, int], msg_ids: tuple[int, ...]) -> None:
        """Add ``msg_ids`` (ascending) to the group ``key`` = (due µs, interval µs)."""
        members = self._groups.get(key)
        if members is None:
            self._groups[key] = msg_ids
            heapq.heappush(self._heap, key)
        else:
            self._groups[key] = tuple(sorted(members + msg_ids))

    def _leave(self, msg_id: int) -> None:
        """Take ``msg_id`` out of its group (a group left empty is skipped when its time comes)."""
        for key, members in self._groups.items():
            if msg_id in members:
                rest = tuple(m for m in members if m != msg_id)
                if rest:
                    self._groups[key] = rest
                else:
                    del self._groups[key]
                return

    def _schedule(self, msg_id: int, interval_us: int, now_us: int) -> None:
        self._leave(msg_id)
        self._intervals_us[msg_id] = interval_us
        self._join((-(-now_us // interval_us) * interval_us, interval_us), (msg_id,))

    def set_interval(self, msg_id: int, interval_us: int, now_us: int) -> bool:
        """SET_MESSAGE_INTERVAL semantics: −1 stops, 0 restores the default, > 0 is the interval.

        Returns False for a message this link cannot stream.
        """
        if msg_id not in STREAMABLE_IDS:
            return False
        if interval_us < 0:
            self._leave(msg_id)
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
        """When the earliest group falls due (possibly one emptied since, which
        :meth:`pop_due` skips), or None when nothing is scheduled."""
        return self._heap[0][0] if self._heap else None

    def pop_due(self, now_us: int) -> tuple[int, ...]:
        """The messages due at or before ``now_us``, each once; their next due times are set."""
        heap = self._heap
        if not heap or heap[0][0] > now_us:
            return ()
        popped: list[tuple[int, tuple[int, ...]]] = []
        while heap and heap[0][0] <= now_us:
            key = heapq.heappop(heap)
            members = self._groups.pop(key, None)
            if members is None:
                continue
            due_us, interval = key
            next_due = due_us + interval
            if next_due <= now_us:
                next_due = (now_us // interval + 1) * interval
            self._join((next_due, interval), members)
            popped.append((due_us, members))
        if len(popped) == 1:
            return popped[0][1]
        return tuple(msg_id for _, msg_id in sorted((due_us, msg_id) for due_us, members in popped
                                                     for msg_id in members))


class SharedStreamSchedule:
    """One :class:`StreamSchedule` for the links opened with the same rates at the same time:
    the messages due at a time are popped once for all of them (:class:`LinkSchedule`).

    Sound because the simulator polls every link at each time it sends telemetry, so each link's
    own schedule would have stayed in the very state of this one. A 100-vehicle fleet popped
    its identical schedules one by one, 8 % of the simulator's time in the lockstep grid.
    """

    __slots__ = ("_due", "_popped_us", "schedule")

    def __init__(self, default_rates_hz: Mapping[int, float], now_us: int) -> None:
        self.schedule = StreamSchedule(default_rates_hz, now_us)
        self._popped_us: int | None = None
        self._due: tuple[int, ...] = ()

    def pop_due(self, now_us: int) -> tuple[int, ...]:
        """:meth:`StreamSchedule.pop_due`, once per time: a second call at ``now_us`` gives the same."""
        if now_us != self._popped_us:
            self._due = self.schedule.pop_due(now_us)
            self._popped_us = now_us
        return self._due


class LinkSchedule:
    """One link's telemetry schedule, the :class:`StreamSchedule` API over a schedule it shares
    (:class:`SharedStreamSchedule`) until it changes an interval, from which on it has its own
    copy. Each time's due messages are given once, as by a schedule of its own."""

    __slots__ = ("_own", "_polled_us", "_shared")

    def __init__(self, shared: SharedStreamSchedule) -> None:
        self._shared = shared
        self._own: StreamSchedule | None = None
        self._polled_us: int | None = None

    def pop_due(self, now_us: int) -> tuple[int, ...]:
        """The messages due at or before ``now_us``, each once (see :meth:`StreamSchedule.pop_due`)."""
        if self._own is not None:
            return self._own.pop_due(now_us)
        if now_us == self._polled_us:
            return ()
        self._polled_us = now_us
        return self._shared.pop_due(now_us)

    def next_due_us(self) -> int | None:
        """See :meth:`StreamSchedule.next_due_us`."""
        return (self._own or self._shared.schedule).next_due_us()

    def interval_us(self, msg_id: int) -> int:
        """See :meth:`StreamSchedule.interval_us`."""
        return (self._own or self._shared.schedule).interval_us(msg_id)

    def set_interval(self, msg_id: int, interval_us: int, now_us: int) -> bool:
        """See :meth:`StreamSchedule.set_interval`; this link leaves the shared schedule first."""
        if self._own is None:
            self._own = self._shared.schedule.copy()
        return self._own.set_interval(msg_id, interval_us, now_us)
