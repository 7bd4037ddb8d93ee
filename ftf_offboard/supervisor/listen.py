"""Hear a config's vehicles for a bounded time and say where they are, without flying them.

``ftf-offboard check --live`` uses it to print the slot assignment and the separations from
the vehicles' own positions. The links are opened as the supervisor opens them
(:class:`~ftf_offboard.supervisor.links.Links`: one endpoint per connection, vehicles told apart
by system id and fixed to the address of their first heartbeat, signatures checked) into the
supervisor's :class:`~ftf_offboard.supervisor.state.FleetState`, so a position is in the same
formation frame the flight would use: LOCAL_POSITION_NED plus each vehicle's configured
``origin_enu_m``, or the origin measured from its GLOBAL_POSITION_INT against the config's
``[origin]`` (or the first global position heard).

The only thing sent is what the supervisor's connect phase sends first: the autopilot
adapter's SET_MESSAGE_INTERVAL requests for LOCAL_POSITION_NED and ATTITUDE (and
GLOBAL_POSITION_INT for ArduPilot, which streams nothing unasked). No mode change, no arming.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass

import numpy as np

from ftf_offboard.config import FlightConfig
from ftf_offboard.supervisor.autopilot import autopilot_named
from ftf_offboard.supervisor.clock import WallClock
from ftf_offboard.supervisor.links import Links
from ftf_offboard.supervisor.state import FleetState

POLL_PERIOD_S = 0.05
"""How often the wait looks whether every vehicle has been placed, s."""
STREAM_REQUEST_PERIOD_S = 1.0
"""How often the stream requests are repeated to a vehicle heard but not yet placed, s."""


@dataclass(frozen=True)
class HeardVehicles:
    """What one bounded listen found.

    Attributes:
        positions_enu_m: ``(n, 3)`` each vehicle's position in the formation frame, ENU metres
            (NaN where ``placed`` is False).
        placed: ``(n,)`` True where a heartbeat, LOCAL_POSITION_NED, ATTITUDE and the local
            origin (configured or from GLOBAL_POSITION_INT) were all heard.
        heartbeat: ``(n,)`` True where at least a heartbeat was heard.
        listened_s: wall time spent listening, s.
        missing: per vehicle, what was not heard ("" where placed).
    """

    positions_enu_m: np.ndarray
    placed: np.ndarray
    heartbeat: np.ndarray
    listened_s: float
    missing: tuple[str, ...]


def _missing(state: FleetState, links: Links, config: FlightConfig, vehicle: int) -> str:
    """What ``vehicle`` has not sent yet, as the supervisor's connect phase would say it."""
    if state.heartbeats[vehicle] == 0:
        v = config.vehicles[vehicle]
        hint = links.connection_hint(vehicle) or links.signing_hint(vehicle)
        return f"no heartbeat from system {v.system_id} on {v.url}" + (f"; {hint}" if hint else "")
    if not np.isfinite(state.sample_clock_s[vehicle]):
        return "no LOCAL_POSITION_NED and ATTITUDE"
    if not state.origin_known[vehicle]:
        return "no GLOBAL_POSITION_INT to place its local origin (configure origin_enu_m)"
    return ""


async def listen(config: FlightConfig, wait_s: float) -> HeardVehicles:
    """Listen to every vehicle of ``config`` until each one is placed or ``wait_s`` of wall
    time has passed, whichever comes first. Raises UsageError naming the vehicle and URL when
    a link cannot be opened."""
    state = FleetState([autopilot_named(v.autopilot) for v in config.vehicles], WallClock(), config.origin,
                       [v.origin_enu_m for v in config.vehicles])
    links = await Links.open(config.vehicles, state)
    period_s = 1.0 / config.control_rate_hz
    last_request_s = np.full(state.count, -np.inf)
    started = time.monotonic()
    try:
        while True:
            now = time.monotonic()
            placed = state.has_position()
            if placed.all() or now - started >= wait_s:
                break
            for i in np.flatnonzero(~placed):
                if links.is_reachable(int(i)) and now - last_request_s[i] >= STREAM_REQUEST_PERIOD_S:
                    last_request_s[i] = now
                    for message_id in state.autopilots[i].streamed_messages:
                        links.request_interval(int(i), message_id, period_s)
            await asyncio.sleep(POLL_PERIOD_S)
        positions = np.where(placed[:, None], state.positions_enu(), np.nan)
        missing = tuple(_missing(state, links, config, i) for i in range(state.count))
        return HeardVehicles(positions, placed.copy(), state.heartbeats > 0, time.monotonic() - started, missing)
    finally:
        links.close()
