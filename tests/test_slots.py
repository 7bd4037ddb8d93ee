"""Slot assignment (least total squared travel) and the separation of the vehicles."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ftf_offboard.formation import grid_offsets
from ftf_offboard.slots import (
    DENSE_MAX_VEHICLES,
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


def test_the_dense_and_the_tree_separations_agree() -> None:
    positions = np.random.default_rng(5).uniform(-20.0, 20.0, (DENSE_MAX_VEHICLES + 1, 3))
    tree = nearest_separation(positions)
    dense = nearest_separation(positions[: DENSE_MAX_VEHICLES])
    assert tree[0].size == DENSE_MAX_VEHICLES + 1
    inside = np.flatnonzero(tree[1][: DENSE_MAX_VEHICLES] < DENSE_MAX_VEHICLES)
    np.testing.assert_allclose(tree[0][inside], dense[0][inside])
    assert (tree[1][inside] == dense[1][inside]).all()
