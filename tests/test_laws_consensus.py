"""The consensus law (10) and tracking error (11): hand-derived values."""

from __future__ import annotations

import numpy as np
import pytest

from ftf_offboard.laws import SCHEMES, ConsensusGains, Graph, consensus_acceleration, tracking_error

ZERO3 = np.zeros(3)


def _single(error: list[float], error_rate: list[float], scheme: str,
            leader_acceleration: np.ndarray = ZERO3) -> np.ndarray:
    """μ of one pinned vehicle with e and ė given directly (p_d = 0, Δ = 0)."""
    return consensus_acceleration(np.array([error]), np.array([error_rate]), Graph.path(1),
                                  np.zeros((1, 3)), ZERO3, ZERO3, leader_acceleration,
                                  ConsensusGains(), scheme)[0]


def test_gains_exponents() -> None:
    gains = ConsensusGains()
    assert np.isclose(gains.alpha2, 6.0 / 7.0)
    assert np.isclose(gains.alpha2_prime, 2.5 / 2.25)


@pytest.mark.parametrize("kwargs", [{"kp": 0.0}, {"kd": -1.0}, {"alpha1": 1.0},
                                    {"alpha1_prime": 1.0}])
def test_gains_validation(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="ConsensusGains"):
        ConsensusGains(**kwargs)


def test_tracking_error_hand_values() -> None:
    positions = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    offsets = np.array([[1.0, 0.0, 0.0], [-1.0, 2.0, 0.0]])
    error, rate = tracking_error(positions, np.ones((2, 3)), offsets, [0.0, 1.0, 1.0],
                                 [1.0, 0.0, 0.0])
    assert np.allclose(error, [[0.0, 2.0, 2.0], [1.0, -2.0, -1.0]])
    assert np.allclose(rate, [[0.0, 1.0, 1.0], [0.0, 1.0, 1.0]])


def test_unit_error_all_schemes() -> None:
    assert np.allclose(_single([1.0, 0, 0], [0, 1.0, 0], "fixed_time"), [-7.0, -9.0, 0.0])
    assert np.allclose(_single([1.0, 0, 0], [0, 1.0, 0], "finite_time"), [-3.5, -4.5, 0.0])
    assert np.allclose(_single([1.0, 0, 0], [0, 1.0, 0], "linear"), [-7.0, -9.0, 0.0])


def test_large_error_separates_schemes() -> None:
    fixed = _single([-16.0, 0, 0], [0, 0, 0], "fixed_time")[0]
    finite = _single([-16.0, 0, 0], [0, 0, 0], "finite_time")[0]
    linear = _single([-16.0, 0, 0], [0, 0, 0], "linear")[0]
    assert np.isclose(fixed, 3.5 * (8.0 + 32.0))
    assert np.isclose(finite, 3.5 * 8.0)
    assert np.isclose(linear, 3.5 * 32.0)


def test_leader_acceleration_passes_through_at_equilibrium() -> None:
    positions = np.array([[5.0, 1.0, 0.0], [5.0 - np.sqrt(3) / 2, -0.5, 0.0]])
    offsets = np.array([[0.0, 1.0, 0.0], [-np.sqrt(3) / 2, -0.5, 0.0]])
    leader_position = np.array([5.0, 0.0, 0.0]) + offsets.mean(axis=0)
    leader_acceleration = np.array([0.1, -0.2, 0.3])
    mu = consensus_acceleration(positions, np.ones((2, 3)), Graph.path(2), offsets,
                                leader_position, np.ones(3), leader_acceleration,
                                ConsensusGains())
    assert np.allclose(mu, leader_acceleration)


def test_edge_terms_are_equal_and_opposite() -> None:
    graph = Graph([0], [1], [2.0], [0.0, 0.0])
    positions = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    mu = consensus_acceleration(positions, np.zeros((2, 3)), graph, np.zeros((2, 3)), ZERO3,
                                ZERO3, ZERO3, ConsensusGains())
    assert np.allclose(mu, [[-14.0, 0, 0], [14.0, 0, 0]])


def test_leader_terms_all_carry_minus_b() -> None:
    graph = Graph.path(2, pinned=(0, 1))
    graph_double = Graph([0], [1], [1.0], [2.0, 2.0])
    positions = np.array([[16.0, 0.0, 0.0], [16.0, 0.0, 0.0]])
    args = (np.zeros((2, 3)), np.zeros((2, 3)), ZERO3, ZERO3, ZERO3, ConsensusGains())
    single = consensus_acceleration(positions, args[0], graph, *args[1:])
    double = consensus_acceleration(positions, args[0], graph_double, *args[1:])
    assert np.allclose(single[:, 0], -3.5 * 40.0)
    assert np.allclose(double, 2.0 * single)


def test_per_vehicle_gains() -> None:
    gains = ConsensusGains(kp=np.array([1.0, 2.0]), kd=np.array([1.0, 1.0]))
    mu = consensus_acceleration(np.array([[1.0, 0, 0], [1.0, 0, 0]]), np.zeros((2, 3)),
                                Graph([], [], [], [1.0, 1.0]), np.zeros((2, 3)), ZERO3, ZERO3,
                                ZERO3, gains)
    assert np.allclose(mu[:, 0], [-2.0, -4.0])


def test_unknown_scheme_names_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="fixed_time, finite_time, linear"):
        _single([1.0, 0, 0], [0, 0, 0], "sliding")
    assert SCHEMES == ("fixed_time", "finite_time", "linear")


def test_shape_mismatch_with_graph() -> None:
    with pytest.raises(ValueError, match="graph has 3 vehicles"):
        consensus_acceleration(np.zeros((2, 3)), np.zeros((2, 3)), Graph.path(3),
                               np.zeros((2, 3)), ZERO3, ZERO3, ZERO3, ConsensusGains())


def test_inputs_not_modified_and_zero_velocities() -> None:
    positions = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [2.0, 2.0, 2.0]])
    copy = positions.copy()
    mu = consensus_acceleration(positions, np.zeros((3, 3)), Graph.path(3), np.zeros((3, 3)),
                                ZERO3, ZERO3, ZERO3, ConsensusGains())
    assert np.array_equal(positions, copy)
    assert np.all(np.isfinite(mu))
