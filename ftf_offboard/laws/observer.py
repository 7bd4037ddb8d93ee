"""The fixed-time disturbance observer (24) of Lemma 2 and its settling-time bound (25)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ftf_offboard.laws.sig import sig


@dataclass(frozen=True)
class ObserverGains:
    """Gains of (24), shared by the three axes.

    ``rho1 = 6`` and ``rho2 = 3`` are the paper's. The paper gives neither ``rho3`` nor ``alpha``:
    ``rho3 = 2.5`` rad/s³ exceeds the largest bound on |d/dt(d/J)| of Table 1's disturbances
    (1.364 rad/s³, pitch) with margin, and satisfies ρ1/h(ρ1) > ρ3 + L2 of (25); ``alpha = 1.5`` is
    the exponent of the uniform robust exact differentiator (Cruz-Zavala, Moreno, Fridman 2011),
    whose |σ|^{3/2} term (24) generalizes.
    """

    rho1: float = 6.0
    rho2: float = 3.0
    rho3: float = 2.5
    alpha: float = 1.5

    def __post_init__(self) -> None:
        if min(self.rho1, self.rho2, self.rho3) <= 0.0:
            raise ValueError("ObserverGains: rho1, rho2 and rho3 must be > 0")
        if not self.alpha > 1.0:
            raise ValueError(f"ObserverGains: alpha must be > 1, got {self.alpha}")


def observer_derivatives(rate: ArrayLike, rate_estimate: ArrayLike,
                         disturbance_estimate: ArrayLike, control_accel: ArrayLike,
                         gains: ObserverGains) -> tuple[np.ndarray, np.ndarray]:
    """Right-hand side of (24), per axis, all arrays ``(n, 3)`` (roll, pitch, yaw):

        dω̂/dt  = u + d̂' + ρ1 sig^{1/2}(ω − ω̂) + ρ2 sig^α(ω − ω̂)
        dd̂'/dt = ρ3 sign(ω − ω̂)

    ``rate`` ω: measured Euler-angle rates (rad/s); ``rate_estimate`` ω̂ (rad/s);
    ``disturbance_estimate`` d̂' = estimate of d/J (rad/s²); ``control_accel`` u: the control's
    angular acceleration (l/J_1 τ_1, l/J_2 τ_2, c/J_3 τ_3) (rad/s²).
    Returns ``(d_rate_estimate, d_disturbance_estimate)`` in rad/s² and rad/s³.
    """
    error = np.asarray(rate, dtype=float) - np.asarray(rate_estimate, dtype=float)
    d_rate = (np.asarray(control_accel, dtype=float) + np.asarray(disturbance_estimate, dtype=float)
              + gains.rho1 * sig(error, 0.5) + gains.rho2 * sig(error, gains.alpha))
    return d_rate, gains.rho3 * np.sign(error)


def observer_step(rate: ArrayLike, rate_estimate: ArrayLike, disturbance_estimate: ArrayLike,
                  control_accel: ArrayLike, gains: ObserverGains, dt: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Advance (24) by ``dt`` seconds with explicit (forward) Euler; returns ``(ω̂, d̂')``.

    The discontinuous terms make the discrete observer chatter, so the step sets the residual
    error of d̂': it is O(ρ1²·dt) (the discretized super-twisting's σ1 ~ dt², σ2 ~ dt), measured
    with Table 1's disturbances at about 11·dt rad/s² for ρ1 = 6 whatever ρ3 (1.1e-2 at 1 ms,
    5.6e-3 at 0.5 ms). Initialize ω̂ with the measured rate and d̂' with 0 (or a prior). Shapes
    as :func:`observer_derivatives`.
    """
    if not dt > 0.0:
        raise ValueError(f"observer_step: dt must be > 0, got {dt}")
    d_rate, d_disturbance = observer_derivatives(rate, rate_estimate, disturbance_estimate,
                                                 control_accel, gains)
    return (np.asarray(rate_estimate, dtype=float) + dt * d_rate,
            np.asarray(disturbance_estimate, dtype=float) + dt * d_disturbance)


def observer_settling_bound(gains: ObserverGains, disturbance_rate_bound: float) -> float:
    """Upper bound (25) on the settling time of (24) for one axis, seconds.

    Reconstructed as a two-phase estimate in the manner of the uniform robust exact
    differentiator (E. Cruz-Zavala, J. A. Moreno, L. M. Fridman, "Uniform robust exact
    differentiator", IEEE Trans. Automatic Control 56(11):2727–2733, 2011; the paper's ref. [35]):
    the ρ2 sig^α term brings any |σ1(0)| down to ε within 1/(ρ2(α−1)ε^{α−1}); from there the
    super-twisting part (ρ1, ρ3) converges within (2√ε/ρ1)·K. With L2 =
    ``disturbance_rate_bound`` (bound on |d/dt(d/J)|, rad/s³), m = ρ3 − L2, M = ρ3 + L2,
    h(ρ1) = 1/ρ1 + (2e/(m ρ1))^{1/3} and K = 1 + 1/(m (1/M − h(ρ1)/ρ1)):

        T_f(ε) = 1/(ρ2 (α − 1) ε^{α−1}) + (2 ε^{1/2}/ρ1) K,   ε* = (ρ1/(ρ2 K))^{1/(α − 1/2)}

    ε* minimizes T_f(ε) (dT_f/dε = 0; the paper's printed minimizer does not, SPEC.md). The
    conditions are ρ3 > L2 and ρ1/h(ρ1) > M; otherwise ``ValueError``. The bound covers any
    initial rate error σ1(0), with d̂'(0) such that |σ2(0)| stays within the disturbance bound:
    the sign channel cannot shrink σ2 faster than ρ3 + L2, so σ2(0) is not arbitrary (SPEC.md).
    """
    rate_bound = float(disturbance_rate_bound)
    low, high = gains.rho3 - rate_bound, gains.rho3 + rate_bound
    if not low > 0.0:
        raise ValueError(f"observer_settling_bound: need rho3 > L2, got rho3={gains.rho3}, "
                         f"L2={rate_bound}")
    h = 1.0 / gains.rho1 + (2.0 * math.e / (low * gains.rho1)) ** (1.0 / 3.0)
    margin = 1.0 / high - h / gains.rho1
    if not margin > 0.0:
        raise ValueError(f"observer_settling_bound: need rho1/h(rho1) > rho3 + L2, got "
                         f"{gains.rho1 / h:.4g} <= {high:.4g}")
    k = 1.0 + 1.0 / (low * margin)
    epsilon = (gains.rho1 / (gains.rho2 * k)) ** (1.0 / (gains.alpha - 0.5))
    return (1.0 / (gains.rho2 * (gains.alpha - 1.0) * epsilon ** (gains.alpha - 1.0))
            + 2.0 * math.sqrt(epsilon) * k / gains.rho1)
