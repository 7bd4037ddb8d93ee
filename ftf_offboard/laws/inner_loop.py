"""The autopilot's inner loop as the position law sees it, and the compensation of its lag.

The paper closes the attitude loop with its own law (27) and treats it as ideal: the
acceleration (2) produces is the μ of (10) at once. On PX4 or ArduPilot the inner loop is the
autopilot's: a SET_ATTITUDE_TARGET reaches the attitude controller after a dead time and the
achieved acceleration follows it like a lag (measured on PX4 v1.16 SIH: 0.18 s from μ to the
achieved acceleration; docs/inner-loop.md). A law with the gains the paper uses then cycles at
the tilt limit. Two pure pieces undo most of that, without changing (10) itself:

- :func:`lagged_acceleration_step`: a model of the achieved acceleration, each axis a first-order
  lag of the acceleration commanded ``delay`` earlier;
- :func:`predict_state`: positions and velocities carried ``horizon`` seconds ahead with that
  modelled acceleration, so that (10) acts on where the vehicle will be when its command takes
  effect (a Smith-predictor reading of the lag), against the leader at the same future time.

Arrays are ``(n, 3)`` ENU, per-axis constants ``(3,)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class InnerLoopModel:
    """From commanded to achieved acceleration, per axis: dead time, then a first-order lag.

    Attributes:
        delay_s: dead time between sending a setpoint and the autopilot acting on it, s (the
            horizontal axes', and the vertical one's unless ``thrust_delay_s`` is given).
        tilt_time_constant_s: lag of the horizontal acceleration (the attitude loop), s.
        thrust_time_constant_s: lag of the vertical acceleration (the thrust response), s.
        drag_per_s: linear drag per unit mass, 1/s: the airframe decelerates by drag·v
            (PX4 SIH: SIH_KDV / SIH_MASS = 1 /s); 0 leaves all of it to the observer.
        thrust_delay_s: dead time of the vertical acceleration, s; None: ``delay_s``. An
            autopilot may tilt after a dead time but set the thrust at once (ArduPilot SITL:
            its reported vz answers a thrust step within 5 ms).
    """

    delay_s: float
    tilt_time_constant_s: float
    thrust_time_constant_s: float
    drag_per_s: float = 0.0
    thrust_delay_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("delay_s", "tilt_time_constant_s", "thrust_time_constant_s", "drag_per_s", "thrust_delay_s"):
            value = getattr(self, name)
            if value is None and name == "thrust_delay_s":
                continue
            if not (math.isfinite(value) and 0.0 <= value <= 2.0):
                raise ValueError(f"InnerLoopModel: {name} must be in [0, 2], got {value}")

    @property
    def delays_s(self) -> np.ndarray:
        """``(3,)`` dead times of the x, y and z axes, s."""
        vertical = self.delay_s if self.thrust_delay_s is None else self.thrust_delay_s
        return np.array([self.delay_s, self.delay_s, vertical])

    @property
    def time_constants_s(self) -> np.ndarray:
        """``(3,)`` lag time constants of the x, y (tilt) and z (thrust) axes, s."""
        return np.array([self.tilt_time_constant_s, self.tilt_time_constant_s,
                         self.thrust_time_constant_s])

    @property
    def horizons_s(self) -> np.ndarray:
        """``(3,)`` how far ahead to predict each axis: that axis's dead time plus its lag, s.

        One horizon for all axes would over-predict the faster vertical one: with the modelled
        acceleration in the prediction, the command then feeds back on itself from one tick to
        the next (μ_k ≈ −K h a_k, a_k ≈ μ_(k−1)) and alternates sign when K·h exceeds about 1.
        """
        return self.delays_s + self.time_constants_s


#: The paper's ideal inner loop: the achieved acceleration is μ at once; nothing to compensate.
IDEAL_INNER_LOOP = InnerLoopModel(0.0, 0.0, 0.0)

#: PX4 v1.16 (SIH quadrotor, default MC_* gains), fitted to a 10° roll step measured in OFFBOARD
#: attitude mode (10 % at 0.08 s, 63 % at 0.20 s, 90 % at 0.26 s, 10 % overshoot): a dead time
#: of 0.048 s and a second-order response (ω 11.0 rad/s, ζ 0.59), whose first-order equivalent
#: lag is 2ζ/ω = 0.107 s; the thrust (motor) response is faster (docs/inner-loop.md). The drag
#: is SIH's airframe (SIH_KDV 1 N/(m/s) on SIH_MASS 1 kg), measured in the formation as the
#: ≈ 1 m/s² the observer learnt at the leader's 1 m/s; set it for a real airframe.
PX4_INNER_LOOP = InnerLoopModel(delay_s=0.05, tilt_time_constant_s=0.11, thrust_time_constant_s=0.05,
                                drag_per_s=1.0)

#: Inner-loop models by the name ``[control.inner_loop] preset`` takes.
INNER_LOOP_PRESETS: dict[str, InnerLoopModel] = {"px4": PX4_INNER_LOOP, "ideal": IDEAL_INNER_LOOP}


def lagged_acceleration_step(model_acceleration: ArrayLike, command: ArrayLike, dt: float,
                             time_constants_s: ArrayLike) -> np.ndarray:
    """Advance the first-order lag a ← a + (1 − e^(−dt/T))(u − a) exactly over ``dt`` seconds.

    ``model_acceleration`` a and ``command`` u (the acceleration commanded one dead time ago)
    are ``(n, 3)`` m/s², ``time_constants_s`` T ``(3,)`` s; T = 0 gives a = u. Returns the new a.
    """
    if not dt >= 0.0:
        raise ValueError(f"lagged_acceleration_step: dt must be >= 0, got {dt}")
    constants = np.asarray(time_constants_s, dtype=float)
    weight = np.ones_like(constants)
    lagging = constants > 0.0
    weight[lagging] = -np.expm1(-dt / constants[lagging])
    accel = np.asarray(model_acceleration, dtype=float)
    return accel + weight * (np.asarray(command, dtype=float) - accel)


def predict_state(positions: ArrayLike, velocities: ArrayLike, acceleration: ArrayLike,
                  horizons_s: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities ``horizons_s`` ahead at constant ``acceleration``:
    p + v h + a h²/2 and v + a h. All ``(n, 3)`` ENU, m, m/s, m/s²; ``horizons_s`` a scalar or
    ``(3,)`` per axis, s."""
    p = np.asarray(positions, dtype=float)
    v = np.asarray(velocities, dtype=float)
    a = np.asarray(acceleration, dtype=float)
    h = np.asarray(horizons_s, dtype=float)
    return p + v * h + 0.5 * a * h ** 2, v + a * h
