"""The supervisor's real control tick at 100, 200 and 400 vehicles, 50 Hz, fed by the built-in
simulator over real UDP.

Each size is one grid flight of :mod:`e2e_grid` (``ftf-offboard sim --lockstep
--vehicles-per-target-port 200 --pack-datagrams`` and ``ftf-offboard fly --clock vehicle``, two
processes): the tick measured is ``Flight._tick`` itself — sequencer and watchdogs, link
quality, compensation, the law on the whole fleet, the guard, every SET_ATTITUDE_TARGET packed,
sent and logged to its ``.tlog``, the CSV rows, the run.json checkpoint — as the flight records
it in ``run.json`` (``tick_cost_ms``: wall time, and the thread's CPU time, which preemption on a
loaded machine does not inflate). The receive path runs between ticks and shows in ``fly``'s
CPU per control period. Issue 10's target: 400 vehicles with the formation's tick p99 below
10 ms (half the period).

Every figure is also printed as a ratio to a baseline measured in the same process (one pymavlink
decode of one LOCAL_POSITION_NED frame), and the tick's CPU per vehicle, so that loaded runs compare.
Run: ``PYTHONPATH=. python3 benchmarks/supervisor_scale.py [--sizes 100 200 400] [--duration 4]``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from e2e_grid import baseline_decode_s, fly  # noqa: E402

RATE_HZ = 50.0
PHASES = ("formation", "all")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 200, 400])
    parser.add_argument("--duration", type=float, default=4.0, help="mission duration_s (formation phase)")
    args = parser.parse_args()
    baseline = baseline_decode_s()
    print(f"baseline: one pymavlink decode of LOCAL_POSITION_NED = {baseline * 1e6:.2f} µs; "
          f"load average {os.getloadavg()[0]:.2f}")
    header = (f"{'n':>5} | {'phase':>9} | {'ticks':>6} | {'tick p50 ms':>11} | {'tick p99 ms':>11} | {'max ms':>7} | "
              f"{'CPU p50 ms':>10} | {'CPU p99 ms':>10} | {'CPU p99 / n µs':>14} | {'CPU p99 / baseline':>18} | "
              f"{'fly CPU / period ms':>19} | {'exit':>4}")
    print(header)
    print("-" * len(header))
    for n in args.sizes:
        result = fly(n, math.ceil(math.sqrt(n)), args.duration, "px4")
        periods = result.flown_s * RATE_HZ
        if result.exit_code != 0:
            print(f"{n:>5} | fly exit {result.exit_code}: {result.outcome}")
        for phase in PHASES:
            cost = result.tick_cost_ms.get(phase)
            if cost is None:
                print(f"{n:>5} | {phase:>9} | no ticks recorded (fly exit {result.exit_code})")
                continue
            print(f"{n:>5} | {phase:>9} | {cost['ticks']:>6} | {cost['p50']:>11.2f} | {cost['p99']:>11.2f} | "
                  f"{cost['max']:>7.1f} | {cost['cpu_p50']:>10.2f} | {cost['cpu_p99']:>10.2f} | "
                  f"{cost['cpu_p99'] / n * 1e3:>14.1f} | {cost['cpu_p99'] / 1e3 / baseline:>17.0f}× | "
                  f"{result.fly_cpu_s / periods * 1e3 if periods else math.nan:>19.2f} | {result.exit_code:>4}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print(f"(target: n = 400, formation tick p99 < {500 / RATE_HZ:g} ms; fly's CPU per period includes its start-up "
          "and the receive path of PX4's default streams)")


if __name__ == "__main__":
    main()
