"""Section 4 of the paper reproduced in a pure simulation (docs/paper.md).

- :mod:`.scenario`: the scenario, every parameter, :func:`run_paper` and the summaries;
- :mod:`.closed_loop`: :func:`simulate_closed_loop`, the whole cascade in one process;
- :mod:`.sweep`: Figure 7, the convergence time against X(0) on double integrators;
- :mod:`.figures`, :mod:`.report`: the PNG figures, results.json and results.md;
- :mod:`.cli`: ``ftf-offboard paper --out DIR``.

The scenario's names and the simulators are re-exported here; figures and report are not
(they import matplotlib).
"""

from ftf_offboard.paper.closed_loop import (
    ClosedLoopResult,
    select_vehicles,
    simulate_closed_loop,
)
from ftf_offboard.paper.scenario import (
    CONVERGENCE_THRESHOLDS_M,
    OBSERVER_THRESHOLD_RADPS2,
    OPEN_CHOICES,
    PAPER_GRAPH,
    PAPER_INITIAL_POSITIONS_M,
    PAPER_OFFSETS_M,
    PaperRun,
    PaperSetup,
    closed_loop_summary,
    literal_summary,
    observer_summary,
    paper_initial_error_sum,
    run_paper,
    sweep_ratio,
)
from ftf_offboard.paper.sweep import SweepRow, convergence_sweep, initial_error_sum

__all__ = [
    "CONVERGENCE_THRESHOLDS_M",
    "OBSERVER_THRESHOLD_RADPS2",
    "OPEN_CHOICES",
    "PAPER_GRAPH",
    "PAPER_INITIAL_POSITIONS_M",
    "PAPER_OFFSETS_M",
    "ClosedLoopResult",
    "PaperRun",
    "PaperSetup",
    "SweepRow",
    "closed_loop_summary",
    "convergence_sweep",
    "initial_error_sum",
    "literal_summary",
    "observer_summary",
    "paper_initial_error_sum",
    "run_paper",
    "select_vehicles",
    "simulate_closed_loop",
    "sweep_ratio",
]
