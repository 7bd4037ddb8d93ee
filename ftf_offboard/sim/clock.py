"""The simulated clock and the lockstep gate: how far simulated time may advance, and when.

Simulated time is an integer number of microseconds (so stream due times and lockstep periods
never drift). In real-time mode it follows the wall clock times ``speed``; the physics catches
up with it in whole steps (no sleep per step). In lockstep mode it advances in whole periods,
each only once every vehicle that is streaming setpoints has sent a new one (see
:class:`LockstepGate`), and falls back to real time × speed while none is.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

MICROSECONDS_PER_SECOND = 1_000_000
MAX_CATCH_UP_US = 100_000
"""At most this much simulated time (µs) is stepped per loop iteration in real-time mode; when
the machine cannot keep up the simulated clock slips behind the wall clock instead of stalling."""


class SimClock:
    """Simulated time (µs since boot) and its tie to the wall clock.

    Attributes:
        step_us: the physics step, µs.
        now_us: simulated time since boot, µs (a multiple of ``step_us``).
        speed: simulated seconds per wall-clock second in real-time mode.
    """

    def __init__(self, physics_rate_hz: int, speed: float, wall: Callable[[], float] = time.monotonic) -> None:
        """``physics_rate_hz`` must divide 1 000 000 (the step is a whole number of µs)."""
        if physics_rate_hz <= 0 or MICROSECONDS_PER_SECOND % physics_rate_hz:
            raise ValueError(f"physics rate {physics_rate_hz} Hz must divide 1000000 (a whole µs step)")
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.step_us = MICROSECONDS_PER_SECOND // physics_rate_hz
        self.now_us = 0
        self.speed = float(speed)
        self._wall = wall
        self._anchor_wall_s = wall()
        self._anchor_sim_us = 0

    @property
    def now_s(self) -> float:
        """Simulated time since boot, seconds."""
        return self.now_us / MICROSECONDS_PER_SECOND

    def wall_s(self) -> float:
        """The wall clock, seconds (monotonic)."""
        return self._wall()

    def reanchor(self) -> None:
        """Tie the current simulated time to the current wall time (after a lockstep spell)."""
        self._anchor_wall_s = self._wall()
        self._anchor_sim_us = self.now_us

    def realtime_target_us(self, granularity_us: int) -> int:
        """The simulated time real time × speed allows now, rounded down to ``granularity_us``.

        If that is more than :data:`MAX_CATCH_UP_US` ahead, the clock slips: the target is
        capped and the anchor moved, so an overloaded machine runs slower, never in bursts.
        """
        elapsed_us = round((self._wall() - self._anchor_wall_s) * self.speed * MICROSECONDS_PER_SECOND)
        target = self._anchor_sim_us + elapsed_us
        if target - self.now_us > MAX_CATCH_UP_US:
            target = self.now_us + MAX_CATCH_UP_US
            self._anchor_wall_s = self._wall()
            self._anchor_sim_us = target
        return target - target % granularity_us

    def wall_time_of(self, sim_us: int) -> float:
        """The wall time at which real time × speed reaches ``sim_us``."""
        return self._anchor_wall_s + (sim_us - self._anchor_sim_us) / (self.speed * MICROSECONDS_PER_SECOND)


class LockstepGate:
    """Which vehicles lockstep waits for before it advances the next period.

    A vehicle is *streaming* while its last offboard setpoint is younger than its
    COM_OF_LOSS_T (the caller decides that, in simulated time). The gate waits for every
    streaming vehicle to deliver a new setpoint since the last advance; one that has not done so
    within ``timeout_s`` of wall time is dropped from the wait set until its next setpoint.

    The gate also tells which setpoint must wake the waiting loop (:meth:`on_setpoint`'s
    result): the one that completes the period, or one that changes the wait set. Waking the loop
    on every setpoint made each of a 100-vehicle fleet's setpoints cost a pass over the fleet and
    a new ``asyncio.wait_for`` (measured in the grid: the event loop's share of a received
    setpoint fell from 8.1–8.8 to 4.1–6.4 µs).
    """

    def __init__(self, count: int, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self._received = [0] * count
        self._seen_at_advance = [0] * count
        self._dropped = [False] * count
        self._advanced_at_wall_s = 0.0
        self._waited: set[int] = set()
        self._awaited: set[int] = set()

    def on_setpoint(self, vehicle: int) -> bool:
        """A setpoint for ``vehicle`` arrived: count it and take the vehicle back into the wait set.

        Returns True when the loop waiting on the gate must look again: ``vehicle`` was the last
        one :meth:`await_setpoints` named as missing, or it is not in the wait set it named (a
        dropped vehicle back, or one that starts streaming). Before any wait is named, and after
        each advance, every setpoint returns True."""
        self._received[vehicle] += 1
        self._dropped[vehicle] = False
        if vehicle in self._awaited:
            self._awaited.discard(vehicle)
            return not self._awaited
        return vehicle not in self._waited

    def await_setpoints(self, waited_for: Iterable[int], missing: Iterable[int]) -> None:
        """The loop is about to wait for ``missing`` (of the wait set ``waited_for``); from now
        on :meth:`on_setpoint` returns True only for the setpoint that ends that wait, or for one
        from outside ``waited_for``. Empty sets: wake on any setpoint."""
        self._waited = set(waited_for)
        self._awaited = set(missing)

    def waited_for(self, streaming: Iterable[int]) -> list[int]:
        """The streaming vehicles not dropped: the ones whose setpoints gate the clock."""
        return [i for i in streaming if not self._dropped[i]]

    def missing(self, waited_for: Iterable[int]) -> list[int]:
        """Those of ``waited_for`` with no new setpoint since the last advance."""
        return [i for i in waited_for if self._received[i] == self._seen_at_advance[i]]

    def deadline_wall_s(self) -> float:
        """Wall time after which vehicles still missing are dropped."""
        return self._advanced_at_wall_s + self.timeout_s

    def drop(self, vehicles: Iterable[int]) -> None:
        """Stop waiting for ``vehicles`` until each sends its next setpoint."""
        for i in vehicles:
            self._dropped[i] = True

    def mark_advanced(self, wall_s: float) -> None:
        """A period was advanced at ``wall_s``: from now on, wait for setpoints newer than this."""
        self._seen_at_advance = list(self._received)
        self._advanced_at_wall_s = wall_s
        self._waited, self._awaited = set(), set()
