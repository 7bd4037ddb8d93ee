"""Slot assignment (least total squared travel) and the separation of the vehicles."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from ftf_offboard.formation import grid_offsets
from ftf_offboard.slots import (
    assign_slots,
    closest_pair,
    nearest_separation,
    slot_points,
)


def _segments_min_distance(starts: np.ndarray, ends: np.ndarray, samples: int = 201) -> float:
    """The closest two vehicles come when all move on straight lines from start to end together."""
    fractions = np.linspace(0.0, 1.0, samples)[:, None, None]
    paths = starts + fractions * (ends - starts)  # (samples, n, 3)
    gaps = np.linalg.norm(paths[:, :, None, :] - paths[:, None, :, :], axis=3)
    n = starts.shape[0]
    gaps[:, np.arange(n), np.arange(n)] = np.inf
    return float(gaps.min())


def test_a_grid_mirrored_north_south_is_assigned_straight_across_and_no_path_crosses() -> None:
    offsets = grid_offsets(100, 2.0)  # 10 x 10, 2 m apart
    slots = slot_points(offsets, np.array([0.0, 0.0, 5.0]))
    mirrored = slots * np.array([1.0, -1.0, 1.0])  # vehicle i starts where slot i is mirrored
    assert _segments_min_distance(mirrored, slots) < 0.1  # as listed, rows swap through each other
    assignment = assign_slots(mirrored, slots)
    assert assignment.changed
    np.testing.assert_allclose(slots[assignment.slots], mirrored)  # everyone is already on a slot
    assert assignment.squared_travel_m2 == pytest.approx(0.0, abs=1e-9)
    assert assignment.configured_squared_travel_m2 > 1000.0


def test_the_assignment_is_the_least_squared_travel_of_all_permutations() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        starts = rng.uniform(-5.0, 5.0, (5, 3))
        slots = rng.uniform(-5.0, 5.0, (5, 3))
        assignment = assign_slots(starts, slots)
        best = min(float(((starts - slots[list(p)]) ** 2).sum()) for p in itertools.permutations(range(5)))
        assert assignment.squared_travel_m2 == pytest.approx(best)
        assert sorted(assignment.slots.tolist()) == list(range(5))
        np.testing.assert_allclose(assignment.offsets(slots), slots[assignment.slots])


def test_vehicles_already_near_their_listed_slots_keep_them() -> None:
    slots = slot_points(grid_offsets(9, 3.0), np.zeros(3))
    assignment = assign_slots(slots + 0.2, slots)
    assert not assignment.changed
    assert assignment.squared_travel_m2 == assignment.configured_squared_travel_m2


def test_the_optimal_straight_paths_keep_vehicles_apart_where_the_listed_ones_collide() -> None:
    """Turpin, Michael and Kumar's CAPT result: with least squared travel, synchronized straight
    paths stay at least min spacing / √2 apart."""
    rng = np.random.default_rng(3)
    slots = slot_points(grid_offsets(16, 2.0), np.zeros(3))
    starts = slots[rng.permutation(16)]
    assignment = assign_slots(starts, slots)
    assert _segments_min_distance(starts, slots[assignment.slots]) >= 2.0 / np.sqrt(2.0) - 1e-6
    assert _segments_min_distance(starts, slots) < 2.0 / np.sqrt(2.0)


def test_nearest_separation_and_the_closest_pair() -> None:
    positions = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 0.5, 0.0], [10.0, 0.0, 0.0]])
    distances, neighbours = nearest_separation(positions)
    np.testing.assert_allclose(distances, [3.0, 0.5, 0.5, 7.0])
    assert neighbours.tolist() == [1, 2, 1, 1]
    assert closest_pair(positions) == (pytest.approx(0.5), 1, 2)
    assert closest_pair(positions[:1]) == (float("inf"), -1, -1)
    assert nearest_separation(np.zeros((0, 3)))[0].size == 0


def _brute_force_nearest(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pair's distance, the diagonal excluded; ties to the lowest index (numpy's argmin)."""
    squared = ((positions[:, None, :] - positions[None, :, :]) ** 2).sum(axis=2)
    np.fill_diagonal(squared, np.inf)
    neighbours = np.argmin(squared, axis=1)
    return np.sqrt(squared[np.arange(len(positions)), neighbours]), neighbours


