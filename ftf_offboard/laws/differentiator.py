"""The first-order differentiating filter of Remark 1, eq. (30): Y(s) = s/(Tc s + 1) V(s)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

PAPER_TIME_CONSTANT_S = 0.01
"""Tc of Section 4, seconds."""


def differentiator_step(filter_state: ArrayLike, value: ArrayLike, dt: float,
                        tc: float = PAPER_TIME_CONSTANT_S) -> tuple[np.ndarray, np.ndarray]:
    """Advance (30) by one sample: ẋ_f = (v − x_f)/Tc, output y = (v − x_f)/Tc ≈ v̇.

    Discretized by backward (implicit) Euler, solved in closed form because the filter is linear:
    x_f ← (Tc·x_f + dt·v)/(Tc + dt), y = (v − x_f)/Tc. It is stable for every dt > 0 and, unlike
    forward Euler or a zero-order hold, returns the exact slope of a ramp in steady state, even
    when dt is close to Tc. ``filter_state`` and ``value`` have the same shape (any); ``dt``, ``tc``
    in seconds. Start the state at the first input (``filter_state = value``) so the output
    starts at zero, without an initial kick. Cascade two filters for a second derivative.
    Returns ``(new_filter_state, derivative)``; inputs are not modified.
    """
    if not dt > 0.0 or not tc > 0.0:
        raise ValueError(f"differentiator_step: dt and tc must be > 0, got dt={dt}, tc={tc}")
    signal = np.asarray(value, dtype=float)
    state = (tc * np.asarray(filter_state, dtype=float) + dt * signal) / (tc + dt)
    return state, (signal - state) / tc
