"""``ftf-offboard check --live``: the report's slot assignment and separations from where the
vehicles are, heard over their links (:mod:`ftf_offboard.supervisor.listen`).

The slots are assigned as the supervisor assigns them at the formation's start
(:func:`ftf_offboard.slots.assign_slots` on p_d(0) + Δ_k − Δ̄), from the positions the
vehicles will hover at: where they are now, raised by the takeoff's common climb (the takeoff
keeps their horizontal layout). A common shift changes no pairing, only the squared travel.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ftf_offboard.config import FlightConfig
from ftf_offboard.slots import assign_slots, closest_pair, nearest_separation, slot_points
from ftf_offboard.supervisor.listen import HeardVehicles
from ftf_offboard.supervisor.sequencer import TAKEOFF_MIN_CLIMB_M

DEFAULT_LIVE_WAIT_S = 5.0
"""How long ``check --live`` listens at most, s (the built-in simulator and PX4 SITL are heard
within about a second; ArduPilot streams only once asked)."""
MAX_LIVE_WAIT_S = 120.0
"""Longest wait ``--live`` accepts, s."""


def _vector(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:+.3f}" for x in v) + ")"


def takeoff_climb_m(config: FlightConfig, positions_enu_m: np.ndarray) -> float:
    """The climb every vehicle makes in the takeoff from ``positions_enu_m`` (n, 3), m: up to
    the takeoff altitude from the lowest one, at least TAKEOFF_MIN_CLIMB_M (as the sequencer)."""
    return max(config.takeoff_altitude_m - float(positions_enu_m[:, 2].min()), TAKEOFF_MIN_CLIMB_M)


def live_lines(config: FlightConfig, heard: HeardVehicles, wait_s: float) -> Iterator[str]:
    """The ``--live`` section of the report: each vehicle's position and nearest neighbour, the
    closest pair against ``safety.min_separation_m``, and who takes which slot."""
    names = config.names
    count = int(heard.placed.sum())
    yield (f"live: {count} of {len(names)} vehicles placed within {wait_s:g} s (listened {heard.listened_s:.1f} s; "
           "formation frame, ENU m: x East, y North, z Up):")
    placed = np.flatnonzero(heard.placed)
    distances, neighbours = nearest_separation(heard.positions_enu_m[placed])
    nearest = {int(i): (float(d), int(placed[j])) for i, d, j in zip(placed, distances, neighbours) if j >= 0}
    for i, name in enumerate(names):
        if not heard.placed[i]:
            yield f"  {name}: not placed ({heard.missing[i]})"
            continue
        line = f"  {name}: {_vector(heard.positions_enu_m[i])}"
        if i in nearest:
            line += f"; nearest {names[nearest[i][1]]} at {nearest[i][0]:.2f} m"
        yield line
    if placed.size >= 2:
        yield _separation_line(config, heard.positions_enu_m[placed], [names[i] for i in placed])
    yield _slot_line(config, heard)


def _separation_line(config: FlightConfig, positions_enu_m: np.ndarray, names: list[str]) -> str:
    distance, i, j = closest_pair(positions_enu_m)
    limit = config.safety.min_separation_m
    verdict = "clear" if distance >= limit else (
        f"TOO CLOSE: they take off in this layout, so the separation check will "
        f"{'land the formation' if config.safety.separation_action == 'land' else 'report it'}")
    return f"  closest pair: {names[i]}–{names[j]} {distance:.2f} m apart (safety.min_separation_m = {limit:g}: {verdict})"


def _slot_line(config: FlightConfig, heard: HeardVehicles) -> str:
    if not config.assign_slots:
        return "  slots: as configured (formation.assign_slots = false)"
    if not heard.placed.all():
        unplaced = ", ".join(n for n, ok in zip(config.names, heard.placed) if not ok)
        return f"  slots: not assigned here, not every vehicle was placed ({unplaced})"
    climb = takeoff_climb_m(config, heard.positions_enu_m)
    hover = heard.positions_enu_m + (0.0, 0.0, climb)
    assignment = assign_slots(hover, slot_points(config.offsets, config.leader.sample(0.0)[0]))
    names = config.names
    pairs = ", ".join(f"{name} → {names[k]}'s" for name, k in zip(names, assignment.slots))
    return (f"  slots from these positions after the takeoff's {climb:g} m climb (least total squared travel, "
            f"{assignment.squared_travel_m2:.3g} m² against {assignment.configured_squared_travel_m2:.3g} m² "
            f"as listed): {pairs}")


def unplaced_message(config: FlightConfig, heard: HeardVehicles, wait_s: float) -> str | None:
    """The one line for stderr when some vehicle was not placed (None: every one was)."""
    if heard.placed.all():
        return None
    if not heard.heartbeat.any():
        urls = ", ".join(dict.fromkeys(v.url for v in config.vehicles))
        return (f"check --live: no vehicle heard within {wait_s:g} s on {urls} "
                "(is the simulator or SITL running, and sending to these ports?)")
    missing = [f"{n} ({why})" for n, why, ok in zip(config.names, heard.missing, heard.placed) if not ok]
    return f"check --live: {len(missing)} of {len(config.names)} vehicles not placed within {wait_s:g} s: " + \
        "; ".join(missing)
