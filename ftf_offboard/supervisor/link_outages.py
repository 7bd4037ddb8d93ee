"""Burst outages and old telemetry: the part of the link-quality policy that the loss fraction
cannot see.

The loss fraction (:mod:`ftf_offboard.supervisor.link_quality`) is an average, and a run of
lost frames is only counted when the next frame arrives: a link that drops nothing for a second
and then everything for 0.3 s looks healthy by it, yet the formation flies each time on a
sample 0.3 s old, carried forward at its velocity. Telemetry age (clock seconds since the
vehicle's latest complete sample, the link age of the status display), seen once a tick, tells
the two parts of it apart: a sample arrived between two ticks when the age grew by less than
the time between them; the age at that tick is the *floor* (how old samples are when they
arrive, plus up to a tick), and the age above the floor is the *silence* since then.

- **Outage**: the silence reaching ``outage_s`` starts one (counted at its start, so the policy
  acts while the link is still silent; it ends with the next sample). The first outage after
  :data:`OUTAGE_WINDOW_S` without one is reported; ``outages_to_land`` outages within
  :data:`OUTAGE_WINDOW_S` land the vehicle: each one is a stretch flown blind, and a link that
  keeps having them cannot hold the formation, though no single one reaches the telemetry
  timeout (which remains the staleness watchdog's).
- **Old telemetry**: the mean floor over the last ``window_s`` reaching ``age_warn_s`` is
  reported, falling below half of it is reported as recovered, and reaching ``age_land_s``
  lands the vehicle. A silence does not raise the floor, so one outage, however long, never
  trips this rule. Where the clock follows the vehicles (``--clock vehicle`` without lockstep)
  a vehicle whose samples arrive late lags the others' time, so its floor is that delay; on
  the wall clock a sample is as old as its arrival, so a steady one-way delay is not visible
  (that would need time synchronisation), only streams slower than the ticks are.

Both judge only vehicles the policy may act on (flying in or waiting for the formation). The
floor is judged only once the vehicle clock is lined up (``judge_age``): before the sequencer's
pre-stream has measured how late each vehicle's first sample was (it had waited in a socket's
queue), that wait reads as old telemetry (seen: a vehicle 0.28 s "old" on a loaded machine was
left on the ground); :meth:`OutageTracker.restart_age_window` then forgets the floors measured
against the old offsets.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

OUTAGE_WINDOW_S = 10.0
"""Clock seconds over which outages are counted towards ``outages_to_land``."""
_ARRIVAL_TOLERANCE_S = 1e-6
"""The age must grow by less than the ticks' spacing minus this for a sample to have arrived, s
(clock times are sums of floats)."""
AGE_RECOVERY_FACTOR = 0.5
"""Old telemetry is reported recovered once the mean floor falls below this times ``age_warn_s``."""


@dataclass(frozen=True)
class OutagePolicy:
    """The config's ``[failsafe]`` ``link_outage_s``, ``link_outages_to_land``,
    ``link_age_warn_s``, ``link_age_land_s`` (judged on the mean floor) and its window
    (``link_loss_window_s``), all in clock seconds."""

    outage_s: float = 0.25
    outages_to_land: int = 3
    age_warn_s: float = 0.15
    age_land_s: float = 0.25
    window_s: float = 0.5


class OutageTracker:
    """One vehicle's outages (silences) and windowed mean floor (age on arrival), judged
    against ``policy``."""

    def __init__(self, name: str, policy: OutagePolicy) -> None:
        self.name = name
        self.policy = policy
        self.in_outage = False
        self.outage_starts_s: deque[float] = deque()
        """Clock times at which the outages of the last :data:`OUTAGE_WINDOW_S` began."""
        self.outages = 0
        """Outages over the whole flight."""
        self.longest_outage_s = 0.0
        self._previous: tuple[float, float] | None = None
        """(clock time, age) of the previous update."""
        self.floor_s = 0.0
        """The age at the latest tick a sample arrived before (module docstring)."""
        self._floors: deque[tuple[float, float]] = deque()
        self._floor_sum_s = 0.0
        self._first_s: float | None = None
        self.mean_age_s: float | None = None
        """Mean floor over the last ``window_s`` (None until a whole window was seen)."""
        self.worst_mean_age_s = 0.0
        self.age_degraded = False

    def update(self, now_s: float, age_s: float, flying: bool, judge_age: bool = True) -> list[tuple[str, bool]]:
        """Advance to ``now_s`` with the vehicle's telemetry age ``age_s`` (inf before its first
        sample); ``flying``: whether the policy may act on it; ``judge_age``: whether the floor
        means anything yet (module docstring). Returns (event text, land?) pairs."""
        if not math.isfinite(age_s):
            self._previous = None
            return []
        previous = self._previous
        self._previous = (now_s, age_s)
        if previous is None or age_s < previous[1] + (now_s - previous[0]) - _ARRIVAL_TOLERANCE_S:
            self.floor_s = age_s
        findings = self._outage(now_s, age_s - self.floor_s, flying)
        findings += self._age(now_s, self.floor_s, flying and judge_age)
        return findings

    def restart_age_window(self) -> None:
        """Forget the floors seen so far (the vehicle clock has just been lined up): the mean and
        its worst are measured afresh from the next update."""
        self._floors.clear()
        self._floor_sum_s = 0.0
        self._first_s = None
        self.mean_age_s = None
        self.worst_mean_age_s = 0.0

    def _outage(self, now_s: float, silence_s: float, flying: bool) -> list[tuple[str, bool]]:
        policy = self.policy
        starts = self.outage_starts_s
        while starts and starts[0] <= now_s - OUTAGE_WINDOW_S:
            starts.popleft()
        if self.in_outage:
            self.longest_outage_s = max(self.longest_outage_s, silence_s)
            if silence_s < policy.outage_s:
                self.in_outage = False
            return []
        if silence_s < policy.outage_s or not flying:
            return []
        self.in_outage = True
        self.outages += 1
        self.longest_outage_s = max(self.longest_outage_s, silence_s)
        starts.append(now_s)
        if len(starts) >= policy.outages_to_land:
            return [(f"{self.name}: link outages: {len(starts)} within {OUTAGE_WINDOW_S:g} s, each at least "
                     f"{policy.outage_s:g} s without telemetry (land at {policy.outages_to_land}): "
                     "it cannot hold the formation, landing it", True)]
        if len(starts) == 1:
            return [(f"{self.name}: link outage: no telemetry for {policy.outage_s:g} s "
                     f"(land at {policy.outages_to_land} within {OUTAGE_WINDOW_S:g} s)", False)]
        return []

    def _age(self, now_s: float, floor_s: float, flying: bool) -> list[tuple[str, bool]]:
        policy = self.policy
        if self._first_s is None:
            self._first_s = now_s
        floors = self._floors
        floors.append((now_s, floor_s))
        self._floor_sum_s += floor_s
        while floors[0][0] <= now_s - policy.window_s:
            self._floor_sum_s -= floors.popleft()[1]
        if now_s - self._first_s < policy.window_s:
            return []
        mean = self._floor_sum_s / len(floors)
        self.mean_age_s = mean
        self.worst_mean_age_s = max(self.worst_mean_age_s, mean)
        if not flying:
            return []
        findings: list[tuple[str, bool]] = []
        if mean >= policy.age_land_s:
            findings.append((f"{self.name}: link telemetry {mean:.2f} s old on average over the last "
                             f"{policy.window_s:g} s (land at {policy.age_land_s:g} s): "
                             "it cannot hold the formation, landing it", True))
        if mean >= policy.age_warn_s and not self.age_degraded:
            self.age_degraded = True
            findings.append((f"{self.name}: link telemetry old: {mean:.2f} s on average over the last "
                             f"{policy.window_s:g} s (warn at {policy.age_warn_s:g} s)", False))
        elif self.age_degraded and mean < AGE_RECOVERY_FACTOR * policy.age_warn_s:
            self.age_degraded = False
            findings.append((f"{self.name}: link telemetry recovered: {mean:.2f} s old on average over the "
                             f"last {policy.window_s:g} s", False))
        return findings

    def summary(self) -> dict[str, float | int | None]:
        """For run.json: the outages counted, the longest (silence, s), the mean floor now and at
        worst (``*_mean_age_s``)."""
        return {"outages": self.outages, "longest_outage_s": self.longest_outage_s,
                "window_mean_age_s": self.mean_age_s, "worst_window_mean_age_s": self.worst_mean_age_s}
