"""The fixed-time consensus position law (10) on the tracking error (11), and its baselines."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from ftf_offboard.laws.graph import Graph
from ftf_offboard.laws.sig import sig

#: Schemes :func:`consensus_acceleration` accepts by name.
#: ``fixed_time``: (10) as written, the α1 and α1' terms (Theorem 1).
#: ``finite_time``: the α1 terms only, the finite-time baseline of the paper's Figure 7.
#: ``linear``: (10) with every exponent 1, i.e. the linear PD consensus with gains 2kp, 2kd,
#: equal to the fixed-time law wherever an error component is ±1.
SCHEMES: tuple[str, ...] = ("fixed_time", "finite_time", "linear")


@dataclass(frozen=True)
class ConsensusGains:
    """Gains of (10). Defaults: the paper's Section 4 (kp = 3.5, kd = 4.5, α1 = 3/4).

    ``alpha1_prime`` (α1' > 1) is not given by the paper; 5/4 mirrors α1 = 3/4 about 1,
    the value SPEC.md discusses (docs/laws.md). ``kp``/``kd`` are scalars or
    ``(n,)`` per-vehicle arrays (units 1/s² and 1/s for the linear case); the exponents are
    shared by all vehicles because edge terms must be odd in (i, j).
    """

    kp: float | np.ndarray = 3.5
    kd: float | np.ndarray = 4.5
    alpha1: float = 0.75
    alpha1_prime: float = 1.25

    def __post_init__(self) -> None:
        if np.any(np.asarray(self.kp) <= 0) or np.any(np.asarray(self.kd) <= 0):
            raise ValueError("ConsensusGains: kp and kd must be > 0")
        if not 0.0 < self.alpha1 < 1.0:
            raise ValueError(f"ConsensusGains: alpha1 must be in (0, 1), got {self.alpha1}")
        if not self.alpha1_prime > 1.0:
            raise ValueError(f"ConsensusGains: alpha1_prime must be > 1, got {self.alpha1_prime}")

    @property
    def alpha2(self) -> float:
        """α2 = 2α1/(1 + α1), the velocity exponent paired with α1 (Theorem 1)."""
        return 2.0 * self.alpha1 / (1.0 + self.alpha1)

    @property
    def alpha2_prime(self) -> float:
        """α2' = 2α1'/(1 + α1'), the velocity exponent paired with α1' (Theorem 1)."""
        return 2.0 * self.alpha1_prime / (1.0 + self.alpha1_prime)

    @cached_property
    def gain_columns(self) -> tuple[np.ndarray, np.ndarray]:
        """kp and kd as ``(1, 1)`` or ``(n, 1)`` columns, ready to scale ``(n, 3)`` sums."""
        return (np.asarray(self.kp, dtype=float).reshape(-1, 1),
                np.asarray(self.kd, dtype=float).reshape(-1, 1))

    @cached_property
    def column_exponents(self) -> tuple[np.ndarray, np.ndarray]:
        """``(6,)`` exponents (α1 ×3, α2 ×3) and (α1' ×3, α2' ×3) for the columns of [e, ė]."""
        return (np.repeat([self.alpha1, self.alpha2], 3),
                np.repeat([self.alpha1_prime, self.alpha2_prime], 3))


def check_scheme(scheme: str) -> str:
    """Return ``scheme`` if it is one of :data:`SCHEMES`, else raise ``ValueError`` naming them."""
    if scheme not in SCHEMES:
        raise ValueError(f"unknown consensus scheme {scheme!r}; valid: {', '.join(SCHEMES)}")
    return scheme


def tracking_error(positions: ArrayLike, velocities: ArrayLike, offsets: ArrayLike,
                   leader_position: ArrayLike, leader_velocity: ArrayLike
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Tracking error (11): e_i = p_i − p_d − Δ_i + Δ̄ and ė_i = v_i − ṗ_d, with Δ̄ = mean Δ_i.

    ``positions``, ``velocities``, ``offsets``: ``(n, 3)`` in m, m/s, m; ``leader_*``: ``(3,)``.
    Returns ``(e, e_dot)``, each ``(n, 3)`` in m and m/s. e_i − e_j = p_i − p_j − Δ_ij.
    """
    offsets_array = np.asarray(offsets, dtype=float)
    error = (np.asarray(positions, dtype=float) - np.asarray(leader_position, dtype=float)
             - offsets_array + np.add.reduce(offsets_array, axis=0) / len(offsets_array))
    error_rate = np.asarray(velocities, dtype=float) - np.asarray(leader_velocity, dtype=float)
    return error, error_rate


def _exponent_rows(gains: ConsensusGains, scheme: str) -> tuple[np.ndarray | float, ...]:
    """Exponents of each term pair of (10) for ``scheme``, one per column of [e, ė] ``(…, 6)``."""
    if scheme == "fixed_time":
        return gains.column_exponents
    if scheme == "finite_time":
        return gains.column_exponents[:1]
    return (1.0, 1.0)


def consensus_acceleration(positions: ArrayLike, velocities: ArrayLike, graph: Graph,
                           offsets: ArrayLike, leader_position: ArrayLike,
                           leader_velocity: ArrayLike, leader_acceleration: ArrayLike,
                           gains: ConsensusGains, scheme: str = "fixed_time") -> np.ndarray:
    """Desired acceleration μ_i of every follower, the distributed law (10), ``(n, 3)`` m/s².

        μ_i = − Σ_j a_ij [kp sig^α1(e_i − e_j) + kd sig^α2(ė_i − ė_j)
                          + kp sig^α1'(e_i − e_j) + kd sig^α2'(ė_i − ė_j)]
              − b_i [kp sig^α1(e_i) + kd sig^α2(ė_i) + kp sig^α1'(e_i) + kd sig^α2'(ė_i)] + p̈_d

    with −b_i on all four leader terms (the reading the proof (14)–(17) needs; SPEC.md). Inputs
    as :func:`tracking_error`, ``leader_acceleration`` ``(3,)`` m/s², ``graph`` with
    ``graph.n == n``. ``scheme`` picks the exponents (:data:`SCHEMES`); unknown → ValueError.
    Cost O(n + edges): each exponent is applied once to the stacked edge and leader errors.
    """
    rows = _exponent_rows(gains, check_scheme(scheme))
    error, error_rate = tracking_error(positions, velocities, offsets, leader_position,
                                       leader_velocity)
    if error.shape != (graph.n, 3):
        raise ValueError(f"consensus_acceleration: states are {error.shape}, graph has "
                         f"{graph.n} vehicles")
    own = np.concatenate([error, error_rate], axis=1)
    stacked = np.concatenate([own[graph.edges_i] - own[graph.edges_j], own])
    terms = sig(stacked, rows[0])
    for exponents in rows[1:]:
        terms += sig(stacked, exponents)
    edge_count = graph.edges_i.size
    sums = graph.neighbour_sum(terms[:edge_count]) + graph.pins[:, None] * terms[edge_count:]
    kp, kd = gains.gain_columns
    return (-kp * sums[:, :3] - kd * sums[:, 3:]
            + np.asarray(leader_acceleration, dtype=float))
