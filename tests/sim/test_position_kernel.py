"""The compiled position loop against its numpy reference (``position_control``): the same
attitude and thrust, to floating-point rounding, for free and controlled axes, feed-forward,
the speed clip, the climb and descent limits and the tilt limit."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ftf_offboard.model import QuadrotorParams, QuadState
from ftf_offboard.sim.firmware import PositionGains, Setpoints, position_control
from ftf_offboard.sim.position_kernel import AVAILABLE

pytestmark = pytest.mark.skipif(not AVAILABLE, reason="numba is not installed: the numpy loop is the only one")


def _fleet(seed: int, n: int) -> tuple[QuadState, Setpoints]:
    rng = np.random.default_rng(seed)
    state = QuadState(rng.normal(0.0, 5.0, (n, 3)), rng.normal(0.0, 2.0, (n, 3)),
                      rng.normal(0.0, 0.3, (n, 3)), np.zeros((n, 3)))
    setpoints = Setpoints(n)
    for row in range(n):
        setpoints.set_position(row, rng.normal(0.0, 20.0, 3), rng.normal(0.0, 3.0, 3), rng.normal(0.0, 4.0, 3),
                               float(rng.uniform(-3.0, 3.0)), climb_limit_mps=float(rng.uniform(0.5, 3.0)),
                               descent_limit_mps=float(rng.uniform(0.5, 1.5)))
    # Free axes (NaN) in every combination the navigator uses: position free, velocity free, both.
    setpoints.position[rng.random((n, 3)) < 0.3] = np.nan
    setpoints.velocity[rng.random((n, 3)) < 0.3] = np.nan
    setpoints.acceleration[rng.random((n, 3)) < 0.5] = np.nan
    setpoints.yaw[rng.random(n) < 0.3] = np.nan
    return state, setpoints


@pytest.mark.parametrize("seed", range(5))
def test_compiled_position_loop_is_the_numpy_loop(seed: int) -> None:
    n = 64
    state, setpoints = _fleet(seed, n)
    rows = np.flatnonzero(np.random.default_rng(seed + 100).random(n) < 0.8)
    gains = PositionGains(xy_vel_max_mps=4.0, tilt_max_rad=0.5, hover_thrust=0.45)
    params = QuadrotorParams()
    reference_attitude, reference_thrust = position_control(state, rows, setpoints, gains, params)
    attitude, thrust = position_control(state, rows, setpoints, gains, params, compiled=True)
    np.testing.assert_allclose(attitude, reference_attitude, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(thrust, reference_thrust, rtol=1e-12, atol=1e-12)
    # The random setpoints reach every limit somewhere, so the comparison covers the clips.
    assert (np.abs(reference_attitude[:, :2]).max(axis=1) > 0.49).any()
    assert np.isfinite(attitude).all() and np.isfinite(thrust).all()


@pytest.mark.parametrize("inner_loop", ["px4", "ardupilot", "paper"])
def test_a_fleet_has_its_position_loop_compiled_before_it_flies(inner_loop: str) -> None:
    """In a fresh process, building a fleet compiles (or loads) the position loop's kernels: left
    to a vehicle's first position-controlled step (an ArduPilot personality's first LAND,
    mid-flight), loading them stalled the simulator about 0.5 s and its vehicles were lost."""
    probe = (
        "import numpy as np\n"
        "from ftf_offboard.laws import compiled\n"
        "from ftf_offboard.sim.clock import SimClock\n"
        "from ftf_offboard.sim.fleet import Fleet\n"
        "from ftf_offboard.sim import position_kernel\n"
        f"Fleet(np.zeros((2, 3)), [1, 2], {{}}, SimClock(1000, 1.0), inner_loop={inner_loop!r})\n"
        "kernels = (position_kernel.acceleration_demand_into, compiled.limit_into, compiled.thrust_attitude_into)\n"
        "print(all(kernel.signatures for kernel in kernels))\n"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"
