"""The ``px4`` inner-loop personality: hand-derived checks of its pieces, its step response in a
pure numpy simulation, and (when the real binary is beside the repository) a differential test
against real PX4 v1.16 SIH flown by the same MAVLink client."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from benchmarks.inner_loop import PX4_SIH, measure_builtin, measure_real_px4
from benchmarks.step_response import StepFigures, step_figures
from ftf_offboard.laws.thrust import STANDARD_GRAVITY_MPS2
from ftf_offboard.model import QuadState
from ftf_offboard.frames import quaternion_from_euler
from ftf_offboard.sim.px4_inner import (
    ALLOCATION_GAIN,
    YAW_ALLOCATION_GAIN,
    Px4InnerGains,
    Px4InnerLoop,
    allocate,
    attitude_rate_setpoint,
    body_z_axis,
)
from ftf_offboard.sim.sih import AirframeArrays, SihAirframe, motor_forces, rigid_body_step

G = STANDARD_GRAVITY_MPS2
DT_S = 0.001
HEADING = math.pi / 2
STEP_RAD = math.radians(10.0)

MEASURED_BAND = {"t10_s": (0.07, 0.09), "t63_s": (0.17, 0.21), "t90_s": (0.22, 0.27), "overshoot": (0.06, 0.14)}
"""Around what real PX4 v1.16 SIH gave for a 10° roll step (0.081, 0.188, 0.247 s, 10 % overshoot;
docs/sim.md)."""


def _one(airframe: SihAirframe = SihAirframe()) -> AirframeArrays:
    return AirframeArrays([airframe])


def simulate_steps(targets: np.ndarray, duration_s: float, gains: Px4InnerGains = Px4InnerGains(),
                   disturbance_nm: np.ndarray = np.zeros(3), step_at_s: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Hover at the SIH hover thrust, then at ``step_at_s`` the attitude setpoint jumps to
    ``targets`` (ENU Euler); returns (times after the step s, Euler angles ``(K, 3)``)."""
    airframe = _one()
    hover = SihAirframe().hover_thrust(G)
    state = QuadState.at_rest(np.array([[0.0, 0.0, 50.0]]), yaw=HEADING)
    loop = Px4InnerLoop(1, state.euler, [gains])
    loop.motors[:] = hover
    loop.commands[:] = hover
    times, angles = [], []
    for k in range(int(round((step_at_s + duration_s) / DT_S))):
        t = k * DT_S
        desired = targets if t >= step_at_s - 1e-9 else np.array([0.0, 0.0, HEADING])
        loop.set_desired(desired[None, :], np.full((1, 3), np.nan))
        motors = loop.step(state.euler, state.rates, np.array([hover]), np.array([True]), airframe.motor_tau_s, DT_S)
        thrust, moment = motor_forces(motors, airframe)
        state = rigid_body_step(state, thrust, moment, disturbance_nm, airframe, DT_S, G)
        if t >= step_at_s - 1e-9:
            times.append(t + DT_S - step_at_s)
            angles.append(state.euler[0].copy())
    return np.array(times), np.array(angles)


def roll_step(duration_s: float = 2.0, **kwargs: object) -> StepFigures:
    times, angles = simulate_steps(np.array([STEP_RAD, 0.0, HEADING]), duration_s, **kwargs)  # type: ignore[arg-type]
    return step_figures(times, angles[:, 0], 0.0, STEP_RAD, duration_s)


def test_sih_hover_thrust_holds_the_weight_without_moments() -> None:
    airframe = SihAirframe()
    hover = airframe.hover_thrust(G)
    assert hover == pytest.approx(1.0 * G / 20.0)
    thrust, moment = motor_forces(np.full((1, 4), hover), _one(airframe))
    assert thrust == pytest.approx([airframe.mass_kg * G])
    assert moment == pytest.approx(np.zeros((1, 3)))


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_torque_command_gives_the_moment_of_px4s_normalized_allocation(axis: int) -> None:
    torque = np.zeros((1, 3))
    torque[0, axis] = 0.2
    motors = allocate(torque, np.array([0.5]))
    thrust, moment = motor_forces(motors, _one())
    per_command = [0.2 * 5.0, 0.2 * 5.0, 0.1][axis]
    expected = np.zeros(3)
    expected[axis] = 0.2 * 4 * (YAW_ALLOCATION_GAIN if axis == 2 else ALLOCATION_GAIN) * per_command
    assert moment[0] == pytest.approx(expected, abs=1e-12)
    assert thrust == pytest.approx([20.0 * 0.5])


