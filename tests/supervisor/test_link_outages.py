"""Bursts and old telemetry in the link-quality policy, on synthetic frame sequences and ages
(no sockets): outages the average loss hides land a vehicle, old telemetry is reported and
landed, independent loss and a clean link have no outages."""

from __future__ import annotations

import dataclasses
import random
from collections.abc import Callable

import numpy as np
import pytest

from ftf_offboard.supervisor.link_outages import OUTAGE_WINDOW_S, OutagePolicy, OutageTracker
from ftf_offboard.supervisor.link_quality import Finding, LinkPolicy, LinkQualityMonitor, VehicleSequences

TICK_S = 0.02
"""The control tick of these flights (50 Hz), s; one frame a tick arrives unless lost."""
OUTAGES = OutagePolicy(outage_s=0.25, outages_to_land=3, age_warn_s=0.15, age_land_s=0.25, window_s=1.0)
AGE_POLICY = OutagePolicy(outage_s=0.4, outages_to_land=3, age_warn_s=0.15, age_land_s=0.25, window_s=1.0)
"""Outages from 0.4 s, so that the ages these tests feed (up to 0.28 s) are old, not outages."""
POLICY = LinkPolicy(warn_fraction=0.1, land_fraction=0.5, window_s=1.0, outages=OUTAGES)


def _fly(lost: Callable[[float], bool], seconds: float, flying: bool = True,
         policy: LinkPolicy = POLICY) -> tuple[LinkQualityMonitor, list[tuple[float, Finding]]]:
    """One vehicle, one frame per tick unless ``lost(t)``; its age is the time since the last
    frame that arrived, as FleetState.link_age_s gives it."""
    sequences = VehicleSequences()
    monitor = LinkQualityMonitor([sequences], ["uav1"], policy)
    findings: list[tuple[float, Finding]] = []
    last_frame_s, sequence = 0.0, 0
    for tick in range(int(round(seconds / TICK_S))):
        now = tick * TICK_S
        if not lost(now):
            sequences.observe(1, sequence % 256)
            last_frame_s = now
        sequence += 1
        findings += [(now, f) for f in monitor.update(now, np.array([now - last_frame_s]), [flying])]
    return monitor, findings


def _bursts(period_s: float, length_s: float, first_s: float = 1.0) -> Callable[[float], bool]:
    """Everything lost for ``length_s`` every ``period_s`` from ``first_s`` on, nothing else."""
    return lambda t: t >= first_s and (t - first_s) % period_s < length_s - 1e-9


def test_recurring_outages_the_average_hides_land_the_vehicle_during_the_third() -> None:
    # 0.3 s silences every 2 s: at most 30 % of a 1 s window lost, below the 50 % that lands.
    monitor, findings = _fly(_bursts(2.0, 0.3), 8.0)
    summary = monitor.summary()["vehicles"]["uav1"]
    assert summary["worst_window_loss_fraction"] < POLICY.land_fraction
    landings = [(t, f) for t, f in findings if f.land]
    assert len(landings) == 1 and "link outages: 3 within 10 s" in landings[0][1].text
    # During the third silence (5.0–5.3 s), once it has lasted outage_s: not after it ends.
    assert 5.0 + OUTAGES.outage_s - TICK_S <= landings[0][0] < 5.3
    outage_reports = [f.text for _, f in findings if "link outage:" in f.text]
    assert outage_reports == ["uav1: link outage: no telemetry for 0.25 s (land at 3 within 10 s)"]
    assert summary["outages"] == 4 and summary["landed_by_policy"]
    assert 0.28 <= summary["longest_outage_s"] <= 0.3 + TICK_S


def test_those_silences_are_landed_by_the_outage_rule_not_by_the_loss_fraction() -> None:
    # With outages_to_land beyond what 8 s can hold, nothing else lands them.
    lenient = LinkPolicy(warn_fraction=0.1, land_fraction=0.5, window_s=1.0,
                         outages=OutagePolicy(outage_s=0.25, outages_to_land=20, age_warn_s=0.15,
                                              age_land_s=0.25, window_s=1.0))
    _, findings = _fly(_bursts(2.0, 0.3), 8.0, policy=lenient)
    assert not any(f.land for _, f in findings)


def test_outages_further_apart_than_the_outage_window_are_reported_but_not_landed() -> None:
    period_s = OUTAGE_WINDOW_S / 2 + 0.5  # never three within the window
    monitor, findings = _fly(_bursts(period_s, 0.3), 1.0 + 4 * period_s)
    assert not any(f.land for _, f in findings)
    assert monitor.summary()["vehicles"]["uav1"]["outages"] == 4
    # Reported only when none came in the outage window before: the first; each later one has
    # its predecessor within the window.
    assert [round(t, 2) for t, f in findings if "link outage:" in f.text] == [1.24]


