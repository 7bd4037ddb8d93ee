"""The ``ardupilot`` inner loop: ArduCopter's attitude response as measured on its real SITL.

ArduCopter shapes every attitude target (``ATC_INPUT_TC`` 0.15 s) and then tracks the shaped
target closely; its response to a 10° roll or pitch step on ArduCopter 4.7.0-dev SITL
(``benchmarks/ardupilot_step_response.py``, docs/ardupilot.md) is fitted within 15 ms at 10, 63
and 90 % by a dead time of 0.059 s and a first-order lag of 0.137 s (two runs: 0.057 and 0.061 s
dead time, 0.137 s lag both times), with no overshoot (0.5–0.8 % measured). This loop is that picture, kinematically: each vehicle's roll and pitch follow the
desired ones delayed by :data:`TILT_DEAD_TIME_S` through a first-order lag
:data:`TILT_LAG_S`; yaw follows with its own fit (:data:`YAW_DEAD_TIME_S`, :data:`YAW_LAG_S`;
the 9.5 % overshoot of ArduPilot's yaw is not reproduced). The rigid body's rotation is not
integrated from torques: ArduPilot's attitude controller rejects the torque disturbances the
``paper`` and ``px4`` loops feel, so none are applied. Thrust and drag act on the translational
dynamics (:meth:`~ftf_offboard.sim.physics.FleetDynamics.step_translation`): the collective thrust
is ``m g (thrust / MPC_THR_HOVER)^0.836`` with the measured hover 0.369 (the exponent fitted to
the measured thrust step, :data:`THRUST_EXPONENT`), and the drag
:data:`DRAG_PER_S` is what the disturbance observer measured on SITL's quad.
"""

from __future__ import annotations

import numpy as np

from ftf_offboard.frames import wrap_angle
from ftf_offboard.model import QuadState

TILT_DEAD_TIME_S = 0.059
"""Roll/pitch dead time fitted to ArduCopter 4.7 SITL's 10° steps (mean of two runs), s."""
TILT_LAG_S = 0.137
"""Roll/pitch first-order lag fitted to the same steps, s."""
YAW_DEAD_TIME_S = 0.395
"""Yaw dead time fitted to a 45° yaw step on the same SITL (10/63/90 % at 0.37/0.68/0.84 s), s."""
YAW_LAG_S = 0.207
"""Yaw first-order lag of the same fit, s."""
HOVER_THRUST = 0.369
"""Normalized thrust that hovers ArduCopter SITL's quad with GUID_OPTIONS bit 3 (measured;
its MOT_THST_HOVER says 0.39)."""
DRAG_PER_S = 0.25
"""Linear drag of SITL's quad per unit mass, 1/s (the observer's residual at 1 m/s: 0.25 m/s²)."""
THRUST_EXPONENT = 0.836
"""Collective thrust is m g (thrust / hover)^THRUST_EXPONENT: fitted so that the step client's
2 s at thrust 0.7 climbs what it climbed on the real SITL (11.8 m; a linear map climbs 15.0 m).
Near hover it gives +1.1 m/s² for hover + 0.05 (0.8 m/s² was measured there)."""


def collective_thrust_n(thrust: np.ndarray, mass_kg: float | np.ndarray, g: float, hover_thrust: np.ndarray) -> np.ndarray:
    """Collective thrust force, N, of normalized thrust 0..1 on SITL's quad (:data:`THRUST_EXPONENT`)."""
    ratio = np.clip(thrust, 0.0, 1.0) / hover_thrust
    return mass_kg * g * ratio**THRUST_EXPONENT


class ArduCopterInnerLoop:
    """Every vehicle's attitude as ArduCopter's loop delivers it: dead time, then first-order lag.

    Attributes:
        angles_desired: ``(n, 3)`` the attitude setpoint (ENU/FLU Euler), yaw unwrapped next to
            the current yaw.
    """

    def __init__(self, n: int, euler: np.ndarray, physics_rate_hz: int) -> None:
        self.angles_desired = np.array(euler, dtype=float).reshape(n, 3).copy()
        dt_s = 1.0 / physics_rate_hz
        self._delay_steps = np.array([round(TILT_DEAD_TIME_S / dt_s)] * 2 + [round(YAW_DEAD_TIME_S / dt_s)])
        depth = int(self._delay_steps.max()) + 1
        self._history = np.repeat(self.angles_desired[None, :, :], depth, axis=0)
        self._head = 0
        self._lag_s = np.array([TILT_LAG_S, TILT_LAG_S, YAW_LAG_S])

    def set_desired(self, angles_desired: np.ndarray, yaw_now: np.ndarray) -> None:
        """New attitude setpoints; yaw is unwrapped next to the current yaw (the short way round)."""
        desired = np.array(angles_desired, dtype=float)
        desired[:, 2] = yaw_now + wrap_angle(desired[:, 2] - yaw_now)
        self.angles_desired = desired

    def step(self, state: QuadState, motors_on: np.ndarray, dt_s: float) -> None:
        """Move every airborne vehicle's attitude one physics step towards its delayed setpoint;
        ``state.euler`` and ``state.rates`` (the Euler rates) are written in place."""
        depth = len(self._history)
        self._head = (self._head + 1) % depth
        self._history[self._head] = self.angles_desired
        delayed = np.stack(
            [self._history[(self._head - self._delay_steps[axis]) % depth, :, axis] for axis in range(3)], axis=-1
        )
        euler = state.euler
        error = delayed - euler
        error[:, 2] = wrap_angle(error[:, 2])
        rates = np.where(motors_on[:, None], error / self._lag_s, 0.0)
        state.rates = rates
        state.euler = euler + rates * dt_s

    def reset(self, rows: np.ndarray, state: QuadState) -> None:
        """On the ground or with motors off the delay line restarts at the present attitude."""
        held = state.euler[rows].copy()
        self._history[:, rows, :] = held[None, :, :]