@pytest.mark.parametrize("count", [2, 3, 41, 400])
def test_the_sweep_finds_every_nearest_neighbour_of_a_random_fleet(count: int) -> None:
    positions = np.random.default_rng(count).uniform(-20.0, 20.0, (count, 3))
    distances, neighbours = nearest_separation(positions)
    expected_distances, expected_neighbours = _brute_force_nearest(positions)
    np.testing.assert_allclose(distances, expected_distances, rtol=1e-12)
    assert neighbours.tolist() == expected_neighbours.tolist()


def test_on_a_grid_every_tie_goes_to_the_lowest_index_as_the_dense_search_gives() -> None:
    """A grid has four neighbours at the same distance; the sweep visits them in x order, so
    without the tie rule it would name another one than a dense argmin."""
    positions = slot_points(grid_offsets(100, 3.0), np.array([0.0, 0.0, 5.0]))
    distances, neighbours = nearest_separation(positions)
    expected_distances, expected_neighbours = _brute_force_nearest(positions)
    np.testing.assert_allclose(distances, expected_distances, rtol=1e-12)
    assert neighbours.tolist() == expected_neighbours.tolist()


def test_a_fleet_lined_up_north_south_is_swept_along_its_line() -> None:
    """Every vehicle at one x: the sweep must take y, the widest axis, and still be exact."""
    positions = np.column_stack([np.zeros(50), np.random.default_rng(9).permutation(50) * 2.0, np.full(50, 5.0)])
    distances, neighbours = nearest_separation(positions)
    expected_distances, expected_neighbours = _brute_force_nearest(positions)
    np.testing.assert_allclose(distances, expected_distances)
    assert neighbours.tolist() == expected_neighbours.tolist()


_coordinates = st.floats(-50.0, 50.0, allow_nan=False).map(lambda value: round(value, 1))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(_coordinates, _coordinates, _coordinates), min_size=2, max_size=30))
def test_the_sweep_agrees_with_every_pair_checked(points: list[tuple[float, float, float]]) -> None:
    """Coordinates on a 0.1 m lattice, so coincident vehicles and equal gaps (ties) come often."""
    positions = np.array(points)
    distances, neighbours = nearest_separation(positions)
    expected_distances, expected_neighbours = _brute_force_nearest(positions)
    np.testing.assert_allclose(distances, expected_distances, rtol=1e-12, atol=0.0)
    assert neighbours.tolist() == expected_neighbours.tolist()


@pytest.mark.parametrize("count", [1, 2, 7, 60, 300])
def test_the_assignment_costs_what_scipys_linear_sum_assignment_costs(count: int) -> None:
    """scipy (a test dependency only) is the reference: the same optimal total, to rounding."""
    rng = np.random.default_rng(100 + count)
    starts = rng.uniform(-30.0, 30.0, (count, 3))
    slots = slot_points(grid_offsets(count, 2.5), np.array([0.0, 0.0, 6.0]))
    cost = ((starts[:, None, :] - slots[None, :, :]) ** 2).sum(axis=2)
    rows, columns = linear_sum_assignment(cost)
    assignment = assign_slots(starts, slots)
    assert sorted(assignment.slots.tolist()) == list(range(count))
    assert assignment.squared_travel_m2 == pytest.approx(float(cost[rows, columns].sum()), rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 9), st.integers(0, 2**32 - 1), st.sampled_from([0.5, 1.0, 3.0]))
def test_the_assignment_is_optimal_with_many_equal_costs(count: int, seed: int, lattice_m: float) -> None:
    """Starts and slots on a coarse lattice: many pairings cost the same (degenerate reduced
    costs, where an augmenting path method goes wrong if its tie rule is)."""
    rng = np.random.default_rng(seed)
    starts = rng.integers(-2, 3, (count, 3)) * lattice_m
    slots = rng.integers(-2, 3, (count, 3)) * lattice_m
    cost = ((starts[:, None, :] - slots[None, :, :]) ** 2).sum(axis=2)
    rows, columns = linear_sum_assignment(cost)
    assignment = assign_slots(starts, slots)
    assert sorted(assignment.slots.tolist()) == list(range(count))
    assert assignment.squared_travel_m2 == pytest.approx(float(cost[rows, columns].sum()), abs=1e-9)


def test_a_position_that_is_not_a_number_is_refused_by_name() -> None:
    starts = np.array([[0.0, 0.0, 0.0], [np.nan, 1.0, 0.0]])
    with pytest.raises(ValueError, match="finite"):
        assign_slots(starts, np.zeros((2, 3)))
