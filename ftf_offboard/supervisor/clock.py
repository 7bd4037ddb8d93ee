"""One clock for the control loop: wall time for real vehicles, the vehicles' own time in lockstep.

The supervisor never reads ``time.monotonic()`` for control: it asks a :class:`Clock` what time
it is and waits on it for the next tick.

- :class:`WallClock` is a periodic loop that does not drift: tick k is due at
  ``t_0 + k·period`` on the monotonic clock, and a late tick does not push the later ones back.
- :class:`VehicleClock` reads time from the vehicles' telemetry (``time_boot_ms`` of
  LOCAL_POSITION_NED and ATTITUDE). In the built-in simulator's lockstep mode the simulated
  clock advances one control period only when every streaming vehicle has received that tick's
  setpoints, so the loop is: send tick k's setpoints, then wait until every participating
  vehicle reports time ≥ t_k + period, then compute tick k+1. Each vehicle's time is mapped
  with its own offset, fixed at its first sample, so vehicles that booted at different moments
  (several real PX4 SITL instances run faster than real time) share one clock; they must run
  at the same rate (one simulator, or SITL instances started with the same speed factor).

A vehicle that does not reach the target within ``max_wait_wall_s`` of wall time is marked
*lagging* and no longer waited for until it catches up: one lost link costs one short wall wait,
not one per tick; its telemetry then ages in vehicle time and the staleness failsafe removes it.
Once some participants have reached the target, the rest get only ``straggler_grace_wall_s``
after the latest arrival: one simulator sends every vehicle's sample of a period in one burst,
so a vehicle that is not in it lost its datagram, and waiting the whole ``max_wait_wall_s`` for
it made a 20 %-loss lockstep flight spend most of its wall time waiting for lost samples.
When no participant reports at all (every link silent), time falls back to wall time, as the
simulator itself does when nothing streams, so timeouts still fire.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Iterable
from typing import Protocol

#: Telemetry times are whole milliseconds: a time within this of the target counts as reached, s.
_TIME_TOLERANCE_S = 5e-4


class Clock(Protocol):
    """What the control loop needs from time."""

    def now(self) -> float:
        """Current time in seconds on this clock."""
        ...

    async def wait_until(self, target_s: float, participants: Iterable[int]) -> float:
        """Wait until ``target_s`` on this clock (for ``participants``, by vehicle index);
        return the time then."""
        ...

    def observe(self, vehicle: int, time_s: float) -> float:
        """Record that ``vehicle`` has reported a complete sample (position and attitude) at
        ``time_s`` of its own clock; return the sample's time on this clock."""
        ...

    def lags(self) -> list[float]:
        """Per vehicle, how far its latest sample is behind the newest, s (see :meth:`VehicleClock.lags`)."""
        ...

    def shift(self, shifts_s: dict[int, float]) -> dict[int, float]:
        """Map each vehicle's samples later by ``shifts_s[vehicle]`` (see :meth:`VehicleClock.shift`):
        each vehicle moved, with its latest sample's new time on this clock."""
        ...

    def shared_offset_s(self) -> float:
        """What to add to this clock's time to get a time that other processes share (the
        distributed agents agree on the formation start in it)."""
        ...


class WallClock:
    """Monotonic wall time in seconds since the clock was made; waits sleep to absolute deadlines."""

    def __init__(self) -> None:
        self._epoch = time.monotonic()
        self._unix_epoch = time.time()

    def now(self) -> float:
        """Seconds since this clock was created."""
        return time.monotonic() - self._epoch

    async def wait_until(self, target_s: float, participants: Iterable[int] = ()) -> float:
        """Sleep until ``target_s`` (not for a duration, so the loop does not drift)."""
        delay = target_s - self.now()
        if delay > 0.0:
            await asyncio.sleep(delay)
        return self.now()

    def observe(self, vehicle: int, time_s: float) -> float:
        """Wall time does not follow the vehicles: a sample is as old as its arrival."""
        return self.now()

    def lags(self) -> list[float]:
        """No vehicle is behind another: every sample is stamped with its arrival."""
        return []

    def shift(self, shifts_s: dict[int, float]) -> dict[int, float]:
        """Nothing to move: every sample is stamped with its arrival."""
        return {}

    def shared_offset_s(self) -> float:
        """Unix time of this clock's zero: agents on several computers need synchronised
        system clocks (NTP, PTP)."""
        return self._unix_epoch