def test_allocation_keeps_roll_and_cuts_yaw_when_motors_saturate() -> None:
    motors = allocate(np.array([[0.6, 0.0, 1.0]]), np.array([0.5]))
    assert motors.min() >= 0.0 and motors.max() <= 1.0
    _, moment = motor_forces(motors, _one())
    assert moment[0, 0] == pytest.approx(0.6 * 4 * ALLOCATION_GAIN * 1.0)
    yaw_unsaturated = 1.0 * 4 * YAW_ALLOCATION_GAIN * 0.1
    assert 0.0 < moment[0, 2] < 0.5 * yaw_unsaturated


def test_drag_gives_the_terminal_climb_rate_excess_thrust_over_kdv() -> None:
    airframe = _one()
    state = QuadState.at_rest(np.zeros((1, 3)))
    excess_n = 2.0
    for _ in range(int(10.0 / DT_S)):
        state = rigid_body_step(state, np.array([G + excess_n]), np.zeros((1, 3)), np.zeros(3), airframe, DT_S, G)
    assert state.velocities[0] == pytest.approx([0.0, 0.0, excess_n / 1.0], abs=1e-3)


def test_drag_slows_a_coasting_vehicle_with_time_constant_mass_over_kdv() -> None:
    airframe = _one(SihAirframe(drag_nspm=0.5))
    state = QuadState(np.zeros((1, 3)), np.array([[3.0, 0.0, 0.0]]), np.zeros((1, 3)), np.zeros((1, 3)))
    for _ in range(int(2.0 / DT_S)):
        state = rigid_body_step(state, np.array([G]), np.zeros((1, 3)), np.zeros(3), airframe, DT_S, G)
    assert state.velocities[0, 0] == pytest.approx(3.0 * math.exp(-2.0 * 0.5 / 1.0), rel=2e-3)


def test_attitude_p_law_gains_as_px4_with_the_yaw_weight_compensated() -> None:
    gains = np.array([[6.5, 6.5, 2.8]])
    limits = np.full((1, 3), 10.0)
    roll = attitude_rate_setpoint(np.array([[0.0, 0.0, 0.3]]), np.array([[0.1, 0.0, 0.3]]), gains,
                                  np.array([0.4]), limits)
    assert roll[0] == pytest.approx([6.5 * 2.0 * math.sin(0.05), 0.0, 0.0], abs=1e-9)
    yaw = attitude_rate_setpoint(np.array([[0.0, 0.0, 0.3]]), np.array([[0.0, 0.0, 0.31]]), gains,
                                 np.array([0.4]), limits)
    assert yaw[0] == pytest.approx([0.0, 0.0, 2.8 * 0.01], rel=1e-3, abs=1e-9)
    limited = attitude_rate_setpoint(np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]), gains, np.array([0.4]),
                                     np.full((1, 3), 2.0))
    assert limited[0, 0] == pytest.approx(2.0)


def test_step_response_lies_in_the_band_measured_on_real_px4_with_no_steady_state_error() -> None:
    figures = roll_step()
    for name, (low, high) in MEASURED_BAND.items():
        assert low <= getattr(figures, name) <= high, (name, figures)
    assert figures.steady_state == pytest.approx(1.0, abs=0.005)


def test_rate_integrator_removes_a_constant_disturbance_torque() -> None:
    disturbed = roll_step(duration_s=4.0, disturbance_nm=np.array([0.1, 0.0, 0.0]))
    assert disturbed.steady_state == pytest.approx(1.0, abs=0.01)
    no_integral = roll_step(duration_s=4.0, disturbance_nm=np.array([0.1, 0.0, 0.0]),
                            gains=replace(Px4InnerGains(), rate_i=(0.0, 0.0, 0.0)))
    assert abs(no_integral.steady_state - 1.0) > 0.05, "without MC_ROLLRATE_I the same torque leaves an error"


