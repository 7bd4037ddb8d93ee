"""Formation shapes (offsets Δ_i) and the graph built from a config's edges and pins."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftf_offboard.formation import (
    followers_without_leader_path,
    graph_from_edges,
    grid_offsets,
    line_offsets,
    polygon_offsets,
    shape_offsets,
)


def test_polygon_of_three_is_the_papers_triangle_37() -> None:
    expected = [[0.0, 1.0, 0.0], [-math.sqrt(3) / 2, -0.5, 0.0], [math.sqrt(3) / 2, -0.5, 0.0]]
    np.testing.assert_allclose(polygon_offsets(3, 1.0, math.pi / 2), expected, atol=1e-12)


@pytest.mark.parametrize("count", [2, 3, 5, 8])
def test_polygon_side_length_equals_spacing(count: int) -> None:
    offsets = shape_offsets("polygon", count, spacing_m=2.5)
    sides = np.linalg.norm(offsets - np.roll(offsets, -1, axis=0), axis=1)
    np.testing.assert_allclose(sides if count > 2 else sides[:1], 2.5)


@pytest.mark.parametrize(
    "offsets",
    [polygon_offsets(7, 3.0), line_offsets(4, 1.5, 0.7), grid_offsets(7, 2.0), grid_offsets(9, 1.0, 3, 0.3)],
)
def test_named_shapes_are_centred_and_horizontal(offsets: np.ndarray) -> None:
    np.testing.assert_allclose(offsets.sum(axis=0), 0.0, atol=1e-12)
    assert not offsets[:, 2].any()


def test_line_spacing_and_heading() -> None:
    offsets = line_offsets(3, 2.0, math.pi / 2)
    np.testing.assert_allclose(offsets, [[0, -2, 0], [0, 0, 0], [0, 2, 0]], atol=1e-12)


def test_grid_fills_rows_of_the_given_width() -> None:
    offsets = grid_offsets(5, 1.0, columns=2)
    relative = offsets - offsets[0]
    np.testing.assert_allclose(relative[:, :2], [[0, 0], [1, 0], [0, -1], [1, -1], [0, -2]], atol=1e-12)


def test_single_vehicle_sits_at_the_centre() -> None:
    for shape in ("polygon", "line", "grid"):
        np.testing.assert_allclose(shape_offsets(shape, 1, spacing_m=1.0), [[0, 0, 0]])


def test_unknown_shape_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="unknown shape"):
        shape_offsets("hexagon", 3, spacing_m=1.0)


def test_followers_cut_off_from_every_pin_are_listed() -> None:
    edges = [(0, 1, 1.0), (2, 3, 1.0)]
    assert followers_without_leader_path(5, edges, np.array([1.0, 0, 0, 0, 0])) == [2, 3, 4]
    assert followers_without_leader_path(4, edges, np.array([0, 1.0, 0, 2.0])) == []


def test_graph_from_edges_matches_the_laws_path_graph() -> None:
    graph = graph_from_edges(3, [(0, 1, 1.0), (1, 2, 1.0)], np.array([1.0, 0.0, 0.0]))
    assert graph.n == 3 and graph.is_connected() and graph.reaches_leader()
    assert graph.neighbours(1).tolist() == [0, 2]
    np.testing.assert_array_equal(graph.pins, [1.0, 0.0, 0.0])


@settings(max_examples=200, deadline=None)
@given(
    count=st.integers(1, 8),
    pairs=st.lists(st.tuples(st.integers(0, 7), st.integers(0, 7)), max_size=12),
    pinned=st.sets(st.integers(0, 7), max_size=3),
)
def test_leader_reachability_agrees_with_the_laws_graph(count: int, pairs, pinned) -> None:
    edges = list({(min(i, j), max(i, j), 1.0) for i, j in pairs if i != j and i < count and j < count})
    pins = np.array([1.0 if k in pinned else 0.0 for k in range(count)])
    graph = graph_from_edges(count, edges, pins)
    assert (not followers_without_leader_path(count, edges, pins)) == graph.reaches_leader()
