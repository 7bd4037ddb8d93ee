"""The compiled ``px4`` physics steps (:mod:`ftf_offboard.sim.px4_kernel`) against the numpy
reference: the same flight, step for step, gives the same state."""

from __future__ import annotations

import numpy as np
import pytest

from ftf_offboard.mavlink.px4 import Px4Mode
from ftf_offboard.sim import px4_kernel
from ftf_offboard.sim.clock import SimClock
from ftf_offboard.sim.commander import ACCEPTED
from ftf_offboard.sim.firmware import KIND_ATTITUDE, KIND_RATES
from ftf_offboard.sim.fleet import Fleet
from ftf_offboard.sim.navigator import OffboardSetpoint
from ftf_offboard.sim.params import validate_overrides

pytestmark = pytest.mark.skipif(not px4_kernel.AVAILABLE, reason="numba is not installed")


def _fleet(compiled: bool) -> tuple[Fleet, SimClock]:
    clock = SimClock(1000, speed=1.0)
    overrides = validate_overrides({"MIS_TAKEOFF_ALT": 2.0, "LNDMC_TRIG_TIME": 0.3})
    fleet = Fleet(np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 1.0], [6.0, 2.0, 0.0]]), [1, 2, 3], overrides, clock,
                  compiled=compiled)
    fleet.params[2].set_from_wire("SIH_MASS", 1.3, 9)
    fleet.params[1].set_from_wire("MC_ROLLRATE_P", 0.2, 9)
    for i in range(3):
        fleet.refresh_params(i)
    return fleet, clock


def _offboard(fleet: Fleet, vehicle: int, setpoint: OffboardSetpoint) -> None:
    navigator = fleet.navigators[vehicle]
    navigator.offboard = setpoint
    navigator.offboard_dirty = True
    fleet.record_setpoint(vehicle)


def _fly(fleet: Fleet, clock: SimClock) -> list[np.ndarray]:
    """Take off, fly a roll step (attitude) and a yaw-rate command (body rates), land; the
    state after each phase."""
    snapshots = []
    for commander in fleet.commanders:
        assert commander.arm(0.0, offboard_signal=False, landed=True) == ACCEPTED
        commander.command_mode(Px4Mode.AUTO_TAKEOFF)
    fleet.advance_to(3_000_000)
    snapshots.append(_state(fleet))
    for _ in range(100):
        _offboard(fleet, 0, OffboardSetpoint(KIND_ATTITUDE, np.array([0.2, -0.1, 1.0]), np.zeros(3), 0.55))
        _offboard(fleet, 1, OffboardSetpoint(KIND_RATES, np.zeros(3), np.array([0.0, 0.1, 0.5]), 0.5))
        if fleet.commanders[0].mode is not Px4Mode.OFFBOARD:
            fleet.commanders[0].select_mode(Px4Mode.OFFBOARD, True)
            fleet.commanders[1].select_mode(Px4Mode.OFFBOARD, True)
        fleet.advance_to(clock.now_us + 20_000)
    snapshots.append(_state(fleet))
    for commander in fleet.commanders:
        commander.command_mode(Px4Mode.AUTO_LAND)
    fleet.advance_to(clock.now_us + 6_000_000)
    snapshots.append(_state(fleet))
    return snapshots


def _state(fleet: Fleet) -> np.ndarray:
    state, loop = fleet.dynamics.state, fleet.px4_loop
    return np.concatenate([a.ravel() for a in (
        state.positions, state.velocities, state.euler, state.rates, loop.integral, loop.torque, loop.motors,
        loop.rate_filtered, loop.accel_filtered, fleet.dynamics.in_contact.astype(float),
    )])


def test_compiled_steps_fly_the_numpy_flight() -> None:
    reference, reference_clock = _fleet(compiled=False)
    compiled, compiled_clock = _fleet(compiled=True)
    assert compiled.compiled and not reference.compiled
    expected = _fly(reference, reference_clock)
    actual = _fly(compiled, compiled_clock)
    assert expected[1][2] > 1.0, "the reference took off"
    for phase, (want, got) in enumerate(zip(expected, actual)):
        np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-9, err_msg=f"phase {phase}")
    assert [c.armed for c in compiled.commanders] == [c.armed for c in reference.commanders]