def test_independent_loss_and_a_clean_link_have_no_outages() -> None:
    rng = random.Random(4)
    monitor, findings = _fly(lambda t: rng.random() < 0.4, 30.0)
    summary = monitor.summary()["vehicles"]["uav1"]
    # (The loss policy may well land this link; the outage rules must not.)
    assert summary["outages"] == 0 and not any("outage" in f.text or "telemetry" in f.text for _, f in findings)
    assert summary["worst_window_mean_age_s"] < OUTAGES.age_warn_s
    monitor, findings = _fly(lambda t: False, 10.0)
    assert findings == [] and monitor.summary()["vehicles"]["uav1"]["window_mean_age_s"] == 0.0


def test_a_vehicle_the_policy_does_not_fly_is_neither_reported_nor_landed() -> None:
    monitor, findings = _fly(_bursts(2.0, 0.3), 8.0, flying=False)
    assert not any("outage" in f.text for _, f in findings)
    assert monitor.summary()["vehicles"]["uav1"]["outages"] == 0


def _ages(tracker: OutageTracker, ages: Callable[[float], float], start_s: float, seconds: float,
          flying: bool = True) -> list[tuple[float, str, bool]]:
    found = []
    for tick in range(int(round(seconds / TICK_S))):
        now = start_s + tick * TICK_S
        found += [(now, text, land) for text, land in tracker.update(now, ages(now), flying)]
    return found


def _stream_age(delay_s: float) -> Callable[[float], float]:
    """The age of a 25 Hz stream whose samples arrive ``delay_s`` late, seen at 50 Hz ticks:
    ``delay_s`` (a sample arrived: the floor) and one tick more on alternate ticks."""
    return lambda t: delay_s + TICK_S * (round(t / TICK_S) % 2)


def test_old_telemetry_is_reported_landed_and_reported_recovered() -> None:
    tracker = OutageTracker("uav2", AGE_POLICY)
    assert _ages(tracker, _stream_age(0.0), 0.0, 2.0) == []
    warned = _ages(tracker, _stream_age(0.17), 2.0, 2.0)  # floor 0.17 s: above the 0.15 s warning
    assert len(warned) == 1 and not warned[0][2]
    assert warned[0][1].startswith("uav2: link telemetry old: 0.15 s on average over the last 1 s (warn at 0.15 s)")
    landed = _ages(tracker, _stream_age(0.26), 4.0, 3.0)  # floor 0.26 s: above the 0.25 s landing
    assert landed and all(land for _, _, land in landed)
    assert "s old on average over the last 1 s (land at 0.25 s): it cannot hold the formation" in landed[0][1]
    recovered = [found for found in _ages(tracker, _stream_age(0.0), 7.0, 2.0) if not found[2]]
    assert len(recovered) == 1 and recovered[0][1].startswith("uav2: link telemetry recovered: 0.07 s old")
    summary = tracker.summary()
    assert summary["outages"] == 0 and 0.259 <= summary["worst_window_mean_age_s"] <= 0.261


def test_a_stream_slower_than_the_ticks_is_not_an_outage_and_its_floor_is_its_delay() -> None:
    tracker = OutageTracker("uav1", OUTAGES)
    assert _ages(tracker, _stream_age(0.1), 0.0, 3.0) == []
    assert tracker.outages == 0 and abs(tracker.mean_age_s - 0.1) < 1e-9  # type: ignore[operator]


def test_an_outage_is_silence_not_age_a_delayed_stream_with_short_gaps_has_none() -> None:
    # Samples 0.2 s old when they arrive, one every 0.12 s: the age reaches 0.3 s, past the
    # 0.25 s outage, but the link is never silent for more than 0.1 s.
    tracker = OutageTracker("uav1", OUTAGES)
    _ages(tracker, lambda t: 0.2 + TICK_S * (round(t / TICK_S) % 6), 0.0, 5.0)
    assert tracker.outages == 0 and abs(tracker.floor_s - 0.2) < 1e-9


def test_age_is_judged_only_over_a_whole_window_and_not_before_the_first_sample() -> None:
    tracker = OutageTracker("uav1", AGE_POLICY)
    assert _ages(tracker, lambda t: float("inf"), 0.0, 2.0) == []
    assert _ages(tracker, _stream_age(0.24), 2.0, OUTAGES.window_s - TICK_S) == []
    assert tracker.mean_age_s is None


@pytest.mark.parametrize("window_s", [1.0, 0.2])
def test_one_outage_that_ends_in_the_staleness_watchdog_is_reported_once_and_not_landed(window_s: float) -> None:
    # Silent from 1 s until the 0.5 s telemetry timeout: the age climbs to 0.5 s, so its mean
    # over a 0.2 s window would pass the 0.25 s age landing; the floor stays where it was.
    tracker = OutageTracker("uav1", dataclasses.replace(OUTAGES, window_s=window_s))
    found = _ages(tracker, lambda t: max(0.0, t - 1.0), 0.0, 1.5 + TICK_S)
    assert [(text, land) for _, text, land in found] == [
        ("uav1: link outage: no telemetry for 0.25 s (land at 3 within 10 s)", False)]
