"""The simulated world: every vehicle's rigid body at once, disturbances, ground.

One :class:`FleetDynamics` holds every vehicle of the process in one
:class:`~ftf_offboard.model.QuadState` and advances them together (one numpy step for all n
vehicles): the paper's model (2), (3) via :func:`~ftf_offboard.model.semi_implicit_euler_step`
(:meth:`FleetDynamics.step`, the ``paper`` inner loop), or PX4 SIH's airframe with motor forces,
linear drag and body rates via :func:`~ftf_offboard.sim.sih.rigid_body_step`
(:meth:`FleetDynamics.step_sih`, the ``px4`` inner loop), or translation only under an attitude
set kinematically (:meth:`FleetDynamics.step_translation`, the ``ardupilot`` inner loop).
World frame ENU, z up. Each vehicle stands on its own flat ground at the height it started
from (its initial z), never sinks below it, and sits level and still while in contact.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ftf_offboard.model import (
    PAPER_DISTURBANCE_BOUND_NM,
    QuadrotorParams,
    QuadState,
    paper_disturbance,
    position_acceleration,
    semi_implicit_euler_step,
)
from ftf_offboard.sim.sih import AirframeArrays, rigid_body_step


def thrust_force(
    thrust_normalized: np.ndarray, mass: float | np.ndarray, g: float, hover_thrust: np.ndarray
) -> np.ndarray:
    """Collective thrust force in N of normalized thrust 0..1: T = thrust·m·g / hover_thrust.

    The command is clipped to [0, 1] first, so full throttle gives m·g/hover_thrust.
    """
    return np.clip(thrust_normalized, 0.0, 1.0) * (mass * g) / hover_thrust


class FleetDynamics:
    """Rigid-body state of n vehicles and the world they fly in.

    Attributes:
        state: positions, velocities (world ENU), Euler angles and Euler rates of every vehicle.
        ground_z_m: ``(n,)`` height of each vehicle's ground, m (its initial z).
        in_contact: ``(n,)`` True where the vehicle touched its ground in the last step.
        disturbance_scale: ``(n, 3)`` factor on the paper's disturbance torques per axis
            (amplitude / the paper's amplitude; 0 switches a disturbance off).
    """

    def __init__(self, initial_positions_enu: ArrayLike, params: QuadrotorParams) -> None:
        positions = np.array(initial_positions_enu, dtype=float).reshape(-1, 3)
        self.params = params
        self.state = QuadState.at_rest(positions, yaw=np.pi / 2)
        self.ground_z_m = positions[:, 2].copy()
        self.in_contact = np.ones(len(positions), dtype=bool)
        self.disturbance_scale = np.ones((len(positions), 3))

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return self.state.n

    def set_disturbance_amplitudes(self, vehicle: int, amplitudes_nm: ArrayLike) -> None:
        """Set vehicle ``vehicle``'s roll, pitch, yaw disturbance amplitudes in N·m."""
        self.disturbance_scale[vehicle] = np.asarray(amplitudes_nm, dtype=float) / PAPER_DISTURBANCE_BOUND_NM

    def disturbance(self, t_s: float) -> np.ndarray:
        """Disturbance torques ``(n, 3)`` N·m at simulated time ``t_s``: the paper's, scaled."""
        return paper_disturbance(t_s) * self.disturbance_scale

    def step(self, thrust_n: np.ndarray, tau: np.ndarray, t_s: float, dt_s: float) -> None:
        """Advance every vehicle by ``dt_s`` under thrust (N, ``(n,)``) and torque commands τ ``(n, 3)``.

        After the step, a vehicle at or below its ground and not climbing is put back on it:
        level, still, heading kept. That is the ground contact (and the ground's reaction).
        """
        self._land(semi_implicit_euler_step(self.state, thrust_n, tau, self.disturbance(t_s), self.params, dt_s))

    def step_sih(self, thrust_n: np.ndarray, moment_flu_nm: np.ndarray, airframe: AirframeArrays, t_s: float,
                 dt_s: float) -> None:
        """Advance every vehicle by ``dt_s`` as SIH does: motor thrust N ``(n,)`` and moments N·m
        ``(n, 3)`` body FLU, linear drag, angular damping; ``state.rates`` are body rates. Ground
        contact as in :meth:`step`."""
        self._land(rigid_body_step(self.state, thrust_n, moment_flu_nm, self.disturbance(t_s), airframe, dt_s,
                                   self.params.g))

    def step_translation(self, thrust_n: np.ndarray, drag_per_s: float, dt_s: float) -> None:
        """Advance only positions and velocities by ``dt_s`` under thrust (N, ``(n,)``) along each
        body z axis and linear drag ``drag_per_s`` · v per unit mass, the attitude being set by the
        caller (the ``ardupilot`` inner loop); ground contact as in :meth:`step`."""
        state = self.state
        acceleration = position_acceleration(thrust_n, state.euler, self.params.mass, self.params.g)
        velocities = state.velocities + dt_s * (acceleration - drag_per_s * state.velocities)
        self._land(QuadState(state.positions + dt_s * velocities, velocities, state.euler, state.rates))

    def _land(self, state: QuadState) -> None:
        below = state.positions[:, 2] <= self.ground_z_m
        if below.any():
            state.positions[below, 2] = self.ground_z_m[below]
            state.velocities[below] = 0.0
            state.euler[below, :2] = 0.0
            state.rates[below] = 0.0
        self.in_contact = below
        self.state = state
