"""From desired acceleration to thrust and attitude: actuator limits, the map (23), normalized thrust.

The paper applies (23) to the raw μ of (10). SPEC.md shows that this diverges from the paper's own
initial state (|μ| ≈ 124 m/s² at t = 0); a real vehicle saturates its command, so
:func:`limit_acceleration` bounds μ before (23).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

STANDARD_GRAVITY_MPS2 = 9.81
"""g of Table 1, m/s²."""


@dataclass(frozen=True)
class ActuatorLimits:
    """Limits on the specific thrust vector f = μ + g e_z (m/s²) that a quadrotor can produce.

    Defaults are PX4's multicopter defaults for a vehicle hovering at half throttle
    (MPC_THR_HOVER = 0.5, so the thrust-to-weight ratio is 2):

    - ``max_tilt_rad``: angle between f and the vertical, ≤ 45° (MPC_TILTMAX_AIR = 45°).
    - ``max_accel_mps2``: thrust ceiling on |f| = T/m, 2g = 19.62 m/s² (full throttle).
    - ``min_vertical_accel_mps2``: floor on the vertical component f_z = μ_z + g,
      0.24g = 2.3544 m/s² (MPC_THR_MIN = 0.12 of full thrust). Keeps μ_z + g > 0 so the
      arctan of (23) never flips and the vehicle never commands inverted flight.
    """

    max_tilt_rad: float = math.radians(45.0)
    max_accel_mps2: float = 2.0 * STANDARD_GRAVITY_MPS2
    min_vertical_accel_mps2: float = 0.24 * STANDARD_GRAVITY_MPS2

    def __post_init__(self) -> None:
        if not 0.0 < self.max_tilt_rad < math.pi / 2:
            raise ValueError(f"ActuatorLimits: max_tilt_rad must be in (0, π/2), "
                             f"got {self.max_tilt_rad}")
        if not self.min_vertical_accel_mps2 > 0.0:
            raise ValueError("ActuatorLimits: min_vertical_accel_mps2 must be > 0")
        if not self.max_accel_mps2 > self.min_vertical_accel_mps2:
            raise ValueError("ActuatorLimits: max_accel_mps2 must exceed min_vertical_accel_mps2")


def limit_acceleration(mu: ArrayLike, limits: ActuatorLimits,
                       g: float = STANDARD_GRAVITY_MPS2) -> np.ndarray:
    """Saturate desired accelerations μ ``(n, 3)`` m/s² so that f = μ + g e_z is flyable.

    Vertical first (altitude has priority, as in PX4): f_z is clipped to
    [min_vertical_accel_mps2, max_accel_mps2]. Then the horizontal part keeps its direction and
    is scaled down to at most min(f_z·tan(max_tilt_rad), sqrt(max_accel² − f_z²)), which
    enforces the tilt limit and the ceiling |f| ≤ max_accel_mps2 together. A μ that already
    satisfies every limit is returned unchanged. Returns a new ``(n, 3)`` array (μ limited).
    """
    specific_thrust = np.array(mu, dtype=float, copy=True)
    specific_thrust[..., 2] += g
    vertical = np.minimum(np.maximum(specific_thrust[..., 2], limits.min_vertical_accel_mps2),
                          limits.max_accel_mps2)
    horizontal = specific_thrust[..., :2]
    horizontal_norm = np.hypot(horizontal[..., 0], horizontal[..., 1])
    horizontal_max = np.minimum(vertical * math.tan(limits.max_tilt_rad),
                                np.sqrt(limits.max_accel_mps2 ** 2 - vertical ** 2))
    too_large = horizontal_norm > horizontal_max
    scale = np.divide(horizontal_max, horizontal_norm, out=np.ones_like(horizontal_norm),
                      where=too_large)
    specific_thrust[..., :2] = horizontal * scale[..., None]
    specific_thrust[..., 2] = vertical - g
    return specific_thrust


def thrust_attitude(mu: ArrayLike, yaw: ArrayLike, mass: ArrayLike,
                    g: float = STANDARD_GRAVITY_MPS2
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The map (23): desired acceleration μ ``(n, 3)`` m/s² and yaw ψ_d (rad, scalar or ``(n,)``)
    to collective thrust T_d (N), roll φ_d and pitch θ_d (rad), each ``(n,)``.

        T_d = m |μ + g e_z|,  φ_d = arcsin((m/T_d)(μ_x sinψ_d − μ_y cosψ_d)),
        θ_d = atan2(μ_x cosψ_d + μ_y sinψ_d, μ_z + g)

    ``atan2`` equals the paper's arctan wherever μ_z + g > 0 (which :func:`limit_acceleration`
    guarantees) and stays the exact inverse of (2) elsewhere. The arcsin argument is clipped to
    [−1, 1] against rounding; at T_d = 0 (free fall, |lateral| ≤ T_d/m) the attitude is level. ``mass`` kg, scalar or ``(n,)``.
    """
    acceleration = np.asarray(mu, dtype=float)
    heading = np.asarray(yaw, dtype=float)
    sin_yaw, cos_yaw = np.sin(heading), np.cos(heading)
    east, north = acceleration[..., 0], acceleration[..., 1]
    vertical = acceleration[..., 2] + g
    specific_thrust = np.sqrt(east * east + north * north + vertical * vertical)
    lateral = east * sin_yaw - north * cos_yaw
    forward = east * cos_yaw + north * sin_yaw
    ratio = lateral / np.maximum(specific_thrust, np.finfo(float).tiny)
    roll = np.arcsin(np.minimum(np.maximum(ratio, -1.0), 1.0))
    pitch = np.arctan2(forward, vertical)
    return np.asarray(mass, dtype=float) * specific_thrust, roll, pitch


def normalized_thrust(mu: ArrayLike, hover_thrust: ArrayLike,
                      g: float = STANDARD_GRAVITY_MPS2) -> np.ndarray:
    """Normalized thrust command T_d/T_max = hover_thrust·|μ + g e_z|/g, ``(n,)``, unclipped.

    With T_max = m g / hover_thrust the mass cancels (SPEC.md, after (23)); ``hover_thrust`` is
    the 0..1 throttle that holds hover (PX4's MPC_THR_HOVER), scalar or ``(n,)``.
    """
    acceleration = np.asarray(mu, dtype=float)
    specific_thrust = np.sqrt(acceleration[..., 0] ** 2 + acceleration[..., 1] ** 2
                              + (acceleration[..., 2] + g) ** 2)
    return np.asarray(hover_thrust, dtype=float) * specific_thrust / g
