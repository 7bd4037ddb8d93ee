"""The ``ardupilot`` inner loop: hand-derived checks of its pieces. The differential tests
against the real ArduCopter 4.7.0-dev SITL (step responses, thrust step, mode sequence, both
thrust semantics, GUID_TIMEOUT) are in ``tests/test_real_ardupilot.py``, with the other tests
that start real SITL."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.step_response import StepFigures, step_figures
from ftf_offboard.laws.thrust import STANDARD_GRAVITY_MPS2
from ftf_offboard.model import QuadState
from ftf_offboard.sim.ardupilot_inner import (
    TILT_DEAD_TIME_S,
    TILT_LAG_S,
    YAW_DEAD_TIME_S,
    YAW_LAG_S,
    ArduCopterInnerLoop,
    collective_thrust_n,
)

DT_S = 0.001


def _step(axis: int, size_rad: float, duration_s: float = 2.0) -> StepFigures:
    state = QuadState.at_rest(np.array([[0.0, 0.0, 10.0]]), yaw=0.0)
    loop = ArduCopterInnerLoop(1, state.euler, round(1 / DT_S))
    target = np.zeros((1, 3))
    target[0, axis] = size_rad
    loop.set_desired(target, state.euler[:, 2])
    times, values = [], []
    for k in range(round(duration_s / DT_S)):
        loop.step(state, np.array([True]), DT_S)
        times.append((k + 1) * DT_S)
        values.append(state.euler[0, axis])
    return step_figures(np.array(times), np.array(values), 0.0, size_rad, duration_s)


@pytest.mark.parametrize(("axis", "dead", "lag"), [(0, TILT_DEAD_TIME_S, TILT_LAG_S), (1, TILT_DEAD_TIME_S, TILT_LAG_S),
                                                   (2, YAW_DEAD_TIME_S, YAW_LAG_S)])
def test_a_step_is_the_dead_time_then_the_first_order_lag(axis: int, dead: float, lag: float) -> None:
    """10/63/90 % at d + 0.105 T, d + T, d + 2.303 T; no overshoot, no steady-state error."""
    figures = _step(axis, math.radians(10.0))
    assert figures.t10_s == pytest.approx(dead + 0.105 * lag, abs=2e-3)
    assert figures.t63_s == pytest.approx(dead + lag, abs=2e-3)
    assert figures.t90_s == pytest.approx(dead + 2.303 * lag, abs=3e-3)
    assert figures.overshoot < 0.002 and figures.steady_state == pytest.approx(1.0, abs=0.01)


def test_motors_off_leave_the_attitude_alone_and_the_hover_thrust_holds_the_weight() -> None:
    state = QuadState.at_rest(np.array([[0.0, 0.0, 0.0]]), yaw=0.0)
    loop = ArduCopterInnerLoop(1, state.euler, 1000)
    loop.set_desired(np.array([[0.3, 0.0, 0.0]]), state.euler[:, 2])
    for _ in range(500):
        loop.step(state, np.array([False]), DT_S)
    assert state.euler[0, 0] == 0.0
    hover = np.array([0.369])
    assert collective_thrust_n(hover, 1.5, STANDARD_GRAVITY_MPS2, hover)[0] == pytest.approx(1.5 * STANDARD_GRAVITY_MPS2)
    assert collective_thrust_n(np.array([0.0]), 1.5, STANDARD_GRAVITY_MPS2, hover)[0] == 0.0