def _tilt_error_deg(angles: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Angle between the thrust axis and the desired one, degrees, per sample."""
    axes = body_z_axis(quaternion_from_euler(angles))
    return np.degrees(np.arccos(np.clip(axes @ body_z_axis(quaternion_from_euler(targets)), -1.0, 1.0)))


def test_roll_and_pitch_come_before_yaw() -> None:
    """A 30° roll, −20° pitch and 90° yaw step at once: with MC_YAW_WEIGHT 0.4 the tilt is mostly
    done after 0.3 s while yaw has barely started; with weight 1 the tilt lags (it is rotated
    together with the yaw)."""
    targets = np.array([math.radians(30.0), math.radians(-20.0), HEADING + math.radians(90.0)])
    times, weighted = simulate_steps(targets, 3.0)
    _, equal = simulate_steps(targets, 3.0, gains=replace(Px4InnerGains(), yaw_weight=1.0))
    k = int(np.searchsorted(times, 0.3))
    tilt_weighted, tilt_equal = _tilt_error_deg(weighted, targets), _tilt_error_deg(equal, targets)
    assert tilt_weighted[k] < 0.3 * 36.0 and tilt_weighted[k] < 0.5 * tilt_equal[k], (tilt_weighted[k], tilt_equal[k])
    assert (weighted[k, 2] - HEADING) / math.radians(90.0) < 0.2
    assert weighted[-1] == pytest.approx(targets, abs=math.radians(1.0)), "and yaw gets there too"


requires_px4 = pytest.mark.skipif(not PX4_SIH.exists(), reason=f"real PX4 SITL not found at {PX4_SIH}")

TOLERANCE_S = {"roll": (0.02, 0.03, 0.04), "pitch": (0.02, 0.03, 0.04), "yaw": (0.05, 0.08, 0.1)}
"""How close the built-in px4 personality's 10/63/90 % times must be to real PX4's, s, per axis."""
TOLERANCE_OVERSHOOT = {"roll": 0.05, "pitch": 0.05, "yaw": 0.08}
"""How close its overshoot must be, as a fraction of the step. One step's peak on real PX4 spread
over 8–16 % (SIH's sensor noise on the peak sample); the client's mean of the step out and back
spread over 9.4–10.1 % in two runs on a loaded machine, and read 13.5 % (roll) in the full run of
2026-12-25, real-time PX4 beside three ArduPilot SITL flying on the other worker, against the
built-in personality's 9.5 %: 4 points failed by a hair there."""


def _differences(axis: str, real: StepFigures, sim: StepFigures) -> list[str]:
    out = [f"{name}: real {getattr(real, name):.3f} s, sim {getattr(sim, name):.3f} s"
           for name, tolerance in zip(("t10_s", "t63_s", "t90_s"), TOLERANCE_S[axis])
           if not abs(getattr(real, name) - getattr(sim, name)) <= tolerance]
    if not abs(real.overshoot - sim.overshoot) <= TOLERANCE_OVERSHOOT[axis]:
        out.append(f"overshoot: real {real.overshoot:.3f}, sim {sim.overshoot:.3f}")
    if not abs(real.steady_state - sim.steady_state) <= 0.03:
        out.append(f"steady state: real {real.steady_state:.3f}, sim {sim.steady_state:.3f}")
    return out


@requires_px4
@pytest.mark.real_px4
@pytest.mark.timeout(600)
def test_builtin_px4_personality_matches_real_px4_and_the_paper_one_does_not() -> None:
    """Real PX4 (instance 5, real time) and ``ftf-offboard sim`` flown by the same client; the
    paper's personality is measured too, to show the comparison can tell them apart."""
    real = measure_real_px4()
    px4 = measure_builtin("px4")
    for axis in ("roll", "pitch", "yaw"):
        assert _differences(axis, getattr(real, axis), getattr(px4, axis)) == [], axis
    assert px4.climb_m == pytest.approx(real.climb_m, rel=0.15)
    paper = measure_builtin("paper")
    assert _differences("roll", real.roll, paper.roll), "the paper's inner loop is not PX4's: the comparison must see it"
    assert not paper.climb_m == pytest.approx(real.climb_m, rel=0.15), "no drag in the paper's model"


def test_upside_down_setpoint_falls_back_to_the_full_attitude_error_as_px4() -> None:
    """Thrust axis and desired one antiparallel: the reduced attitude is undefined and PX4 uses the
    full attitude setpoint; the rate setpoint is finite and turns the vehicle (saturated)."""
    rates = attitude_rate_setpoint(np.zeros((1, 3)), np.array([[math.pi, 0.0, 0.0]]), np.array([[6.5, 6.5, 2.8]]),
                                   np.array([0.4]), np.full((1, 3), 3.8))
    assert np.all(np.isfinite(rates)) and abs(rates[0, 0]) == pytest.approx(3.8)
