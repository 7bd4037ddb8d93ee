"""The fixed-time attitude tracking law with disturbance compensation (27) of Theorem 2."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from ftf_offboard.frames import wrap_angle
from ftf_offboard.laws.sig import sig


@dataclass(frozen=True)
class AttitudeGains:
    """Gains of (27). Defaults: Section 4's ap = 3.5, ad = 4.5, β1 = 3/4; ``beta1_prime``
    (β1' > 1) is not given by the paper and is set equal to α1' = 5/4 as the paper pairs them."""

    ap: float = 3.5
    ad: float = 4.5
    beta1: float = 0.75
    beta1_prime: float = 1.25

    def __post_init__(self) -> None:
        if self.ap <= 0.0 or self.ad <= 0.0:
            raise ValueError("AttitudeGains: ap and ad must be > 0")
        if not 0.0 < self.beta1 < 1.0:
            raise ValueError(f"AttitudeGains: beta1 must be in (0, 1), got {self.beta1}")
        if not self.beta1_prime > 1.0:
            raise ValueError(f"AttitudeGains: beta1_prime must be > 1, got {self.beta1_prime}")

    @property
    def beta2(self) -> float:
        """β2 = 2β1/(1 + β1)."""
        return 2.0 * self.beta1 / (1.0 + self.beta1)

    @property
    def beta2_prime(self) -> float:
        """β2' = 2β1'/(1 + β1')."""
        return 2.0 * self.beta1_prime / (1.0 + self.beta1_prime)

    @cached_property
    def column_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(6,)`` gains (ap ×3, ad ×3), exponents (β1 ×3, β2 ×3) and (β1' ×3, β2' ×3) for the
        columns of [Θ_d − Θ, Θ̇_d − Θ̇]."""
        return (np.repeat([self.ap, self.ad], 3), np.repeat([self.beta1, self.beta2], 3),
                np.repeat([self.beta1_prime, self.beta2_prime], 3))


def control_effectiveness(inertia: ArrayLike, arm_length: ArrayLike,
                          yaw_coefficient: ArrayLike) -> np.ndarray:
    """Angular acceleration per unit torque command of (3): (l/J_1, l/J_2, c/J_3).

    ``inertia`` kg·m² ``(3,)`` or ``(n, 3)``; ``arm_length`` m and ``yaw_coefficient`` scalars or
    ``(n,)``. Returns ``(3,)`` when every argument is shared, else ``(n, 3)``. Multiply τ by it
    to get the control's rad/s² (the observer's ``control_accel``).
    """
    arm = np.asarray(arm_length, dtype=float)
    yaw = np.asarray(yaw_coefficient, dtype=float)
    if arm.ndim == 0 and yaw.ndim == 0:
        lever = np.array([arm, arm, yaw])
    else:
        arm, yaw = np.broadcast_arrays(arm, yaw)
        lever = np.stack([arm, arm, yaw], axis=-1)
    return lever / np.asarray(inertia, dtype=float)


def attitude_torque(angles: ArrayLike, rates: ArrayLike, angles_desired: ArrayLike,
                    rates_desired: ArrayLike, accel_desired: ArrayLike,
                    disturbance_estimate: ArrayLike, gains: AttitudeGains, inertia: ArrayLike,
                    arm_length: ArrayLike, yaw_coefficient: ArrayLike) -> np.ndarray:
    """Torque command τ ``(n, 3)`` of (27), per axis k (roll, pitch, yaw):

        τ_k = (J_k/l_k) [Θ̈_d + ap sig^β1(Θ_d − Θ) + ad sig^β2(Θ̇_d − Θ̇)
                         + ap sig^β1'(Θ_d − Θ) + ad sig^β2'(Θ̇_d − Θ̇) − d̂'_k]

    with l_k the arm length for roll and pitch and the yaw coefficient c for yaw. Angles (rad),
    rates (rad/s), ``accel_desired`` Θ̈_d (rad/s²), ``disturbance_estimate`` d̂' (rad/s², the
    observer's estimate of d/J): all ``(n, 3)``. Angle errors are wrapped to (−π, π], so a yaw
    reference across ±π turns the short way. ``inertia`` ``(3,)`` or ``(n, 3)`` kg·m²;
    ``arm_length`` m, ``yaw_coefficient``: scalars or ``(n,)``. Units of τ follow (3):
    l·τ_{1,2} and c·τ_3 are N·m.
    """
    angle_error = wrap_angle(np.asarray(angles_desired, dtype=float)
                             - np.asarray(angles, dtype=float))
    rate_error = np.asarray(rates_desired, dtype=float) - np.asarray(rates, dtype=float)
    errors = np.concatenate([angle_error, rate_error], axis=-1)
    weights, near_zero, far_from_zero = gains.column_terms
    feedback = weights * (sig(errors, near_zero) + sig(errors, far_from_zero))
    angular_accel = (np.asarray(accel_desired, dtype=float) + feedback[..., :3] + feedback[..., 3:]
                     - np.asarray(disturbance_estimate, dtype=float))
    return angular_accel / control_effectiveness(inertia, arm_length, yaw_coefficient)
