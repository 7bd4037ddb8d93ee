"""Formation geometry: named shapes to offsets Δ_i, and the follower graph of a config.

Offsets are the Δ_i of the tracking error (11), e_i = p_i − p_d − Δ_i + Δ̄, world ENU metres,
an (n, 3) float64 array in vehicle order. Every named shape is horizontal (z = 0) and centred
(Σ Δ_i = 0), so the formation's centroid is the leader's point; the law itself subtracts Δ̄,
so explicit offsets need not be centred.
"""

from __future__ import annotations

import math

import numpy as np

from ftf_offboard.laws.graph import Graph

#: Named shapes understood by :func:`shape_offsets` (and by the config's ``formation.shape``).
SHAPES = ("polygon", "line", "grid")


def polygon_offsets(count: int, radius_m: float, first_angle_rad: float = math.pi / 2) -> np.ndarray:
    """Vertices of a regular polygon of circumradius ``radius_m``, counter-clockwise.

    Δ_k = R (cos θ_k, sin θ_k, 0), θ_k = first_angle + 2πk/count. With count 3, R 1 and the
    first angle π/2 this is the paper's triangle (37): Δ1 = (0, 1, 0), Δ2 = (−√3/2, −1/2, 0),
    Δ3 = (√3/2, −1/2, 0). One vehicle sits at the centre.
    """
    if count == 1:
        return np.zeros((1, 3))
    angles = first_angle_rad + 2.0 * math.pi * np.arange(count) / count
    return np.column_stack([radius_m * np.cos(angles), radius_m * np.sin(angles), np.zeros(count)])


def _rotated_about_z(points_xy: np.ndarray, heading_rad: float) -> np.ndarray:
    """Horizontal points (k, 2) rotated by ``heading_rad`` (counter-clockwise from East), as (k, 3)."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    x, y = points_xy[:, 0], points_xy[:, 1]
    return np.column_stack([c * x - s * y, s * x + c * y, np.zeros(len(points_xy))])


def line_offsets(count: int, spacing_m: float, heading_rad: float = 0.0) -> np.ndarray:
    """``count`` points ``spacing_m`` apart on a line through the origin along ``heading_rad``."""
    along = (np.arange(count) - (count - 1) / 2.0) * spacing_m
    return _rotated_about_z(np.column_stack([along, np.zeros(count)]), heading_rad)


def grid_offsets(count: int, spacing_m: float, columns: int | None = None, heading_rad: float = 0.0) -> np.ndarray:
    """``count`` points on a square-cell grid, row by row, centred on their mean.

    ``columns`` defaults to ⌈√count⌉. Rows run along ``heading_rad``; the first vehicle is at
    the first row's first column, the last row may be partly filled.
    """
    width = columns if columns is not None else math.ceil(math.sqrt(count))
    index = np.arange(count)
    cells = np.column_stack([index % width, -(index // width)]).astype(float) * spacing_m
    return _rotated_about_z(cells - cells.mean(axis=0), heading_rad)


def shape_offsets(
    shape: str,
    count: int,
    *,
    spacing_m: float | None = None,
    radius_m: float | None = None,
    first_angle_rad: float = math.pi / 2,
    heading_rad: float = 0.0,
    columns: int | None = None,
) -> np.ndarray:
    """Offsets (count, 3) of a named shape from :data:`SHAPES`.

    A polygon takes ``radius_m`` (circumradius) or, failing that, ``spacing_m`` (side length,
    R = s / (2 sin(π/n))); a line and a grid take ``spacing_m``.
    """
    if shape == "polygon":
        if radius_m is None:
            if spacing_m is None:
                raise ValueError("a polygon needs radius_m or spacing_m")
            radius_m = spacing_m / (2.0 * math.sin(math.pi / count)) if count > 1 else 0.0
        return polygon_offsets(count, radius_m, first_angle_rad)
    if spacing_m is None:
        raise ValueError(f"a {shape} needs spacing_m")
    if shape == "line":
        return line_offsets(count, spacing_m, heading_rad)
    if shape == "grid":
        return grid_offsets(count, spacing_m, columns, heading_rad)
    raise ValueError(f"unknown shape {shape!r}, expected one of {', '.join(SHAPES)}")


Edge = tuple[int, int, float]
"""An undirected edge (i, j, a_ij) between follower indices."""


def followers_without_leader_path(count: int, edges: list[Edge], pins: np.ndarray) -> list[int]:
    """Followers with no path to a pinned follower (b_k > 0), in index order.

    The proof of Theorem 1 needs L + B positive definite, which holds exactly when this list is
    empty; a connected graph with at least one pin (Assumption 3) is the usual way to get it.
    """
    neighbours: list[list[int]] = [[] for _ in range(count)]
    for i, j, _ in edges:
        neighbours[i].append(j)
        neighbours[j].append(i)
    reached = [bool(pins[k] > 0) for k in range(count)]
    frontier = [k for k in range(count) if reached[k]]
    while frontier:
        k = frontier.pop()
        for j in neighbours[k]:
            if not reached[j]:
                reached[j] = True
                frontier.append(j)
    return [k for k in range(count) if not reached[k]]


def graph_from_edges(count: int, edges: list[Edge], pins: np.ndarray) -> Graph:
    """The laws' :class:`Graph` of ``count`` followers from an edge list and pins b_i (n,)."""
    edges_i = np.array([e[0] for e in edges], dtype=np.intp)
    edges_j = np.array([e[1] for e in edges], dtype=np.intp)
    weights = np.array([e[2] for e in edges], dtype=float)
    return Graph(edges_i, edges_j, weights, np.asarray(pins, dtype=float).reshape(count))
