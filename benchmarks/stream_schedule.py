"""The simulator's telemetry scheduling alone: ``pop_due`` of 100 links, polled once per 20 ms
lockstep period, with PX4's default onboard streams and ATTITUDE and LOCAL_POSITION_NED at the
supervisor's 50 Hz (about 5.3 messages due per link and period): each link with its own
``StreamSchedule``, and all of them sharing one (``SharedStreamSchedule`` through a
``LinkSchedule`` each, as the simulator's links opened together do), in the same process.

Printed per period of the fleet, as µs and as a ratio to a baseline measured in the same
process (one pymavlink pack of one ATTITUDE message, as in ``benchmarks/sim.py``); best of
``--repeats`` runs, since the machine is shared.

Run: ``PYTHONPATH=. python3 benchmarks/stream_schedule.py [--links 100] [--periods 2000]``.
"""

from __future__ import annotations

import argparse
import time

from pymavlink.dialects.v20 import common as mavlink

from benchmarks.sim import baseline_pack_us
from ftf_offboard.sim.streams import (
    ONBOARD_RATES_HZ,
    LinkSchedule,
    SharedStreamSchedule,
    StreamSchedule,
)

PERIOD_US = 20_000
"""The lockstep period at the supervisor's 50 Hz, µs."""


def poll_fleet_s(links: int, periods: int, shared: bool) -> tuple[float, float]:
    """Seconds per period to poll every link's schedule, and messages due per link and period."""
    schedules: list[StreamSchedule] | list[LinkSchedule]
    if shared:
        one = SharedStreamSchedule(ONBOARD_RATES_HZ, now_us=0)
        for message_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            one.schedule.set_interval(message_id, PERIOD_US, now_us=0)
        schedules = [LinkSchedule(one) for _ in range(links)]
    else:
        schedules = [StreamSchedule(ONBOARD_RATES_HZ, now_us=0) for _ in range(links)]
        for schedule in schedules:
            for message_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                schedule.set_interval(message_id, PERIOD_US, now_us=0)
    due = 0
    start = time.perf_counter()
    for period in range(1, periods + 1):
        now_us = period * PERIOD_US
        for schedule in schedules:
            due += len(schedule.pop_due(now_us))
    return (time.perf_counter() - start) / periods, due / periods / links


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--links", type=int, default=100)
    parser.add_argument("--periods", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    baseline = baseline_pack_us() * 1e-6
    print(f"baseline: pymavlink pack of one ATTITUDE = {baseline * 1e6:.2f} µs")
    print(f"{'schedules':>10} {'links':>6} {'messages due per link':>22} {'µs per period':>14} {'µs per link':>12} "
          f"{'period × baseline':>18} {'÷ own':>6}")
    own_s = 0.0
    for shared in (False, True):
        best, due = min(poll_fleet_s(args.links, args.periods, shared) for _ in range(args.repeats))
        own_s = own_s or best
        print(f"{'shared' if shared else 'own':>10} {args.links:>6} {due:>22.2f} {best * 1e6:>14.1f} "
              f"{best * 1e6 / args.links:>12.2f} {best / baseline:>18.1f} {best / own_s:>6.2f}")


if __name__ == "__main__":
    main()
