"""Link quality per vehicle: frames lost, from MAVLink sequence numbers, and telemetry age; the
warning when a link degrades and the policy that lands a vehicle whose link cannot hold the
formation.

Every MAVLink frame carries an 8-bit sequence number, counted per sender (system id, component
id). :class:`SequenceCounter` follows one sender: a step of k > 1 past the newest number means
k − 1 frames lost; a number up to :data:`REORDER_WINDOW` behind the newest that was never seen
is a late (reordered) frame and takes one back from the lost count; one already seen is a
duplicate. Numbers wrap at 256, so a step is taken modulo 256 and read as "ahead" below 128 and
"behind" from 128. A run of more than 127 lost frames looks like "behind"; after
:data:`RESYNC_AFTER` such frames in a row the counter starts again from the newest (that run's
loss is not counted; the telemetry timeout has the vehicle by then anyway). An old frame that
was already seen counts towards that run too (after such an outage the new numbers land on
old ones).. Frames the links
refuse (bad CRC or signature) are never observed, so they count as lost: for the formation
they are.

:class:`LinkQualityMonitor` turns the counts into a loss fraction over the last ``window_s``
seconds of clock time, once at least :data:`MIN_WINDOW_FRAMES` frames were expected in it (a
fraction of a handful of frames says nothing). It crosses ``warn_fraction``: one event; it
falls back under half of it: another; it reaches ``land_fraction``: the vehicle is taken out of
the formation and landed (:meth:`Sequencer.request_leave`), the others regroup as after a link
loss. Bursts the average hides and telemetry that is always old are judged from the telemetry
age by :mod:`ftf_offboard.supervisor.link_outages`, with the same events and landing. Only the
downlink (vehicle → supervisor) is measured: MAVLink has no acknowledgement of setpoints, so a
link lossy only towards the vehicle shows as its formation error, not here.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ftf_offboard.supervisor.link_outages import OutagePolicy, OutageTracker

if TYPE_CHECKING:
    from ftf_offboard.config import FailsafeConfig
    from ftf_offboard.supervisor.sequencer import Sequencer

SEQUENCE_MODULUS = 256
REORDER_WINDOW = 64
"""How far behind the newest sequence number a frame may arrive and still be recognised as a
late one (not a duplicate), frames."""
RESYNC_AFTER = 4
"""Consecutive frames that fit neither ahead nor the reorder window after which the counter
starts again from the newest (a reboot, or more than 127 frames lost in a row)."""
MIN_WINDOW_FRAMES = 25
"""Frames that must have been expected in the window before its loss fraction is judged."""
RECOVERY_FACTOR = 0.5
"""A degraded link is reported recovered once its loss falls below this times the warning
fraction (hysteresis, so a link near the threshold does not flood the events)."""
_WINDOW_MASK = (1 << REORDER_WINDOW) - 1
_HALF = SEQUENCE_MODULUS // 2


class SequenceCounter:
    """Received, lost, late and duplicate frames of one sender, from its sequence numbers."""

    __slots__ = ("newest", "seen", "received", "lost", "late", "duplicates", "resyncs", "_odd")

    def __init__(self) -> None:
        self.newest: int | None = None
        self.seen = 0
        """Bit k set: sequence number newest − k was received."""
        self.received = 0
        """Distinct frames received."""
        self.lost = 0
        """Frames missing from the sequence (late ones taken back)."""
        self.late = 0
        self.duplicates = 0
        self.resyncs = 0
        self._odd = 0

    def observe(self, sequence: int) -> None:
        """Count one frame with ``sequence`` (0..255)."""
        if self.newest is None:
            self.newest, self.seen, self.received = sequence, 1, 1
            return
        step = (sequence - self.newest) % SEQUENCE_MODULUS
        if step == 0:
            self.duplicates += 1
            return
        if step < _HALF:
            self._odd = 0
            self.received += 1
            self.lost += step - 1
            self.seen = ((self.seen << step) | 1) & _WINDOW_MASK
            self.newest = sequence
            return
        back = SEQUENCE_MODULUS - step
        if back < REORDER_WINDOW:
            bit = 1 << back
            if self.seen & bit:
                self.duplicates += 1
                self._stale(sequence)
            else:
                self._odd = 0
                self.seen |= bit
                self.received += 1
                self.late += 1
                self.lost -= 1
            return
        self._stale(sequence)

    def _stale(self, sequence: int) -> None:
        """A frame behind the newest that is not a late one (an old duplicate, or one from
        beyond the window); after :data:`RESYNC_AFTER` in a row, start again from it."""
        self._odd += 1
        if self._odd < RESYNC_AFTER:
            return
        self.resyncs += 1
        self._odd = 0
        self.newest, self.seen = sequence, 1
        self.received += 1

    def as_dict(self) -> dict[str, int]:
        return {"received": self.received, "lost": self.lost, "late": self.late,
                "duplicates": self.duplicates, "resyncs": self.resyncs}


class VehicleSequences:
    """One vehicle's senders (its components), each with its own :class:`SequenceCounter`."""

    __slots__ = ("components",)

    def __init__(self) -> None:
        self.components: dict[int, SequenceCounter] = {}

    def observe(self, component: int, sequence: int) -> None:
        self._counter(component).observe(sequence)

    def observe_frames(self, component: int, frames: list[bytes]) -> None:
        """:meth:`observe` for each of one component's MAVLink 2 frames, in order."""
        observe = self._counter(component).observe
        for frame in frames:
            observe(frame[4])

    def _counter(self, component: int) -> SequenceCounter:
        counter = self.components.get(component)
        if counter is None:
            counter = self.components[component] = SequenceCounter()
        return counter

    def totals(self) -> tuple[int, int]:
        """(received, lost) over every component."""
        received = lost = 0
        for counter in self.components.values():
            received += counter.received
            lost += counter.lost
        return received, max(lost, 0)

    def as_dict(self) -> dict[str, Any]:
        received, lost = self.totals()
        return {"received": received, "lost": lost,
                "loss_fraction": lost / (received + lost) if received + lost else 0.0,
                "components": {str(c): counter.as_dict() for c, counter in sorted(self.components.items())}}


