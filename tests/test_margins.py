"""Stability margins of the position loop (``ftf_offboard.margins``) against hand-derived values,
on both axes, and as ``check`` prints them."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from ftf_offboard.check import report_lines
from ftf_offboard.config import load_config
from ftf_offboard.laws.inner_loop import InnerLoopModel
from ftf_offboard.margins import HORIZONTAL_AXIS, VERTICAL_AXIS, loop_margins

REPO = Path(__file__).resolve().parents[1]
GRID_TOLERANCE = 0.01
"""The margins are read on a logarithmic grid of 1000 points per decade: 0.23 % apart."""


@pytest.mark.parametrize("eigenvalue, kd, delay_s", [(2.0, 1.5, 0.1), (0.5, 4.0, 0.05), (3.2, 2.0, 0.16)])
def test_an_integrator_behind_a_dead_time_has_the_textbook_margins(eigenvalue: float, kd: float,
                                                                   delay_s: float) -> None:
    # kp = 0, no lag, no hold, no prediction: L(s) = λ kd e^(−sτ) / s. |L| = 1 at ω_c = λ kd,
    # where the phase is −90° − ω_c τ; the phase reaches −180° at ω = π / (2τ).
    model = InnerLoopModel(delay_s=delay_s, tilt_time_constant_s=0.0, thrust_time_constant_s=0.0)
    margins = loop_margins(eigenvalue, 0.0, kd, model, 0.0, predict=False)
    crossover = eigenvalue * kd
    assert margins.crossover_rad_s == pytest.approx(crossover, rel=GRID_TOLERANCE)
    assert margins.phase_margin_deg == pytest.approx(90.0 - math.degrees(crossover * delay_s), rel=GRID_TOLERANCE)
    assert margins.phase_crossover_rad_s == pytest.approx(math.pi / (2.0 * delay_s), rel=GRID_TOLERANCE)
    assert margins.gain_margin == pytest.approx(math.pi / (2.0 * delay_s * crossover), rel=GRID_TOLERANCE)


def test_without_dead_time_or_lag_the_phase_never_reaches_minus_180() -> None:
    ideal = InnerLoopModel(0.0, 0.0, 0.0)
    margins = loop_margins(3.0, 2.0, 2.0, ideal, 0.0, predict=True)
    assert margins.gain_margin is None and margins.phase_margin_deg is not None and margins.phase_margin_deg > 0.0


def test_the_vertical_axis_uses_the_thrusts_dead_time_and_lag() -> None:
    model = InnerLoopModel(delay_s=0.1, tilt_time_constant_s=0.0, thrust_time_constant_s=0.0, thrust_delay_s=0.05)
    horizontal = loop_margins(2.0, 0.0, 1.0, model, 0.0, predict=False, axis=HORIZONTAL_AXIS)
    vertical = loop_margins(2.0, 0.0, 1.0, model, 0.0, predict=False, axis=VERTICAL_AXIS)
    assert vertical.gain_margin == pytest.approx(2.0 * horizontal.gain_margin, rel=GRID_TOLERANCE)
    lagged = InnerLoopModel(delay_s=0.05, tilt_time_constant_s=0.0, thrust_time_constant_s=0.2)
    assert (loop_margins(3.0, 2.0, 2.0, lagged, 0.02, False, VERTICAL_AXIS).gain_margin
            < loop_margins(3.0, 2.0, 2.0, lagged, 0.02, False, HORIZONTAL_AXIS).gain_margin)


def test_check_prints_both_axes_margins_and_names_an_unstable_one(tmp_path: Path) -> None:
    report = "\n".join(report_lines(load_config(REPO / "sitl" / "px4_sitl_3.toml", probe_ports=False)))
    assert "fastest mode with prediction: horizontal phase margin 37°, gain margin 1.53; vertical phase margin" in report
    assert "UNSTABLE" not in report
    text = (REPO / "sitl" / "px4_sitl_3.toml").read_text()
    slow_thrust = text.replace("[control.inner_loop]", "[control.inner_loop]\nthrust_delay_s = 0.3", 1)
    assert slow_thrust != text
    path = tmp_path / "slow_thrust.toml"
    path.write_text(slow_thrust)
    report = "\n".join(report_lines(load_config(path, probe_ports=False)))
    assert "UNSTABLE (vertical): expect a limit cycle at the tilt or thrust limit" in report
