"""The inner-loop compensator, the velocity-bias correction and the convergence monitor,
driven directly (no sockets): each assertion fails if its mechanism is removed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ftf_offboard.config import ConvergenceMonitorConfig, load_config
from ftf_offboard.errors import UsageError
from ftf_offboard.laws import STANDARD_GRAVITY_MPS2, ObserverGains
from ftf_offboard.laws.inner_loop import PX4_INNER_LOOP, InnerLoopModel
from ftf_offboard.supervisor.compensation import InnerLoopCompensator, VelocityBias
from ftf_offboard.supervisor.flight import leader_ahead
from ftf_offboard.supervisor.monitor import ConvergenceMonitor
from ftf_offboard.trajectories import WaypointTrajectory

PERIOD_S = 0.02
AT_30_DEG_MPS2 = STANDARD_GRAVITY_MPS2 * math.tan(math.radians(30.0))
"""The horizontal acceleration of a command on the monitor's 30° tilt limit (with the g it adds), m/s²."""


def _airborne_with_vertical_acceleration(gains: ObserverGains, cap: float, accel_z: float,
                                         steps: int) -> InnerLoopCompensator:
    """A compensator whose vehicle, airborne and commanded nothing, accelerates at ``accel_z``
    (an unmodelled disturbance) for ``steps`` ticks."""
    compensator = InnerLoopCompensator(1, InnerLoopModel(0.0, 0.0, 0.0), gains, cap)
    compensator.start(np.array([0]), np.zeros((1, 3)), np.array([0.0]))
    velocity = np.zeros((1, 3))
    for k in range(1, steps):
        velocity = velocity + np.array([[0.0, 0.0, accel_z]]) * PERIOD_S
        compensator.advance(k * PERIOD_S, velocity, np.array([10.0]))
        compensator.command(k * PERIOD_S, np.array([0]), np.zeros((1, 3)))
    return compensator


def test_observer_learns_a_constant_disturbance_and_holds_its_cap() -> None:
    """A vertical bias of −0.3 m/s² (a hover thrust set too low) with zero command: d̂ converges
    to it; a larger one is held at the cap."""
    learnt = _airborne_with_vertical_acceleration(ObserverGains(2.0, 1.0, 0.5), 3.0, -0.3, 500)
    np.testing.assert_allclose(learnt.disturbance_estimate()[0], [0.0, 0.0, -0.3], atol=0.03)
    capped = _airborne_with_vertical_acceleration(ObserverGains(2.0, 1.0, 5.0), 0.1, -3.0, 200)
    assert abs(capped.disturbance_estimate()[0, 2]) <= 0.1 + 1e-12


def test_observer_is_idle_on_the_ground() -> None:
    compensator = InnerLoopCompensator(1, PX4_INNER_LOOP, ObserverGains(2.0, 1.0, 0.5), 3.0)
    compensator.start(np.array([0]), np.zeros((1, 3)), np.array([0.0]))
    compensator.command(0.0, np.array([0]), np.array([[0.0, 0.0, 2.0]]))
    for k in range(1, 100):
        compensator.advance(k * PERIOD_S, np.zeros((1, 3)), np.array([0.1]))
    np.testing.assert_array_equal(compensator.disturbance_estimate(), np.zeros((1, 3)))


def test_prediction_uses_the_commands_already_sent() -> None:
    """After one dead time and a long wait at a constant command, the modelled acceleration is
    that command, and the state is carried ahead by each axis's horizon with it."""
    compensator = InnerLoopCompensator(1, PX4_INNER_LOOP, None, 3.0)
    compensator.start(np.array([0]), np.zeros((1, 3)), np.array([0.0]))
    command = np.array([[1.0, 0.0, -0.5]])
    for k in range(200):
        compensator.command(k * PERIOD_S, np.array([0]), command)
        compensator.advance(k * PERIOD_S, np.zeros((1, 3)), np.array([5.0]))
    positions, velocities = compensator.predict(np.array([0]), np.zeros((1, 3)), np.zeros((1, 3)))
    horizons = PX4_INNER_LOOP.horizons_s
    np.testing.assert_allclose(velocities, command * horizons, atol=1e-6)
    np.testing.assert_allclose(positions, 0.5 * command * horizons ** 2, atol=1e-6)
    np.testing.assert_allclose(compensator.compensation(np.array([0]), np.zeros(3)).leads_s, horizons)


