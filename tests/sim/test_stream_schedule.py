"""The stream schedule's grouped heap against a plain model of its rule (one heap entry per
message): the same messages due, in the same order, after any sequence of SET_MESSAGE_INTERVAL
requests and polls; and links sharing one schedule against links with their own."""

from __future__ import annotations

import heapq

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.sim.streams import (
    MAX_INTERVAL_US,
    MIN_INTERVAL_US,
    ONBOARD_RATES_HZ,
    LinkSchedule,
    SharedStreamSchedule,
    StreamSchedule,
)


class _PerMessageSchedule:
    """The rule, written plainly: each message its own heap entry (due µs, id, generation);
    restarting a message makes its older entries stale."""

    def __init__(self, rates_hz: dict[int, float], now_us: int) -> None:
        self.defaults = {m: max(MIN_INTERVAL_US, round(1_000_000 / hz)) for m, hz in rates_hz.items()}
        self.intervals: dict[int, int] = {}
        self.generation: dict[int, int] = {}
        self.heap: list[tuple[int, int, int]] = []
        for msg_id, interval in self.defaults.items():
            self.schedule(msg_id, interval, now_us)

    def schedule(self, msg_id: int, interval: int, now_us: int) -> None:
        self.generation[msg_id] = self.generation.get(msg_id, 0) + 1
        self.intervals[msg_id] = interval
        heapq.heappush(self.heap, (-(-now_us // interval) * interval, msg_id, self.generation[msg_id]))

    def set_interval(self, msg_id: int, interval: int, now_us: int) -> None:
        if interval < 0:
            self.generation[msg_id] = self.generation.get(msg_id, 0) + 1
            self.intervals.pop(msg_id, None)
            return
        if interval == 0:
            interval = self.defaults[msg_id]
        self.schedule(msg_id, min(max(MIN_INTERVAL_US, interval), MAX_INTERVAL_US), now_us)

    def pop_due(self, now_us: int) -> list[int]:
        due = []
        while self.heap and self.heap[0][0] <= now_us:
            due_us, msg_id, generation = heapq.heappop(self.heap)
            if self.generation.get(msg_id) != generation or msg_id not in self.intervals:
                continue
            interval = self.intervals[msg_id]
            next_due = due_us + interval
            if next_due <= now_us:
                next_due = (now_us // interval + 1) * interval
            heapq.heappush(self.heap, (next_due, msg_id, generation))
            due.append(msg_id)
        return due


_IDS = sorted(ONBOARD_RATES_HZ)
_INTERVALS_US = st.sampled_from([-1, 0, 500, 1_000, 3_333, 10_000, 20_000, 33_333, 100_000, 1_000_000])
_STEP = st.one_of(
    st.tuples(st.just("poll"), st.integers(0, 60_000)),
    st.tuples(st.just("set"), st.sampled_from(_IDS), _INTERVALS_US),
)


@settings(max_examples=300, deadline=None)
@given(start_us=st.integers(0, 5_000_000), steps=st.lists(_STEP, max_size=60))
def test_the_grouped_schedule_pops_what_one_entry_per_message_pops(start_us: int, steps: list[tuple]) -> None:
    schedule, model = StreamSchedule(ONBOARD_RATES_HZ, start_us), _PerMessageSchedule(ONBOARD_RATES_HZ, start_us)
    now_us = start_us
    for step in steps:
        if step[0] == "poll":
            now_us += step[1]
            assert list(schedule.pop_due(now_us)) == model.pop_due(now_us)
        else:
            _, msg_id, interval = step
            assert schedule.set_interval(msg_id, interval, now_us)
            model.set_interval(msg_id, interval, now_us)
            assert schedule.interval_us(msg_id) == model.intervals.get(msg_id, 0)
    now_us += 2_000_000
    assert list(schedule.pop_due(now_us)) == model.pop_due(now_us)


def test_streams_at_one_rate_fall_due_together_and_a_restarted_one_rejoins_them() -> None:
    """At 50 Hz, ATTITUDE and LOCAL_POSITION_NED come due in the same poll; LOCAL_POSITION_NED
    restarted 5 ms into a period comes due at once (at the next multiple of its interval), then
    with ATTITUDE again."""
    attitude, position = mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    schedule = StreamSchedule({attitude: 50.0, position: 50.0}, now_us=0)
    assert schedule.pop_due(0) == (attitude, position)
    assert schedule.pop_due(19_999) == ()
    assert schedule.pop_due(20_000) == (attitude, position)
    schedule.set_interval(position, 20_000, now_us=25_000)
    assert schedule.next_due_us() == 40_000
    assert schedule.pop_due(40_000) == (attitude, position)
    schedule.set_interval(position, 10_000, now_us=45_000)
    assert schedule.pop_due(50_000) == (position,)
    assert schedule.pop_due(60_000) == (attitude, position)
    schedule.set_interval(attitude, -1, now_us=60_000)
    assert schedule.pop_due(80_000) == (position,)


_LINKS = 4
_FLEET_STEP = st.one_of(
    st.tuples(st.just("poll"), st.integers(0, 60_000), st.permutations(range(_LINKS)), st.integers(-1, _LINKS - 1)),
    st.tuples(st.just("set"), st.integers(0, _LINKS - 1), st.sampled_from(_IDS), _INTERVALS_US),
)


@settings(max_examples=200, deadline=None)
@given(start_us=st.integers(0, 5_000_000), steps=st.lists(_FLEET_STEP, max_size=60))
def test_links_sharing_a_schedule_pop_what_links_with_their_own_pop(start_us: int, steps: list[tuple]) -> None:
    """Every link polled at each time (in any order, one of them twice), any link changing an
    interval at any time: each link gets what a schedule of its own gives it."""
    shared = SharedStreamSchedule(ONBOARD_RATES_HZ, start_us)
    links = [LinkSchedule(shared) for _ in range(_LINKS)]
    own = [StreamSchedule(ONBOARD_RATES_HZ, start_us) for _ in range(_LINKS)]
    now_us = start_us
    for step in steps:
        if step[0] == "poll":
            _, advance_us, order, again = step
            now_us += advance_us
            for k in order:
                assert links[k].pop_due(now_us) == own[k].pop_due(now_us)
            if again >= 0:
                assert links[again].pop_due(now_us) == own[again].pop_due(now_us) == ()
        else:
            _, k, msg_id, interval = step
            assert links[k].set_interval(msg_id, interval, now_us) == own[k].set_interval(msg_id, interval, now_us)
        for link, schedule in zip(links, own):
            assert link.next_due_us() == schedule.next_due_us()
            assert [link.interval_us(m) for m in _IDS] == [schedule.interval_us(m) for m in _IDS]
