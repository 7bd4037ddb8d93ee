"""Which vehicle takes which formation slot, and how close the vehicles come to each other.

Pure functions, vectorized over vehicles; the two searches are numba kernels.

A slot is the point vehicle i is driven to by the tracking error (11): p_d + Δ_k − Δ̄. The
configured order pairs vehicle i with slot i; from starts mirrored to the slots that order sends
vehicles across each other. :func:`assign_slots` picks the pairing of least total squared
travel instead (the linear assignment problem, solved exactly by the shortest augmenting path
method of Jonker and Volgenant in Crouse's form, the one scipy's ``linear_sum_assignment``
implements, against which ``tests/test_slots.py`` checks it); with squared distances the
optimal straight-line paths of a synchronous move never cross (the classic exchange argument:
swapping the ends of two crossing paths lowers the sum of squares).

:func:`nearest_separation` is each vehicle's distance to its nearest neighbour, by a sweep over
the vehicles sorted along their widest axis (O(n log n) for a spread-out fleet, so it runs every
control tick at hundreds of vehicles: 9 µs at 100, 0.18 ms at 1000, against 85 µs and 0.81 ms
for scipy's k-d tree, measured here).

Both were scipy's (``linear_sum_assignment`` and a k-d tree) until 2026-12-25: importing
``scipy.optimize`` and ``scipy.spatial`` took 0.54 s of every ``fly``, ``agent`` and ``demo``
start, half of ``fly``'s start-up. The kernels are compiled once per machine (``cache=True``) and
loaded by :func:`warm_up`, which ``Flight.run`` calls before any socket opens, so neither a tick
nor a vehicle's first samples (waiting in a socket) wait on them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@njit(cache=True)
def _least_cost_assignment(cost: np.ndarray) -> np.ndarray:
    """Row i's column in the assignment of least total ``cost`` ``(n, n)`` (finite): one
    shortest augmenting path per row over the reduced costs, with the row and column duals
    updated after each (Crouse, "On implementing 2D rectangular assignment algorithms", 2016)."""
    n = cost.shape[0]
    row_dual = np.zeros(n)
    column_dual = np.zeros(n)
    column_of_row = np.full(n, -1, np.int64)
    row_of_column = np.full(n, -1, np.int64)
    path = np.full(n, -1, np.int64)
    shortest = np.empty(n)
    remaining = np.empty(n, np.int64)
    rows_seen = np.zeros(n, np.bool_)
    columns_seen = np.zeros(n, np.bool_)
    for start_row in range(n):
        shortest[:] = np.inf
        rows_seen[:] = False
        columns_seen[:] = False
        for k in range(n):
            remaining[k] = n - 1 - k
        left = n
        reached = 0.0
        row = start_row
        sink = -1
        while sink == -1:
            rows_seen[row] = True
            lowest = np.inf
            lowest_at = -1
            for k in range(left):
                column = remaining[k]
                reduced = reached + cost[row, column] - row_dual[row] - column_dual[column]
                if reduced < shortest[column]:
                    path[column] = row
                    shortest[column] = reduced
                if shortest[column] < lowest or (shortest[column] == lowest and row_of_column[column] == -1):
                    lowest = shortest[column]
                    lowest_at = k
            reached = lowest
            column = remaining[lowest_at]
            if row_of_column[column] == -1:
                sink = column
            else:
                row = row_of_column[column]
            columns_seen[column] = True
            left -= 1
            remaining[lowest_at] = remaining[left]
        row_dual[start_row] += reached
        for other in range(n):
            if rows_seen[other] and other != start_row:
                row_dual[other] += reached - shortest[column_of_row[other]]
        for column in range(n):
            if columns_seen[column]:
                column_dual[column] -= reached - shortest[column]
        column = sink
        while True:
            row = path[column]
            row_of_column[column] = row
            previous = column_of_row[row]
            column_of_row[row] = column
            column = previous
            if row == start_row:
                break
    return column_of_row


@njit(cache=True)
def _nearest_by_sweep(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each row's squared distance to its nearest other row of ``positions`` ``(n, 3)``, n ≥ 2,
    and that row (the lowest index among equally near ones). The rows are sorted along the
    axis of widest spread (so a fleet lined up north–south is swept north to south, not all
    at one x); from each vehicle the sweep walks both ways along it until the gap on that
    axis alone exceeds the nearest found so far."""
    count = positions.shape[0]
    axis = 0
    widest = -1.0
    for candidate in range(3):
        spread = positions[:, candidate].max() - positions[:, candidate].min()
        if spread > widest:
            widest = spread
            axis = candidate
    order = np.argsort(positions[:, axis], kind="mergesort")
    squared = np.full(count, np.inf)
    neighbours = np.full(count, -1, np.int64)
    for rank in range(count):
        i = order[rank]
        for direction in (1, -1):
            other_rank = rank + direction
            while 0 <= other_rank < count:
                j = order[other_rank]
                gap = positions[j, axis] - positions[i, axis]
                if gap * gap > squared[i]:
                    break
                dx = positions[j, 0] - positions[i, 0]
                dy = positions[j, 1] - positions[i, 1]
                dz = positions[j, 2] - positions[i, 2]
                distance = dx * dx + dy * dy + dz * dz
                if distance < squared[i] or (distance == squared[i] and j < neighbours[i]):
                    squared[i] = distance
                    neighbours[i] = j
                other_rank += direction
    return squared, neighbours


def warm_up() -> None:
    """Load (or, on a machine's first run, compile) both kernels now, not at a tick."""
    _least_cost_assignment(np.zeros((2, 2)))
    _nearest_by_sweep(np.zeros((2, 3)))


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
    if not np.isfinite(cost).all():
        raise ValueError("assign_slots: positions and slots must be finite")
    order = _least_cost_assignment(cost).astype(np.intp)
    best = float(cost[np.arange(len(positions)), order].sum())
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
    squared, neighbours = _nearest_by_sweep(positions)
    return np.sqrt(squared), neighbours.astype(np.intp)


def closest_pair(positions: np.ndarray) -> tuple[float, int, int]:
    """The smallest distance between two of ``positions`` ``(n, 3)`` (m) and that pair (i < j);
    ``(inf, -1, -1)`` with fewer than two vehicles."""
    distances, neighbours = nearest_separation(positions)
    if distances.size < 2:
        return float("inf"), -1, -1
    i = int(np.argmin(distances))
    j = int(neighbours[i])
    return float(distances[i]), min(i, j), max(i, j)
