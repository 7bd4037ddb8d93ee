"""The follower graph of (10): symmetric weights a_ij as an undirected edge list, pins b_i.

The consensus law sums over neighbours; storing each undirected edge once and scattering its
two contributions with one ``bincount`` keeps the law O(edges). A dense n×n form would be
O(n²): about 150 ms per evaluation at n = 1000.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True, eq=False)
class Graph:
    """Undirected weighted follower graph with leader pinning weights (Assumption A3).

    Attributes:
        edges_i, edges_j: ``(E,)`` int vehicle indices of each edge's two ends, each undirected
            edge stored once, ``i != j``.
        weights: ``(E,)`` a_ij = a_ji > 0 of each edge.
        pins: ``(n,)`` b_i ≥ 0; b_i > 0 means follower i receives the leader's p_d, ṗ_d, p̈_d.
            Its length defines the number of vehicles ``n``.
    """

    edges_i: np.ndarray
    edges_j: np.ndarray
    weights: np.ndarray
    pins: np.ndarray
    _scatter_index: np.ndarray = field(init=False, repr=False)
    _flat_index_by_columns: dict[int, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        edges_i = np.asarray(self.edges_i, dtype=np.intp).reshape(-1)
        edges_j = np.asarray(self.edges_j, dtype=np.intp).reshape(-1)
        weights = np.asarray(self.weights, dtype=float).reshape(-1)
        pins = np.asarray(self.pins, dtype=float).reshape(-1)
        n = pins.size
        if not edges_i.size == edges_j.size == weights.size:
            raise ValueError("Graph: edges_i, edges_j and weights must have the same length")
        if edges_i.size and (min(edges_i.min(), edges_j.min()) < 0
                             or max(edges_i.max(), edges_j.max()) >= n):
            raise ValueError(f"Graph: edge endpoints must be vehicle indices in 0..{n - 1}")
        if np.any(edges_i == edges_j):
            raise ValueError("Graph: self-loops (i == j) are not allowed")
        if np.any(weights <= 0) or not np.all(np.isfinite(weights)):
            raise ValueError("Graph: edge weights a_ij must be finite and > 0")
        if np.any(pins < 0) or not np.all(np.isfinite(pins)):
            raise ValueError("Graph: pins b_i must be finite and >= 0")
        for name, value in (("edges_i", edges_i), ("edges_j", edges_j),
                            ("weights", weights), ("pins", pins)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_scatter_index", np.concatenate([edges_i, edges_j]))
        object.__setattr__(self, "_flat_index_by_columns", {})

    @property
    def n(self) -> int:
        """Number of follower vehicles."""
        return int(self.pins.size)

    @classmethod
    def from_adjacency(cls, adjacency: ArrayLike, pins: ArrayLike) -> Graph:
        """Build from a symmetric ``(n, n)`` weight matrix (zero diagonal) and ``(n,)`` pins."""
        matrix = np.asarray(adjacency, dtype=float)
        if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
            raise ValueError(f"Graph.from_adjacency: adjacency must be square, got {matrix.shape}")
        if not np.allclose(matrix, matrix.T):
            raise ValueError("Graph.from_adjacency: adjacency must be symmetric (a_ij = a_ji)")
        if np.any(np.diag(matrix) != 0):
            raise ValueError("Graph.from_adjacency: the diagonal must be zero (no self-loops)")
        pins_array = np.asarray(pins, dtype=float).reshape(-1)
        if pins_array.size != matrix.shape[0]:
            raise ValueError(
                f"Graph.from_adjacency: {pins_array.size} pins for {matrix.shape[0]} vehicles")
        edges_i, edges_j = np.nonzero(np.triu(matrix, k=1))
        return cls(edges_i, edges_j, matrix[edges_i, edges_j], pins_array)

    @classmethod
    def path(cls, n: int, pinned: Iterable[int] = (0,)) -> Graph:
        """Path 0–1–…–(n−1), unit weights, b_i = 1 for ``pinned`` (Section 4: n = 3, b_1 = 1)."""
        return cls(np.arange(n - 1), np.arange(1, n), np.ones(max(n - 1, 0)),
                   _pin_vector(n, pinned))

    @classmethod
    def ring(cls, n: int, pinned: Iterable[int] = (0,)) -> Graph:
        """Ring 0–1–…–(n−1)–0 (a path for n = 2), unit weights, b_i = 1 for ``pinned``."""
        if n < 3:
            return cls.path(n, pinned)
        return cls(np.arange(n), (np.arange(n) + 1) % n, np.ones(n), _pin_vector(n, pinned))

    def neighbours(self, i: int) -> np.ndarray:
        """Sorted indices j with a_ij > 0."""
        return np.sort(np.concatenate([self.edges_j[self.edges_i == i],
                                       self.edges_i[self.edges_j == i]]))

    def components(self) -> np.ndarray:
        """``(n,)`` connected-component label of each vehicle (the smallest index in it)."""
        labels = np.arange(self.n)
        changed = True
        while changed:
            smaller = np.minimum(labels[self.edges_i], labels[self.edges_j])
            updated = labels.copy()
            np.minimum.at(updated, self.edges_i, smaller)
            np.minimum.at(updated, self.edges_j, smaller)
            updated = updated[updated]
            changed = not np.array_equal(updated, labels)
            labels = updated
        return labels

    def is_connected(self) -> bool:
        """True when the follower graph is connected (A3's first half); true for n ≤ 1."""
        return self.n <= 1 or bool(np.all(self.components() == 0))

    def reaches_leader(self) -> bool:
        """True when every vehicle has a path to a pinned vehicle (b_k > 0): each connected
        component hears the leader. With :meth:`is_connected` this is Assumption A3."""
        if self.n == 0:
            return True
        labels = self.components()
        pinned_components = np.unique(labels[self.pins > 0])
        return bool(np.all(np.isin(labels, pinned_components)))

    def without(self, vehicles: Iterable[int]) -> Graph:
        """The graph on the remaining vehicles, renumbered 0..n−k−1 in their original order,
        keeping every edge and pin between them (for a formation that loses vehicles)."""
        removed = np.zeros(self.n, dtype=bool)
        removed[np.asarray(list(vehicles), dtype=np.intp)] = True
        new_index = np.cumsum(~removed) - 1
        keep = ~(removed[self.edges_i] | removed[self.edges_j])
        return Graph(new_index[self.edges_i[keep]], new_index[self.edges_j[keep]],
                     self.weights[keep], self.pins[~removed])

    def repeated(self, copies: int) -> Graph:
        """``copies`` disconnected copies of this graph, pins included; copy c holds vehicles
        c·n … c·n + n − 1. Runs independent formations (e.g. several scenarios) in one call."""
        shift = (np.arange(copies) * self.n)[:, None]
        return Graph((self.edges_i + shift).ravel(), (self.edges_j + shift).ravel(),
                     np.tile(self.weights, copies), np.tile(self.pins, copies))

    def neighbour_sum(self, edge_values: np.ndarray) -> np.ndarray:
        """Σ_j a_ij f(x_i − x_j) for every vehicle, from an odd f evaluated once per edge.

        ``edge_values`` is ``(E, 3)``: f(x_{edges_i} − x_{edges_j}) (unweighted). Because f is
        odd, edge (i, j) adds ``a_ij·f`` to vehicle i and ``−a_ij·f`` to vehicle j. Returns
        ``(n, 3)``; O(E), one ``bincount``.
        """
        columns = edge_values.shape[1]
        flat_index = self._flat_index_by_columns.get(columns)
        if flat_index is None:
            flat_index = (self._scatter_index[:, None] * columns + np.arange(columns)).reshape(-1)
            self._flat_index_by_columns[columns] = flat_index
        weighted = edge_values * self.weights[:, None]
        contributions = np.concatenate([weighted, -weighted]).reshape(-1)
        totals = np.bincount(flat_index, weights=contributions, minlength=self.n * columns)
        return totals.reshape(self.n, columns)


def _pin_vector(n: int, pinned: Iterable[int]) -> np.ndarray:
    """``(n,)`` pins: 1 at each index of ``pinned``, 0 elsewhere."""
    pins = np.zeros(n)
    pins[np.asarray(list(pinned), dtype=np.intp)] = 1.0
    return pins
