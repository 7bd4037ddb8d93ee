"""Which vehicle takes which formation slot, and how close the vehicles come to each other.

Pure numpy/scipy functions, vectorized over vehicles.

A slot is the point vehicle i is driven to by the tracking error (11): p_d + Δ_k − Δ̄. The
configured order pairs vehicle i with slot i; from starts mirrored to the slots that order sends
vehicles across each other. :func:`assign_slots` picks the pairing of least total squared
travel instead (the linear assignment problem, solved exactly by scipy's Jonker–Volgenant
``linear_sum_assignment``); with squared distances the optimal straight-line paths of a
synchronous move never cross (the classic exchange argument: swapping the ends of two crossing
paths lowers the sum of squares).

:func:`nearest_separation` is each vehicle's distance to its nearest neighbour, from a k-d tree
(dense below :data:`DENSE_MAX_VEHICLES`, O(n log n) beyond, so it runs every control tick at
hundreds of vehicles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

DENSE_MAX_VEHICLES = 40
"""Up to this many vehicles the pairwise distances are one dense (n, n) numpy array; beyond, a
k-d tree (O(n log n)). Measured here on a loaded machine: at 3 vehicles 23–97 µs dense against
160–250 µs for the tree, the two even near 40, at 1000 vehicles the tree 1.9–3.4 ms."""


def slot_points(offsets: np.ndarray, leader_position: np.ndarray) -> np.ndarray:
    """The formation's slots p_d + Δ_k − Δ̄, ``(n, 3)`` ENU metres, for offsets ``(n, 3)``."""
    offsets = np.asarray(offsets, dtype=float)
    return np.asarray(leader_position, dtype=float) + offsets - offsets.mean(axis=0)


@dataclass(frozen=True)
class SlotAssignment:
    """Vehicle i flies slot ``slots[i]`` (a permutation of 0..n−1).

    Attributes:
        slots: ``(n,)`` slot index of each vehicle.
        squared_travel_m2: Σ_i ‖p_i − slot_{slots[i]}‖², m².
        configured_squared_travel_m2: the same sum with vehicle i on slot i (the file's order), m².
    """

    slots: np.ndarray
    squared_travel_m2: float
    configured_squared_travel_m2: float

    def offsets(self, configured: np.ndarray) -> np.ndarray:
        """The offsets Δ reordered so that row i is vehicle i's assigned slot."""
        return np.asarray(configured, dtype=float)[self.slots]

    @property
    def changed(self) -> bool:
        """True when some vehicle flies another slot than its configured one."""
        return bool(np.any(self.slots != np.arange(self.slots.size)))


def assign_slots(positions: np.ndarray, slots: np.ndarray) -> SlotAssignment:
    """The pairing of vehicles at ``positions`` ``(n, 3)`` with ``slots`` ``(n, 3)`` (both ENU
    metres) of least total squared travel. Ties keep the configured order where it is optimal."""
    positions = np.asarray(positions, dtype=float)
    slots = np.asarray(slots, dtype=float)
    cost = ((positions[:, None, :] - slots[None, :, :]) ** 2).sum(axis=2)
    configured = float(np.trace(cost))
    rows, columns = linear_sum_assignment(cost)
    order = np.empty(len(positions), dtype=np.intp)
    order[rows] = columns
    best = float(cost[rows, columns].sum())
    if configured <= best * (1.0 + 1e-12):
        order = np.arange(len(positions), dtype=np.intp)
        best = configured
    return SlotAssignment(order, best, configured)


def nearest_separation(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each vehicle's distance to its nearest other vehicle (m) and that neighbour's index, for
    ``positions`` ``(n, 3)`` ENU metres; ``inf`` and ``-1`` with fewer than two vehicles."""
    positions = np.asarray(positions, dtype=float)
    count = len(positions)
    if count < 2:
        return np.full(count, np.inf), np.full(count, -1, dtype=np.intp)
    if count <= DENSE_MAX_VEHICLES:
        gaps = positions[:, None, :] - positions[None, :, :]
        squared = np.einsum("ijk,ijk->ij", gaps, gaps)
        np.fill_diagonal(squared, np.inf)
        neighbours = np.argmin(squared, axis=1)
        return np.sqrt(squared[np.arange(count), neighbours]), neighbours.astype(np.intp)
    distances, neighbours = cKDTree(positions).query(positions, k=2)
    return distances[:, 1], neighbours[:, 1].astype(np.intp)


def closest_pair(positions: np.ndarray) -> tuple[float, int, int]:
    """The smallest distance between two of ``positions`` ``(n, 3)`` (m) and that pair (i < j);
    ``(inf, -1, -1)`` with fewer than two vehicles."""
    distances, neighbours = nearest_separation(positions)
    if distances.size < 2:
        return float("inf"), -1, -1
    i = int(np.argmin(distances))
    j = int(neighbours[i])
    return float(distances[i]), min(i, j), max(i, j)
