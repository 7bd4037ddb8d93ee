"""The live status a person reads at a glance: phase, formation error, and per vehicle its role,
mode, armed state, link age and (once measured) the fraction of its frames lost.

On a terminal the block is redrawn in place a few times a second; anywhere else (a pipe, a log,
the demo's captured output) one compact line is printed every few seconds of flight time and
at every phase change, so a log stays short and still shows progress.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TextIO

REDRAW_INTERVAL_WALL_S = 0.2
"""Terminal redraw period, wall seconds."""
LINE_INTERVAL_S = 5.0
"""Without a terminal, one status line per this many seconds of flight time."""


@dataclass(frozen=True)
class VehicleLine:
    """One vehicle's row of the display."""

    name: str
    role: str
    mode: str
    armed: bool
    link_age_s: float
    altitude_m: float
    link_loss: float | None = None
    """Fraction of its frames lost over the link-quality window (None: not measured yet)."""


def _age_text(age_s: float) -> str:
    return "never" if not math.isfinite(age_s) else f"{age_s:5.2f}s"


def _loss_text(loss: float | None) -> str:
    return "" if loss is None else f" loss {loss:4.0%}"


def render_block(time_s: float, phase: str, formation_error_m: float | None,
                 vehicles: list[VehicleLine]) -> list[str]:
    """The multi-line display: a header, then one line per vehicle."""
    error = "-" if formation_error_m is None else f"{formation_error_m:.3f} m"
    lines = [f"t {time_s:7.2f} s   phase {phase.upper():<9}   max formation error {error}"]
    for v in vehicles:
        lines.append(f"  {v.name:<10} {v.role:<9} {v.mode:<12} {'ARMED' if v.armed else 'disarmed':<8} "
                     f"link {_age_text(v.link_age_s)}{_loss_text(v.link_loss)}  z {v.altitude_m:6.2f} m")
    return lines


def render_line(time_s: float, phase: str, formation_error_m: float | None,
                vehicles: list[VehicleLine]) -> str:
    """The one-line form: ``t 12.00 s formation err 0.041 m | uav1 OFFBOARD armed 0.02s | ...``."""
    error = "" if formation_error_m is None else f" err {formation_error_m:.3f} m"
    parts = [f"{v.name} {v.mode}{' armed' if v.armed else ''} {_age_text(v.link_age_s).strip()}"
             + ("" if v.link_loss is None or v.link_loss < 0.005 else f" loss {v.link_loss:.0%}")
             + ("" if v.role == "commanded" else f" ({v.role})") for v in vehicles]
    return f"t {time_s:7.2f} s {phase}{error} | " + " | ".join(parts)


class StatusDisplay:
    """Writes the status to ``stream``, redrawing in place when it is a terminal."""

    def __init__(self, stream: TextIO, enabled: bool = True) -> None:
        self.stream = stream
        self.enabled = enabled
        self.interactive = enabled and stream.isatty()
        self._drawn_lines = 0
        self._last_wall = -math.inf
        self._last_line_time = -math.inf
        self._last_phase = ""

    def update(self, time_s: float, phase: str, formation_error_m: float | None,
               vehicles: list[VehicleLine] | Callable[[], list[VehicleLine]]) -> None:
        """Show the current state (rate-limited). ``vehicles`` may be a function giving the
        lines, called only when they are drawn (a large fleet's lines cost more than the tick
        that would throw them away)."""
        if not self.enabled:
            return
        phase_changed = phase != self._last_phase
        self._last_phase = phase
        if self.interactive:
            now = time.monotonic()
            if not phase_changed and now - self._last_wall < REDRAW_INTERVAL_WALL_S:
                return
            self._last_wall = now
            lines = render_block(time_s, phase, formation_error_m, vehicles() if callable(vehicles) else vehicles)
            up = f"\x1b[{self._drawn_lines}F" if self._drawn_lines else ""
            self.stream.write(up + "".join(f"\x1b[2K{line}\n" for line in lines))
            self._drawn_lines = len(lines)
        else:
            if not phase_changed and time_s - self._last_line_time < LINE_INTERVAL_S:
                return
            self._last_line_time = time_s
            self.stream.write(render_line(time_s, phase, formation_error_m,
                                          vehicles() if callable(vehicles) else vehicles) + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        """Print an event line (above the live block on a terminal)."""
        if not self.enabled:
            return
        if self.interactive and self._drawn_lines:
            self.stream.write(f"\x1b[{self._drawn_lines}F\x1b[J")
            self._drawn_lines = 0
        self.stream.write(text + "\n")
        self.stream.flush()