@dataclass(frozen=True)
class LinkPolicy:
    """The config's link-quality policy (``[failsafe]`` ``link_loss_*``, and ``outages``: its
    ``link_outage*`` and ``link_age_*`` keys)."""

    warn_fraction: float = 0.1
    land_fraction: float = 0.5
    window_s: float = 0.5
    outages: OutagePolicy = OutagePolicy()


def policy_of(failsafe: FailsafeConfig) -> LinkPolicy:
    """The config's ``[failsafe]`` link-loss keys as a :class:`LinkPolicy`."""
    outages = OutagePolicy(failsafe.link_outage_s, failsafe.link_outages_to_land, failsafe.link_age_warn_s,
                           failsafe.link_age_land_s, failsafe.link_loss_window_s)
    return LinkPolicy(failsafe.link_loss_warn_fraction, failsafe.link_loss_land_fraction,
                      failsafe.link_loss_window_s, outages)


@dataclass(frozen=True)
class Finding:
    """What the monitor found at one update: an event to log, and whether to land the vehicle."""

    vehicle: int
    text: str
    land: bool = False


class LinkQualityMonitor:
    """Windowed loss per vehicle from its :class:`VehicleSequences`, judged against ``policy``.

    Every vehicle's window shares one clock, so the history is one deque of ``(time, received
    (n,), lost (n,))`` and each update judges the whole fleet with array operations; only the
    vehicles crossing a threshold cost Python work (their findings)."""

    def __init__(self, sequences: list[VehicleSequences], names: list[str], policy: LinkPolicy) -> None:
        self.sequences = sequences
        self.names = names
        self.policy = policy
        count = len(sequences)
        self._outages = [OutageTracker(name, policy.outages) for name in names]
        self._history: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._loss = np.full(count, np.nan)
        """Each vehicle's loss fraction over the current window (nan: not judged yet)."""
        self._worst_loss = np.zeros(count)
        self._worst_age_s = np.zeros(count)
        self._degraded = np.zeros(count, dtype=bool)
        self._landed = np.zeros(count, dtype=bool)
        self._warnings = np.zeros(count, dtype=np.int64)
        self._clock_lined_up = False
        """Whether :meth:`apply` has seen the sequence past its pre-stream."""

    def update(self, now_s: float, ages_s: np.ndarray, flying: list[bool], judge_ages: bool = True) -> list[Finding]:
        """Advance the windows to ``now_s`` (clock time); ``ages_s``: each vehicle's telemetry
        age; ``flying``: whether the policy may act on it (commanded or waiting);
        ``judge_ages``: whether the vehicle clock is lined up, so that old telemetry means an old
        link (:mod:`~ftf_offboard.supervisor.link_outages`). Returns the findings of this update
        (usually none)."""
        policy = self.policy
        ages = np.asarray(ages_s, dtype=float)
        finite = np.isfinite(ages)
        self._worst_age_s[finite] = np.maximum(self._worst_age_s[finite], ages[finite])
        findings: list[Finding] = []
        for i, outages in enumerate(self._outages):
            for text, land in outages.update(now_s, float(ages[i]), flying[i], judge_ages):
                if not land:
                    findings.append(Finding(i, text))
                elif not self._landed[i]:
                    self._landed[i] = True
                    findings.append(Finding(i, text, land=True))
        totals = np.array([sequences.totals() for sequences in self.sequences], dtype=np.int64).reshape(-1, 2)
        received, lost = totals[:, 0], totals[:, 1]
        history = self._history
        history.append((now_s, received, lost))
        while len(history) > 2 and history[1][0] <= now_s - policy.window_s:
            history.popleft()
        then_s, received_then, lost_then = history[0]
        lost_in_window = lost - lost_then
        expected = (received - received_then) + lost_in_window
        if now_s - then_s < policy.window_s:
            self._loss[:] = np.nan
            return findings
        judged = expected >= MIN_WINDOW_FRAMES
        loss = np.where(judged, np.maximum(0.0, lost_in_window / np.maximum(expected, 1)), np.nan)
        self._loss = loss
        self._worst_loss[judged] = np.maximum(self._worst_loss[judged], loss[judged])
        land = judged & (loss >= policy.land_fraction) & np.asarray(flying, dtype=bool) & ~self._landed
        warn = judged & (loss >= policy.warn_fraction) & ~self._degraded
        recover = judged & self._degraded & (loss < RECOVERY_FACTOR * policy.warn_fraction)
        for i in np.flatnonzero(land | warn | recover).tolist():
            name, fraction = self.names[i], float(loss[i])
            if land[i]:
                self._landed[i] = True
                findings.append(Finding(i, f"{name}: link lost {fraction:.0%} of its frames over the last "
                                           f"{policy.window_s:g} s (land at {policy.land_fraction:.0%}): "
                                           "it cannot hold the formation, landing it", land=True))
            if warn[i]:
                self._degraded[i] = True
                self._warnings[i] += 1
                findings.append(Finding(i, f"{name}: link degraded: {fraction:.0%} of its frames lost over the last "
                                           f"{policy.window_s:g} s (warn at {policy.warn_fraction:.0%})"))
            elif recover[i]:
                self._degraded[i] = False
                findings.append(Finding(i, f"{name}: link recovered: {fraction:.0%} of its frames lost over the last "
                                           f"{policy.window_s:g} s"))
        return findings

    def apply(self, now_s: float, ages_s: np.ndarray, sequencer: Sequencer) -> list[Finding]:
        """:meth:`update`, its findings made events and leave requests of ``sequencer``. Old
        telemetry is judged from the first tick after the pre-stream, whose end lines up the
        vehicle clock; the floors measured before it are forgotten then."""
        from ftf_offboard.supervisor.sequencer import Phase, Role  # noqa: PLC0415 - avoids an import cycle

        flying = [track.role in (Role.COMMANDED, Role.WAITING) for track in sequencer.tracks]
        clock_lined_up = sequencer.phase not in (Phase.CONNECT, Phase.STREAM)
        if clock_lined_up and not self._clock_lined_up:
            for outages in self._outages:
                outages.restart_age_window()
        self._clock_lined_up = clock_lined_up
        findings = self.update(now_s, ages_s, flying, clock_lined_up)
        for finding in findings:
            sequencer.report(f"link quality: {finding.text}", now_s)
            if finding.land:
                sequencer.request_leave(finding.vehicle, f"link quality: {finding.text.split(': ', 1)[1]}")
        return findings

    def live_all(self) -> dict[str, float | None]:
        """Per vehicle name, its windowed loss fraction now (for the MQTT status)."""
        return {name: self.live(i) for i, name in enumerate(self.names)}

    def live(self, vehicle: int) -> float | None:
        """The vehicle's loss fraction over the current window (None: not enough frames yet)."""
        loss = float(self._loss[vehicle])
        return None if math.isnan(loss) else loss

    def summary(self) -> dict[str, Any]:
        """For run.json: per vehicle the whole flight's counts, the windowed loss now and at
        worst, the worst telemetry age, and the state of the policy."""
        vehicles = {}
        for i, (name, sequences, outages) in enumerate(zip(self.names, self.sequences, self._outages)):
            vehicles[name] = {
                **sequences.as_dict(),
                **outages.summary(),
                "window_loss_fraction": self.live(i),
                "worst_window_loss_fraction": float(self._worst_loss[i]),
                "worst_telemetry_age_s": float(self._worst_age_s[i]),
                "degraded": bool(self._degraded[i]),
                "warnings": int(self._warnings[i]),
                "landed_by_policy": bool(self._landed[i]),
            }
        outage_policy = self.policy.outages
        return {"policy": {"warn_fraction": self.policy.warn_fraction, "land_fraction": self.policy.land_fraction,
                           "window_s": self.policy.window_s, "outage_s": outage_policy.outage_s,
                           "outages_to_land": outage_policy.outages_to_land,
                           "age_warn_s": outage_policy.age_warn_s, "age_land_s": outage_policy.age_land_s},
                "vehicles": vehicles}
