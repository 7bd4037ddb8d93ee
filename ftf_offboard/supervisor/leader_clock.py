"""The leader's time τ during the formation phase, which an operator can hold and resume.

τ advances at a rate r: 1 while the formation flies, 0 while it holds. A change of r takes
``ramp_s`` seconds, r(t) = r0 + (r1 − r0)·q(u), u = (t − t0)/ramp_s, with q the quintic of
:func:`ftf_offboard.trajectories.ramp_rate` (0 → 1, zero slope and curvature at both ends), so
the leader seen by (10),

    p_d(τ),  ṗ_d = p_d'(τ)·r,  p̈_d = p_d''(τ)·r² + p_d'(τ)·ṙ,

comes to rest on its own path (and leaves it again) with bounded acceleration and jerk, never
with a velocity step. τ = τ0 + r0·(t − t0) + (r1 − r0)·ramp_s·Q(u), Q = ∫q: exact, not summed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ftf_offboard.trajectories import Trajectory, ramp_rate

Sample = tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass
class LeaderClock:
    """τ from clock time, held or running (see the module docstring).

    Attributes:
        start_s: clock time at which τ = 0 (the formation's start).
        ramp_s: seconds a hold or a resume takes, > 0.
    """

    start_s: float
    ramp_s: float
    _t0: float = math.nan
    _tau0: float = 0.0
    _rate0: float = 1.0
    _rate1: float = 1.0

    def __post_init__(self) -> None:
        self._t0 = self.start_s

    def _state(self, now_s: float) -> tuple[float, float, float]:
        """τ, r, ṙ at ``now_s``."""
        elapsed = now_s - self._t0  # negative before the start: the leader waits at rest
        if self._rate0 == self._rate1:
            return self._tau0 + self._rate0 * elapsed, self._rate0, 0.0
        change = self._rate1 - self._rate0
        if elapsed >= self.ramp_s:
            tau = self._tau0 + self._rate0 * self.ramp_s + change * self.ramp_s * 0.5
            return tau + self._rate1 * (elapsed - self.ramp_s), self._rate1, 0.0
        q, integral, slope = ramp_rate(elapsed / self.ramp_s)
        tau = self._tau0 + self._rate0 * elapsed + change * self.ramp_s * integral
        return tau, self._rate0 + change * q, change * slope / self.ramp_s

    def tau(self, now_s: float) -> float:
        """The leader's time at ``now_s``, seconds."""
        return self._state(now_s)[0]

    @property
    def holding(self) -> bool:
        """True once a hold was asked for (and no resume since)."""
        return self._rate1 == 0.0

    def _change(self, now_s: float, rate: float) -> None:
        tau, current, _ = self._state(now_s)
        self._t0, self._tau0, self._rate0, self._rate1 = now_s, tau, current, rate

    def hold(self, now_s: float) -> None:
        """Bring τ to a stop over ``ramp_s`` (the leader slows to rest on its path)."""
        self._change(now_s, 0.0)

    def resume(self, now_s: float) -> None:
        """Bring τ back to real time over ``ramp_s``."""
        self._change(now_s, 1.0)

    def sample(self, leader: Trajectory, now_s: float, ahead_s: float = 0.0) -> Sample:
        """The leader at ``now_s`` (+ ``ahead_s`` of clock time at the present rate): p_d, ṗ_d,
        p̈_d with the chain rule through τ."""
        tau, rate, rate_change = self._state(now_s)
        position, velocity, acceleration = leader.sample(tau + rate * ahead_s)
        return position, velocity * rate, acceleration * rate * rate + velocity * rate_change
