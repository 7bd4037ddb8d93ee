"""The live convergence monitor: a formation that does not converge is reported as it happens.

Two checks run every formation tick, on what the tick itself computed (no extra telemetry):

- **deadline**: from formation time ``deadline_s`` on (``check`` predicts how soon the
  formation of a config converges), max‖e_i‖ averaged over the last ``saturation_window_s``
  must be within ``tolerance_m`` (one late sample on a loaded machine is no divergence);
- **bang-bang at the tilt limit**: a vehicle whose limited command sits on the tilt limit for
  more than ``saturation_fraction`` of the last ``saturation_window_s`` *and* swings across
  from the limit to the limit (a command on the limit turned by more than 90° from the last
  command that was on the limit) at least :data:`MIN_REVERSALS` times in that window is in the
  limit cycle of a loop too fast for its autopilot's inner loop. A command held on the limit in
  one direction (a large start error closing, as in the paper's Section 4) is no cycle and is
  left alone, and so is one that leaves the limit and then jitters about zero while the
  vehicle brakes (small commands turning by more than 90° tick to tick are no swing).

- **observer at its cap**: the translational observer's estimate held at its cap on some axis
  for a whole saturation window means the inner-loop model does not match the vehicle (a
  preset for another autopilot, or the paper's simulated loop flown with PX4's): the estimate
  is then feedback on a wrong model, not a disturbance.

Each finding is an event once; with ``action = "land"`` it also ends the flight as a failure
(every vehicle lands), so a bad tuning never flies 60 s of bang-bang.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ftf_offboard.config import ConvergenceMonitorConfig
from ftf_offboard.laws.thrust import STANDARD_GRAVITY_MPS2

TILT_LIMIT_MARGIN_RAD = math.radians(0.5)
"""A commanded tilt within this of the limit counts as on the limit, rad."""
MIN_REVERSALS = 4
"""Swings of the horizontal command from the limit across to the limit (> 90° from the last
command on the limit) in one window that make a saturated command a limit cycle: PX4's 1.26 Hz
cycle swings 5 times in 2 s, a large start error overshooting once or twice (the paper's
Section 4) is no cycle."""


class ConvergenceMonitor:
    """Watches the formation phase of one flight.

    Args:
        config: thresholds and action (``[safety.convergence]``).
        count: fleet size.
        max_tilt_rad: the tilt limit the commands are clipped to.
        period_s: control period, s (sizes the saturation window).
        report: called with a one-line finding and whether the flight must land.
    """

    def __init__(self, config: ConvergenceMonitorConfig, count: int, max_tilt_rad: float,
                 period_s: float, report: Callable[[str, bool], None]) -> None:
        self.config = config
        self._tilt_threshold = max_tilt_rad - TILT_LIMIT_MARGIN_RAD
        self._window = max(1, round(config.saturation_window_s / period_s))
        self._saturated = np.zeros((self._window, count), dtype=bool)
        self._reversed = np.zeros((self._window, count), dtype=bool)
        self._last_on_limit = np.zeros((count, 2))
        """Each vehicle's last horizontal command that was on the tilt limit (zero before one)."""
        self._ticks = 0
        self._report = report
        self.findings: list[str] = []
        self._deadline_reported = False
        self._saturation_reported = np.zeros(count, dtype=bool)
        self._capped = np.zeros((self._window, count), dtype=bool)
        self._errors = np.zeros(self._window)
        self._cap_reported = np.zeros(count, dtype=bool)

    def observe(self, tau_s: float, vehicles: np.ndarray, names: list[str], errors: np.ndarray,
                mu_limited: np.ndarray, disturbance_capped: np.ndarray | None = None) -> None:
        """One formation tick at formation time ``tau_s``: ``errors`` e_i, ``mu_limited``
        (the accelerations commanded after the limits) and ``disturbance_capped`` (the
        observer's estimate at its cap on some axis), rows = ``vehicles``."""
        if vehicles.size == 0:
            return
        specific_thrust = mu_limited.copy()
        specific_thrust[:, 2] += STANDARD_GRAVITY_MPS2  # the g the controller's tilt limit was applied with
        tilt = np.arctan2(np.hypot(specific_thrust[:, 0], specific_thrust[:, 1]), specific_thrust[:, 2])
        row = self._ticks % self._window
        horizontal = specific_thrust[:, :2]
        on_limit = tilt >= self._tilt_threshold
        self._saturated[row] = False
        self._saturated[row, vehicles] = on_limit
        self._capped[row] = False
        if disturbance_capped is not None:
            self._capped[row, vehicles] = disturbance_capped
        self._reversed[row] = False
        self._reversed[row, vehicles] = on_limit & (np.einsum("ij,ij->i", horizontal, self._last_on_limit[vehicles]) < 0.0)
        self._last_on_limit[vehicles[on_limit]] = horizontal[on_limit]
        self._ticks += 1
        if self._ticks >= self._window:
            fraction = self._saturated.mean(axis=0)
            cycling = (fraction > self.config.saturation_fraction) & (self._reversed.sum(axis=0) >= MIN_REVERSALS)
            for vehicle in np.flatnonzero(cycling):
                if not self._saturation_reported[vehicle]:
                    self._saturation_reported[vehicle] = True
                    self._find(f"{tau_s:.1f} s into the formation: {names[vehicle]} commanded at the tilt limit "
                               f"{100 * fraction[vehicle]:.0f} % of the last {self.config.saturation_window_s:g} s "
                               f"and swinging across (a limit cycle against the autopilot's inner loop: lower kp/kd, see check)")
            for vehicle in np.flatnonzero(self._capped.all(axis=0) & ~self._cap_reported):
                self._cap_reported[vehicle] = True
                self._find(f"{tau_s:.1f} s into the formation: {names[vehicle]}'s disturbance estimate held at its cap "
                           f"for {self.config.saturation_window_s:g} s (the [control.inner_loop] model does not match "
                           f"this vehicle)")
        self._errors[row] = float(np.linalg.norm(errors, axis=1).max()) if np.isfinite(errors).all() else math.inf
        if tau_s < self.config.deadline_s or self._deadline_reported or self._ticks < self._window:
            return
        error = float(self._errors.mean())
        if error > self.config.tolerance_m:
            self._deadline_reported = True
            self._find(f"formation not within {self.config.tolerance_m:g} m after {self.config.deadline_s:g} s "
                       f"(max error {error:.2f} m over the last {self.config.saturation_window_s:g} s)")

    def _find(self, text: str) -> None:
        self.findings.append(text)
        self._report(text, self.config.action == "land")
