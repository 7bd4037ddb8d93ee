"""The fixed-time attitude tracking law with disturbance compensation (27) of Theorem 2."""

from __future__ import annotations

from dataclasses import dataclass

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


def control_effectiveness(inertia: ArrayLike, arm_length: ArrayLike,
                          yaw_coefficient: ArrayLike) -> np.ndarray:
    """Angular acceleration per unit torque command of (3): (l/J_1, l/J_2, c/J_3), ``(n|1, 3)``.

    ``inertia`` kg·m² ``(3,)`` or ``(n, 3)``; ``arm_length`` m and ``yaw_coefficient`` scalars or
    ``(n,)``. Multiply τ by it to get the control's rad/s² (the observer's ``control_accel``).
    """
    inertia_array = np.atleast_2d(np.asarray(inertia, dtype=float))
    arm = np.reshape(np.asarray(arm_length, dtype=float), (-1, 1))
    yaw = np.reshape(np.asarray(yaw_coefficient, dtype=float), (-1, 1))
    lever = np.concatenate(np.broadcast_arrays(arm, arm, yaw), axis=1)
    return lever / inertia_array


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
    angular_accel = (np.asarray(accel_desired, dtype=float)
                     + gains.ap * (sig(angle_error, gains.beta1)
                                   + sig(angle_error, gains.beta1_prime))
                     + gains.ad * (sig(rate_error, gains.beta2)
                                   + sig(rate_error, gains.beta2_prime))
                     - np.asarray(disturbance_estimate, dtype=float))
    return angular_accel / control_effectiveness(inertia, arm_length, yaw_coefficient)
