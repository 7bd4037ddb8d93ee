"""Measures of the formation objective (5): per-vehicle error norms and convergence times."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def formation_error_norms(positions: ArrayLike, offsets: ArrayLike,
                          leader_position: ArrayLike) -> np.ndarray:
    """‖e_i‖ with e_i = p_i − p_d − Δ_i + Δ̄ from (11), metres.

    ``positions`` ``(n, 3)`` (or ``(T, n, 3)`` for a time series), ``offsets`` ``(n, 3)``,
    ``leader_position`` ``(3,)`` (or ``(T, 3)``). Returns ``(n,)`` (or ``(T, n)``). All e_i = 0
    is exactly objective (5): p_i − p_j = Δ_ij and the centroid on p_d.
    """
    offsets_array = np.asarray(offsets, dtype=float)
    leader = np.asarray(leader_position, dtype=float)[..., None, :]
    error = (np.asarray(positions, dtype=float) - leader - offsets_array
             + np.add.reduce(offsets_array, axis=0) / len(offsets_array))
    return np.linalg.norm(error, axis=-1)


def convergence_time(times: ArrayLike, values: ArrayLike, threshold: float) -> float | None:
    """First time after which ``values`` stay below ``threshold`` up to the end, or ``None``.

    ``times`` and ``values`` are ``(T,)``; "below" is strict. Returns ``times[k]`` for the
    smallest k with ``values[k:] < threshold``: ``times[0]`` if every value is below, ``None`` if
    the last one is not (the signal has not settled within the record).
    """
    time_array = np.asarray(times, dtype=float)
    value_array = np.asarray(values, dtype=float)
    if time_array.ndim != 1 or time_array.shape != value_array.shape:
        raise ValueError(f"convergence_time: times {time_array.shape} and values "
                         f"{value_array.shape} must be equal 1-D shapes")
    if time_array.size == 0:
        return None
    above = ~(value_array < threshold)
    if above[-1]:
        return None
    if not above.any():
        return float(time_array[0])
    last_above = int(np.flatnonzero(above)[-1])
    return float(time_array[last_above + 1])