def test_each_axis_acts_on_the_command_sent_its_own_dead_time_ago() -> None:
    """Tilt dead time 0.06 s, thrust at once, no lags: a command sent at t = 0.1 s is the
    modelled vertical acceleration from 0.1 s on and the horizontal one only from 0.16 s on,
    after which both follow it."""
    model = InnerLoopModel(delay_s=0.06, tilt_time_constant_s=0.0, thrust_time_constant_s=0.0, thrust_delay_s=0.0)
    compensator = InnerLoopCompensator(1, model, None, 3.0)
    compensator.start(np.array([0]), np.zeros((1, 3)), np.array([0.0]))
    compensator.advance(0.0, np.zeros((1, 3)), np.array([5.0]))
    seen = {}
    for k in range(1, 11):
        now = k * PERIOD_S
        if k == 5:
            compensator.command(now, np.array([0]), np.array([[1.0, -1.0, 2.0]]))
        compensator.advance(now, np.zeros((1, 3)), np.array([5.0]))
        seen[k] = compensator.achieved_acceleration()[0].copy()
    np.testing.assert_array_equal(seen[4], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(seen[5], [0.0, 0.0, 2.0])
    np.testing.assert_array_equal(seen[7], [0.0, 0.0, 2.0])
    np.testing.assert_array_equal(seen[8], [1.0, -1.0, 2.0])
    np.testing.assert_array_equal(seen[10], [1.0, -1.0, 2.0])


def test_without_prediction_the_state_is_unchanged() -> None:
    compensator = InnerLoopCompensator(1, PX4_INNER_LOOP, None, 3.0, predict=False)
    compensator.command(0.0, np.array([0]), np.ones((1, 3)))
    compensator.advance(0.0, np.zeros((1, 3)), np.zeros(1))
    compensator.advance(1.0, np.zeros((1, 3)), np.zeros(1))
    positions, velocities = compensator.predict(np.array([0]), np.ones((1, 3)), np.ones((1, 3)))
    np.testing.assert_array_equal(positions, np.ones((1, 3)))
    np.testing.assert_array_equal(velocities, np.ones((1, 3)))


def test_velocity_bias_is_the_disagreement_with_the_positions() -> None:
    """A vehicle moving East at 1 m/s whose velocity reads 0.6 m/s: the correction is +0.4."""
    estimator = VelocityBias(1, PERIOD_S, 1.0)
    corrected = np.zeros((1, 3))
    for k in range(100):
        t = k * PERIOD_S
        corrected = estimator.update(np.array([t]), np.array([[1.0 * t, 0.0, 2.0]]), np.array([[0.6, 0.0, 0.0]]))
    np.testing.assert_allclose(corrected, [[1.0, 0.0, 0.0]], atol=1e-9)


def test_velocity_bias_is_zero_for_consistent_accelerating_telemetry() -> None:
    estimator = VelocityBias(1, PERIOD_S, 1.0)
    for k in range(100):
        t = k * PERIOD_S
        corrected = estimator.update(np.array([t]), np.array([[0.5 * t * t, 0.0, 0.0]]), np.array([[t, 0.0, 0.0]]))
    np.testing.assert_allclose(estimator.bias, 0.0, atol=1e-9)
    np.testing.assert_allclose(corrected[0, 0], 99 * PERIOD_S, atol=1e-9)


def test_a_zero_velocity_window_uses_the_velocity_as_reported() -> None:
    estimator = VelocityBias(1, PERIOD_S, 0.0)
    for k in range(100):
        t = k * PERIOD_S
        corrected = estimator.update(np.array([t]), np.array([[1.0 * t, 0.0, 2.0]]), np.array([[0.6, 0.0, 0.0]]))
    np.testing.assert_array_equal(corrected, [[0.6, 0.0, 0.0]])


def test_a_short_velocity_window_follows_a_changing_bias_faster() -> None:
    """The reported velocity's bias steps from 0 to 0.4 m/s at 1 s: after 0.25 s more the 0.25 s
    window has removed it, the 1 s window only about a quarter of it."""
    short, long = VelocityBias(1, PERIOD_S, 0.25), VelocityBias(1, PERIOD_S, 1.0)
    for k in range(int(1.25 / PERIOD_S) + 1):
        t = k * PERIOD_S
        reported = np.array([[1.0 - (0.4 if t >= 1.0 else 0.0), 0.0, 0.0]])
        fast = short.update(np.array([t]), np.array([[t, 0.0, 0.0]]), reported)
        slow = long.update(np.array([t]), np.array([[t, 0.0, 0.0]]), reported)
    assert abs(fast[0, 0] - 1.0) < 0.05
    assert 0.6 + 0.05 < slow[0, 0] < 0.8


def test_velocity_bias_ignores_non_finite_samples() -> None:
    estimator = VelocityBias(1, PERIOD_S, 1.0)
    for k in range(60):
        estimator.update(np.array([k * PERIOD_S]), np.array([[k * PERIOD_S, 0.0, 0.0]]), np.zeros((1, 3)))
    corrected = estimator.update(np.array([math.nan]), np.full((1, 3), math.nan), np.full((1, 3), math.nan))
    assert np.isnan(corrected).all()
    np.testing.assert_array_equal(estimator.bias, np.zeros((1, 3)))


def _monitor(action: str = "land") -> tuple[ConvergenceMonitor, list[tuple[str, bool]]]:
    found: list[tuple[str, bool]] = []
    config = ConvergenceMonitorConfig(tolerance_m=0.25, deadline_s=10.0, saturation_window_s=1.0,
                                      saturation_fraction=0.5, action=action)
    return ConvergenceMonitor(config, 2, math.radians(30.0), PERIOD_S,
                              lambda text, land: found.append((text, land))), found


def test_monitor_reports_a_bang_bang_cycle_at_the_tilt_limit_but_not_a_held_limit() -> None:
    monitor, found = _monitor()
    at_limit = np.array([[AT_30_DEG_MPS2, 0.0, 0.0], [0.1, 0.0, 0.0]])
    for k in range(60):
        monitor.observe(k * PERIOD_S, np.array([0, 1]), ["a", "b"], np.zeros((2, 3)), at_limit)
    assert found == [], "a command held on the limit in one direction is a closing start error"
    for k in range(60):
        swing = at_limit * np.array([[1.0 if (k // 8) % 2 else -1.0], [1.0]])
        monitor.observe(1.2 + k * PERIOD_S, np.array([0, 1]), ["a", "b"], np.zeros((2, 3)), swing)
    assert len(found) == 1 and "a commanded at the tilt limit" in found[0][0] and found[0][1]


def test_monitor_does_not_take_a_braking_jitter_after_a_held_limit_for_a_cycle() -> None:
    """Real PX4, pins 1.5 (2026-12-24): 1.1 s on the limit closing a 7 m start error, then
    commands of 1-6° of tilt turning by more than 90° tick to tick while the vehicle brakes.
    Counting those turns as swings landed a converging formation 2.1 s in."""
    monitor, found = _monitor()
    at_limit = np.array([[0.0, AT_30_DEG_MPS2, 0.0], [0.1, 0.0, 0.0]])
    for k in range(30):
        monitor.observe(k * PERIOD_S, np.array([0, 1]), ["a", "b"], np.zeros((2, 3)), at_limit)
    for k in range(30, 60):
        jitter = np.array([[0.3, 1.0 if k % 2 else -1.0, 0.0], [0.1, 0.0, 0.0]])
        monitor.observe(k * PERIOD_S, np.array([0, 1]), ["a", "b"], np.zeros((2, 3)), jitter)
    assert found == [], "small commands flipping about zero are not a swing from the limit to the limit"
    for k in range(60, 120):
        side = 1.0 if (k // 8) % 2 else -1.0
        swing = np.array([[0.0, side * AT_30_DEG_MPS2, 0.0], [0.1, 0.0, 0.0]])
        if k % 8 == 0:
            swing[0] = [0.3, 0.0, 0.0]
        monitor.observe(k * PERIOD_S, np.array([0, 1]), ["a", "b"], np.zeros((2, 3)), swing)
    assert len(found) == 1 and "a commanded at the tilt limit" in found[0][0], \
        "a swing from the limit to the limit through an unsaturated tick is a cycle"


def test_monitor_reports_a_missed_deadline_once_and_only_after_it() -> None:
    monitor, found = _monitor("warn")
    errors = np.array([[0.3, 0.0, 0.0], [0.0, 0.0, 0.0]])
    for k in range(500):
        monitor.observe(k * PERIOD_S, np.array([0, 1]), ["a", "b"], errors, np.zeros((2, 3)))
    assert found == []
    for k in range(500, 510):
        monitor.observe(k * PERIOD_S, np.array([0, 1]), ["a", "b"], errors, np.zeros((2, 3)))
    assert len(found) == 1 and "not within 0.25 m after 10 s" in found[0][0] and not found[0][1]


def test_monitor_ignores_a_single_late_spike_after_the_deadline() -> None:
    monitor, found = _monitor()
    quiet = np.full((2, 3), 0.01)
    for k in range(600):
        spike = k == 550
        monitor.observe(k * PERIOD_S, np.array([0, 1]), ["a", "b"], quiet * (200.0 if spike else 1.0),
                        np.zeros((2, 3)))
    assert found == []


def test_monitor_reports_an_observer_held_at_its_cap() -> None:
    monitor, found = _monitor()
    names = ["a", "b"]
    for k in range(49):
        monitor.observe(k * PERIOD_S, np.array([0, 1]), names, np.zeros((2, 3)), np.zeros((2, 3)),
                        np.array([True, k % 2 == 0]))
    assert found == []
    monitor.observe(0.98, np.array([0, 1]), names, np.zeros((2, 3)), np.zeros((2, 3)), np.array([True, False]))
    assert len(found) == 1 and "a's disturbance estimate held at its cap" in found[0][0]
    capped = _airborne_with_vertical_acceleration(ObserverGains(2.0, 1.0, 5.0), 0.1, -3.0, 200)
    assert capped.disturbance_capped(np.array([0])).tolist() == [True]


def test_monitor_is_quiet_for_a_converged_formation() -> None:
    monitor, found = _monitor()
    for k in range(1000):
        monitor.observe(k * PERIOD_S, np.array([0, 1]), ["a", "b"], np.full((2, 3), 0.01), np.full((2, 3), 0.2))
    assert found == []


def test_the_leader_ahead_is_sampled_per_axis_lead() -> None:
    climb = WaypointTrajectory(((0.0, 0.0, 0.0), (10.0, 0.0, 10.0)), 1.0)
    position, velocity, _ = leader_ahead(lambda lead: climb.sample(2.0 + lead), np.array([0.5, 0.5, 0.1]))
    np.testing.assert_allclose(position[0], climb.sample(2.5)[0][0])
    np.testing.assert_allclose(position[2], climb.sample(2.1)[0][2])
    np.testing.assert_allclose(velocity[2], climb.sample(2.1)[1][2])


def test_the_velocity_window_defaults_by_inner_loop_preset() -> None:
    """PX4's configs correct EKF2's velocity over 0.25 s; the paper's ideal loop trusts its own."""
    repository = Path(__file__).resolve().parents[2]
    assert load_config(repository / "sitl" / "px4_sitl_3.toml", probe_ports=False).inner_loop.velocity_window_s == 0.25
    section4 = load_config(repository / "ftf_offboard" / "data" / "section4.toml", probe_ports=False)
    assert section4.inner_loop.velocity_window_s == 0.0


def test_the_ardupilot_config_predicts_the_vertical_axis_with_its_own_measured_answer(tmp_path: Path) -> None:
    """sitl/ardupilot_sitl_3.toml: the thrust answers at once (no vertical dead time, no lag),
    the tilt keeps PX4's 0.05 + 0.11 s; a thrust dead time out of range is refused, naming it."""
    repository = Path(__file__).resolve().parents[2]
    text = (repository / "sitl" / "ardupilot_sitl_3.toml").read_text()
    config = load_config(repository / "sitl" / "ardupilot_sitl_3.toml", probe_ports=False)
    np.testing.assert_allclose(config.inner_loop.model.horizons_s, [0.16, 0.16, 0.0])
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("thrust_delay_s = 0.0", "thrust_delay_s = -0.1"))
    with pytest.raises(UsageError, match=r"control\.inner_loop\.thrust_delay_s"):
        load_config(bad, probe_ports=False)