class VehicleClock:
    """Time read from the vehicles' telemetry (see the module docstring).

    Clock time is a vehicle's time plus that vehicle's offset, fixed at its first sample so that
    its first sample is "now": the clock continues from the wall-time fallback used before any
    vehicle reported, and instances with different boot times line up.

    Args:
        vehicle_count: number of vehicles, indexed 0..vehicle_count−1.
        max_wait_wall_s: the longest wall time one wait spends for a vehicle before marking it
            lagging (the simulator drops a silent vehicle from its lockstep set after 0.25 s).
        straggler_grace_wall_s: once a participant has reached a wait's target, the wall time
            the others still get after the latest arrival before they are marked lagging.
        silence_wall_s: wall time without any sample from any vehicle after which the clock
            advances with wall time.
    """

    def __init__(self, vehicle_count: int, max_wait_wall_s: float = 0.25,
                 silence_wall_s: float = 1.0, straggler_grace_wall_s: float = 0.05) -> None:
        self._latest = [float("-inf")] * vehicle_count
        self._lagging = [False] * vehicle_count
        self._max_wait_wall_s = max_wait_wall_s
        self._straggler_grace_wall_s = straggler_grace_wall_s
        self._silence_wall_s = silence_wall_s
        self._offsets_s: list[float | None] = [None] * vehicle_count
        self._now = 0.0
        self._last_sample_wall = time.monotonic()
        self._target = float("inf")
        self._pending: set[int] = set()
        self._last_arrival_wall: float | None = None
        self._arrival = asyncio.Event()
        self._sample = asyncio.Event()

    def now(self) -> float:
        """The most advanced complete sample any vehicle has reported, seconds."""
        return self._now

    def latest(self, vehicle: int) -> float:
        """Clock time of ``vehicle``'s latest complete sample (−inf before its first)."""
        return self._latest[vehicle]

    def is_lagging(self, vehicle: int) -> bool:
        """True while ``vehicle`` is not waited for because it missed a wait's wall deadline."""
        return self._lagging[vehicle]

    def observe(self, vehicle: int, time_s: float) -> float:
        """Record a complete sample of ``vehicle`` at ``time_s`` of the vehicles' clock and
        return its clock time."""
        offset = self._offsets_s[vehicle]
        if offset is None:
            offset = self._offsets_s[vehicle] = self._now - time_s
        t = time_s + offset
        if t <= self._latest[vehicle]:
            return self._latest[vehicle]
        self._latest[vehicle] = t
        self._last_sample_wall = time.monotonic()
        self._now = max(self._now, t)
        self._sample.set()
        if self._lagging[vehicle] and t >= self._now - _TIME_TOLERANCE_S:
            self._lagging[vehicle] = False
        if vehicle in self._pending and t >= self._target - _TIME_TOLERANCE_S:
            self._pending.discard(vehicle)
            first_arrival = self._last_arrival_wall is None
            self._last_arrival_wall = self._last_sample_wall
            if first_arrival or not self._pending:
                self._arrival.set()
        return t

    def lags(self) -> list[float]:
        """Per vehicle, how far its latest sample is behind the newest any vehicle reported, s
        (inf before its first sample)."""
        known = [t for t in self._latest if t > float("-inf")]
        newest = max(known) if known else float("-inf")
        return [newest - t if t > float("-inf") else float("inf") for t in self._latest]

    def shift(self, shifts_s: dict[int, float]) -> dict[int, float]:
        """Move each vehicle's offset later by ``shifts_s[vehicle]`` seconds (its samples map
        that much later from now on); return each vehicle moved with its latest sample's new time.

        For a lag that stays the same while every vehicle streams each tick (lockstep: each
        tick's telemetry carries that tick's time; the sequencer takes the smallest lag over
        its pre-stream, so a lost datagram does not count): an offset fixed at a first sample
        that had waited in a socket's queue maps that vehicle's every later sample as older than
        it is, by that wait, for the whole flight (seen: 5 of 6 vehicles 0.04–0.12 s late, the
        law's prediction carrying their positions that far ahead, 3 cm of formation error)."""
        moved: dict[int, float] = {}
        for vehicle, shift_s in shifts_s.items():
            offset = self._offsets_s[vehicle]
            if offset is None:
                continue
            self._offsets_s[vehicle] = offset + shift_s
            self._latest[vehicle] += shift_s
            self._now = max(self._now, self._latest[vehicle])
            self._lagging[vehicle] = False
            moved[vehicle] = self._latest[vehicle]
        return moved

    def shared_offset_s(self) -> float:
        """Minus the first reporting vehicle's offset: shared time is the vehicles' own time
        (an agent's clock follows its one vehicle).

        Raises RuntimeError before any vehicle has reported a sample."""
        offset = next((o for o in self._offsets_s if o is not None), None)
        if offset is None:
            raise RuntimeError("the vehicle clock has no sample yet")
        return -offset

    async def wait_until(self, target_s: float, participants: Iterable[int]) -> float:
        """Wait until every non-lagging participant has a sample at ≥ ``target_s``; return now.

        Participants still short of it after ``max_wait_wall_s``, or ``straggler_grace_wall_s``
        after the latest participant reached it, become lagging. With nobody left to wait for,
        the wait lasts until any sample reaches the target, or until the links have been silent
        for ``silence_wall_s``, after which time runs on the wall.

        Only the first arrival (it shortens the deadline to the grace) and the one that
        completes the wait wake it; :meth:`observe` notes when each arrives, and a timeout reads
        the grace from the latest. Waking on each of a 100-vehicle fleet's arrivals cost a new
        ``asyncio.wait_for`` each (measured in the grid: the event loop's share of a datagram
        fell from 4.4–4.7 to 3.6–3.9 µs).
        """
        participants = [v for v in participants if not self._lagging[v]]
        self._pending = {v for v in participants if self._latest[v] < target_s - _TIME_TOLERANCE_S}
        if self._pending:
            self._target = target_s
            started_wall = time.monotonic()
            self._last_arrival_wall = started_wall if len(self._pending) < len(participants) else None
            try:
                while self._pending:
                    give_up_at = started_wall + self._max_wait_wall_s
                    if self._last_arrival_wall is not None:
                        give_up_at = min(give_up_at, self._last_arrival_wall + self._straggler_grace_wall_s)
                    remaining = give_up_at - time.monotonic()
                    if remaining <= 0.0:
                        for vehicle in self._pending:
                            self._lagging[vehicle] = True
                        break
                    self._arrival.clear()
                    try:
                        await asyncio.wait_for(self._arrival.wait(), remaining)
                    except asyncio.TimeoutError:
                        continue
            finally:
                self._pending = set()
                self._last_arrival_wall = None
                self._target = float("inf")
        while self._now < target_s - _TIME_TOLERANCE_S:
            silent_for = time.monotonic() - self._last_sample_wall
            if silent_for >= self._silence_wall_s:
                await asyncio.sleep(target_s - self._now)
                self._now = max(self._now, target_s)
                break
            self._sample.clear()
            try:
                await asyncio.wait_for(self._sample.wait(), self._silence_wall_s - silent_for)
            except asyncio.TimeoutError:
                pass
        return self._now
